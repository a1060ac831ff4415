"""The tables: warnings where a map is no better than no information, counts and their nouns."""

import numpy as np
import pytest

from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.views.report import checkpoint_table, summary_table


def _summary(policy, ap, null_ap, ce, presses=24, seed=0):
    """An episode of 8 prior and 16 exploration presses, measured at the checkpoints."""
    nan = [np.nan] * presses
    series = {name: list(nan) for name in ("ap_clusters", "null_ap_clusters", "ce_clusters")}
    series["null_ce_clusters"] = list(nan)
    for index in (7, 15, presses - 1):
        series["ap_clusters"][index], series["null_ap_clusters"][index] = ap, null_ap
        series["ce_clusters"][index], series["null_ce_clusters"][index] = ce, 0.55
    phases = ["prior"] * 8 + ["exploration"] * (presses - 8)
    baseline = {"clusters": 0.5, "beads": 0.3}
    return EpisodeSummary(
        f"a/{policy}/s{seed}", "a", policy, seed, phases, series, baseline, {}, 1.0, groups=3
    )


def test_a_map_no_better_than_no_information_is_marked_in_every_table():
    result = SweepResult(
        None, [_summary("proposed", 0.8, 0.2, 0.4), _summary("random", 0.2, 0.3, 0.6)]
    )
    table = checkpoint_table(result)
    ap = table[table.index("Average precision") :].splitlines()
    assert "0.200!" in next(line for line in ap if line.startswith("random"))
    assert "!" not in next(line for line in ap if line.startswith("proposed"))
    ce = table[table.index("Cross-entropy, clusters") :].splitlines()
    assert "0.600!" in next(line for line in ce if line.startswith("random"))  # > base rate 0.5
    assert table.rstrip().endswith("or the base rate")
    assert "0.200!" in summary_table(result)


def test_counts_take_the_right_number_and_unreached_checkpoints_are_left_out():
    result = SweepResult(None, [_summary("proposed", 0.8, 0.2, 0.4, presses=20)])
    table = checkpoint_table(result)
    assert table.splitlines()[0] == "1 episode over 1 configuration"
    ap = table[table.index("Average precision") :].splitlines()
    assert ap[1].split() == ["policy", "+0", "+8"]  # +16 and beyond never reached (12 past)
    cells = next(line for line in ap if line.startswith("proposed")).split()
    assert cells[1:] == ["0.800", "0.800"]
    header = summary_table(result).splitlines()[0]
    assert "IoU +16 " in header and "recall +16 " in header  # every header keeps its space


def test_a_short_budget_prints_no_columns_past_its_end(tmp_path):
    """Budget 2 + 1 + 1: only the +0 checkpoint exists past the prior, +0 past the exploration."""
    from palpate.explore.method.catalog import PolicySpec
    from palpate.explore.method.settings import Budget, EpisodeSettings
    from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
    from palpate.explore.views.report import checkpoint_table
    from tests.explore.analytic_rig import disc_rig_factory

    plan = SweepPlan(
        {"c01": "1"},
        [PolicySpec("random")],
        [0],
        Budget(2, 1, 1),
        EpisodeSettings(metric_step_mm=1.0, save_images=False),
    )
    table = checkpoint_table(run_sweep(plan, tmp_path, disc_rig_factory, engine="inline"))
    headers = [line.split() for line in table.splitlines() if line.startswith("policy")]
    assert headers and all(h == ["policy", "+0"] for h in headers)


def _numbers(text: str) -> tuple[float, float | None]:
    """A printed cell's mean and std (``0.412 ± 0.031!`` -> 0.412, 0.031)."""
    parts = text.rstrip("!").split(" ± ")
    return float(parts[0]), (float(parts[1]) if len(parts) == 2 else None)


def test_the_json_report_holds_the_printed_tables_numbers():
    import json

    from palpate.explore.views.report import checkpoint_report, summary_report
    from palpate.explore.views.tables import render

    result = SweepResult(
        None,
        [
            _summary("proposed", 0.8, 0.2, 0.4, seed=0),
            _summary("proposed", 0.7, 0.25, 0.45, seed=1),
            _summary("random", 0.2, 0.3, 0.6),
        ],
    )
    text = checkpoint_table(result)
    ap_lines = text[text.index("Average precision") :].splitlines()
    printed = dict((line[:18].strip(), line[18:].split()) for line in ap_lines[2:4] if line.strip())
    document = json.loads(render(checkpoint_report(result), "json"))
    ap = next(t for t in document["tables"] if t["key"] == "checkpoints/ap_clusters")
    proposed = ap["rows"][0]["cells"]
    # The text cell "0.750 ± 0.071" is three words when split.
    assert printed["proposed"][:3] == proposed["+0"]["text"].split()
    mean, std = _numbers(proposed["+0"]["text"])
    assert mean == round(proposed["+0"]["mean"], 3) and std == round(proposed["+0"]["std"], 3)
    assert proposed["+0"]["mean"] == pytest.approx(np.mean([0.8, 0.7]))
    assert proposed["+0"]["std"] == pytest.approx(np.std([0.8, 0.7], ddof=1))
    assert ap["rows"][0]["row"] == "proposed" and ap["rows"][1]["row"] == "proposed/felt nothing"
    summary = json.loads(render(summary_report(result), "json"))["tables"][0]
    random_ap = next(r for r in summary["rows"] if r["row"] == "random")["cells"]["AP +16"]
    assert random_ap["flag"] and random_ap["text"] == "0.200!" and random_ap["mean"] == 0.2
