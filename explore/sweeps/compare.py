"""Comparing policies over the same plates and seeds: leaderboard numbers and paired tests.

Pairs are (configuration, seed): both policies pressed the same plate with the same rig noise, so
their difference is tested with the Wilcoxon signed-rank test and counted as pairs won.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult

__all__ = [
    "PairedComparison",
    "at_mark",
    "compare",
    "differences_by",
    "felt_within",
    "presses_to_recall",
    "winnable",
]


def at_mark(summary: EpisodeSummary, metric: str, k: int | None) -> float:
    """``metric`` after ``k`` samples past the prior (the last press when None); NaN if absent."""
    series = summary.series.get(metric)
    if series is None or not series:
        return math.nan
    index = len(series) - 1 if k is None else summary.phases.count("prior") + k - 1
    return float(series[index]) if 0 <= index < len(series) else math.nan


def presses_to_recall(summary: EpisodeSummary, share: float = 0.9) -> int | None:
    """The first press count at which the map finds ``share`` of the bead groups (None: never).

    Episodes on plates without a group have no such count either.
    """
    if summary.groups == 0:
        return None
    recall = np.asarray(summary.series.get("recall_groups", []), dtype=float)
    hits = np.flatnonzero(recall >= share - 1e-12)
    return int(hits[0]) + 1 if hits.size else None


def felt_within(summary: EpisodeSummary, presses: int) -> bool | None:
    """Whether every bead group was felt within the first ``presses`` (None without groups)."""
    if summary.groups == 0:
        return None
    felt = [index for index in summary.first_felt if index is not None and index < presses]
    return len(felt) == summary.groups


@dataclass(frozen=True)
class PairedComparison:
    """One metric of two policies over their common (configuration, seed) pairs.

    Attributes:
        pairs: Pairs where both were measured.
        won: Pairs where the first policy is better.
        tied: Pairs where they are equal.
        mean_difference: Mean of first minus second (sign as measured, not "better").
        p_value: Two-sided Wilcoxon signed-rank p-value (NaN when every pair ties).
    """

    pairs: int
    won: int
    tied: int
    mean_difference: float
    p_value: float

    @property
    def share_won(self) -> float:
        """Share of the pairs the first policy wins (NaN without pairs)."""
        return self.won / self.pairs if self.pairs else math.nan


def _by_pair(
    result: SweepResult, policy: str, metric: str, k: int | None, wanted: set[str] | None
) -> dict[tuple[str, int], float]:
    """``policy``'s ``metric`` at mark ``k`` by (configuration, seed), where it was measured."""
    values = {}
    for s in result.summaries:
        if s.policy == policy and (wanted is None or s.configuration in wanted):
            value = at_mark(s, metric, k)
            if not math.isnan(value):
                values[(s.configuration, s.seed)] = value
    return values


def compare(
    result: SweepResult,
    first: str,
    second: str,
    metric: str,
    k: int | None,
    larger_is_better: bool = True,
    configurations: Sequence[str] | None = None,
) -> PairedComparison:
    """Compare ``first`` with ``second`` on ``metric`` at mark ``k`` over their common pairs."""
    wanted = None if configurations is None else set(configurations)
    values = {name: _by_pair(result, name, metric, k, wanted) for name in (first, second)}
    common = sorted(set(values[first]) & set(values[second]))
    a = np.array([values[first][key] for key in common])
    b = np.array([values[second][key] for key in common])
    sign = 1.0 if larger_is_better else -1.0
    difference = a - b
    better = sign * difference
    if not common:
        return PairedComparison(0, 0, 0, math.nan, math.nan)
    if np.all(difference == 0):
        p_value = math.nan
    else:
        p_value = float(stats.wilcoxon(a, b, zero_method="wilcox").pvalue)
    return PairedComparison(
        len(common),
        int(np.sum(better > 0)),
        int(np.sum(better == 0)),
        float(np.mean(difference)),
        p_value,
    )


def winnable(
    result: SweepResult, first: str, second: str, metric: str, k: int | None, top: float
) -> int:
    """Common pairs in which ``second`` is short of ``top``: the most any ``first`` could win.

    For a metric that tops out (groups found: 1.0, every group), a pair in which ``second``
    is already at the top can only be tied; the count says how much of a share-won target any
    policy could meet at all.

    Args:
        result: The episodes.
        first: The policy that would win; only its pairs count.
        second: The baseline.
        metric: A larger-is-better metric with a largest value.
        k: The mark (samples past the prior; None: the last press).
        top: The metric's largest value.
    """
    ours = _by_pair(result, first, metric, k, None)
    theirs = _by_pair(result, second, metric, k, None)
    return sum(1 for key in set(ours) & set(theirs) if theirs[key] < top - 1e-12)


def differences_by(
    result: SweepResult,
    first: str,
    second: str,
    metric: str,
    marks: Sequence[int | None],
    group: Callable[[str], str],
) -> dict[str, tuple[int, list[float]]]:
    """Mean of ``first`` minus ``second`` at each mark over their common pairs, by group.

    Args:
        result: The episodes.
        first: The policy whose values are taken first.
        second: The one subtracted.
        metric: The metric.
        marks: The marks (samples past the prior; None: the last press).
        group: Names a configuration's group (its family, say).

    Returns:
        Per group either policy was measured in at the first mark, sorted by name: the common
        pairs there and the mean difference at each mark (NaN where no pair has both).
    """
    out: dict[str, tuple[int, list[float]]] = {}
    per_mark = [
        (_by_pair(result, first, metric, k, None), _by_pair(result, second, metric, k, None))
        for k in marks
    ]
    names = sorted({group(c) for c, _ in per_mark[0][0]} | {group(c) for c, _ in per_mark[0][1]})
    for name in names:
        means, pairs = [], 0
        for i, (ours, theirs) in enumerate(per_mark):
            common = [key for key in ours if key in theirs and group(key[0]) == name]
            if i == 0:
                pairs = len(common)
            diffs = [ours[key] - theirs[key] for key in common]
            means.append(float(np.mean(diffs)) if diffs else math.nan)
        out[name] = (pairs, means)
    return out
