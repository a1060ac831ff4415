import math

import numpy as np
import pytest
from scipy import stats

from palpate.explore.sweeps.compare import (
    at_mark,
    compare,
    differences_by,
    felt_within,
    presses_to_recall,
    winnable,
)
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult


def _summary(policy, configuration, seed, ap, recall=None, groups=2, first_felt=(0, 3)):
    n = len(ap)
    phases = ["prior"] * 2 + ["exploration"] * (n - 2)
    series = {"ap_clusters": list(ap), "recall_groups": list(recall or [0.0] * n)}
    return EpisodeSummary(
        f"{configuration}/{policy}/s{seed}",
        configuration,
        policy,
        seed,
        phases,
        series,
        None,
        {},
        1.0,
        groups,
        list(first_felt),
    )


def test_marks_count_samples_past_the_prior():
    s = _summary("a", "c", 0, [0.1, 0.2, 0.3, 0.4])
    assert at_mark(s, "ap_clusters", 0) == 0.2 and at_mark(s, "ap_clusters", 2) == 0.4
    assert at_mark(s, "ap_clusters", None) == 0.4 and math.isnan(at_mark(s, "ap_clusters", 9))
    assert math.isnan(at_mark(s, "missing", 1))


def test_presses_to_recall_and_felt_within():
    s = _summary("a", "c", 0, [0.1] * 5, recall=[0.0, 0.5, 0.5, 1.0, 1.0])
    assert presses_to_recall(s) == 4 and presses_to_recall(s, 0.5) == 2
    assert presses_to_recall(_summary("a", "c", 0, [0.1] * 3)) is None
    assert felt_within(s, 4) is True and felt_within(s, 3) is False
    empty = _summary("a", "c", 0, [0.1] * 3, groups=0, first_felt=())
    assert presses_to_recall(empty) is None and felt_within(empty, 3) is None


def test_paired_comparison_matches_scipy_over_common_pairs():
    rng = np.random.default_rng(0)
    a_values, b_values = rng.random(12), rng.random(12)
    summaries = []
    for i in range(12):
        config, seed = f"c{i % 4}", i // 4
        summaries.append(_summary("a", config, seed, [0.0, 0.0, a_values[i]]))
        summaries.append(_summary("b", config, seed, [0.0, 0.0, b_values[i]]))
    summaries.append(_summary("a", "lonely", 0, [0.0, 0.0, 1.0]))  # no partner: left out
    result = SweepResult(None, summaries)
    c = compare(result, "a", "b", "ap_clusters", 1)
    assert c.pairs == 12 and c.won == int(np.sum(a_values > b_values))
    assert c.p_value == pytest.approx(stats.wilcoxon(a_values, b_values).pvalue)
    assert c.mean_difference == pytest.approx(np.mean(a_values - b_values))
    lower = compare(result, "a", "b", "ap_clusters", 1, larger_is_better=False)
    assert lower.won == 12 - c.won
    only = compare(result, "a", "b", "ap_clusters", 1, configurations=["c0"])
    assert only.pairs == 3


def test_winnable_counts_the_pairs_the_baseline_left_short_of_the_top():
    recalls = {("c0", 0): (1.0, 1.0), ("c1", 0): (0.5, 1.0), ("c2", 0): (1.0, 0.5)}
    summaries = [
        _summary(policy, config, seed, [0.0, 0.0, 0.0], recall=[0.0, 0.0, value])
        for (config, seed), values in recalls.items()
        for policy, value in zip("ab", values, strict=True)
    ]
    summaries.append(_summary("b", "lonely", 0, [0.0] * 3, recall=[0.0] * 3))  # no partner
    result = SweepResult(None, summaries)
    assert winnable(result, "a", "b", "recall_groups", 1, 1.0) == 1  # c2: b found half
    assert winnable(result, "b", "a", "recall_groups", 1, 1.0) == 1  # c1
    c = compare(result, "a", "b", "recall_groups", 1)
    assert c.won <= winnable(result, "a", "b", "recall_groups", 1, 1.0)
    assert winnable(result, "a", "b", "recall_groups", 0, 1.0) == 3  # +0: nothing found yet


def test_differences_by_group_average_each_groups_common_pairs_at_each_mark():
    values = {  # (configuration, seed): (a's AP at +0, +1), (b's)
        ("ring-0", 0): ((0.5, 0.9), (0.1, 0.2)),
        ("ring-1", 0): ((0.3, 0.4), (0.3, 0.8)),
        ("single-0", 0): ((0.0, 0.2), (0.1, 0.1)),
        ("single-0", 1): ((0.2, 0.6), (0.2, 0.0)),
    }
    summaries = [
        _summary(policy, config, seed, [0.0, *ap])
        for (config, seed), pair in values.items()
        for policy, ap in zip("ab", pair, strict=True)
    ]
    summaries.append(_summary("a", "ring-9", 0, [0.0, 1.0, 1.0]))  # no partner: left out
    result = SweepResult(None, summaries)
    family = lambda name: name.rpartition("-")[0]  # noqa: E731
    table = differences_by(result, "a", "b", "ap_clusters", [0, 1], family)
    assert list(table) == ["ring", "single"]
    assert table["ring"][0] == 2 and table["single"][0] == 2
    np.testing.assert_allclose(table["ring"][1], [(0.4 + 0.0) / 2, (0.7 - 0.4) / 2])
    np.testing.assert_allclose(table["single"][1], [(-0.1 + 0.0) / 2, (0.1 + 0.6) / 2])
    assert differences_by(result, "a", "b", "ap_clusters", [9], family) == {}  # no mark 9
    later = differences_by(result, "a", "b", "ap_clusters", [1, 9], family)
    assert later["ring"][0] == 2 and math.isnan(later["ring"][1][1])  # measured at +1 only
