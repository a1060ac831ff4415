"""The policy benchmark: every method on the bundled plates and on a held-out set, three seeds.

Runs (or resumes) one sweep of all methods over the ten bundled configurations and the held-out
families (`palpate.sim.families.family_set(HELDOUT_SEED, 2)`, plates no tuning looked at), with
the paper's phases cut at +64 samples past the prior (8 + 16 + 48), then writes the leaderboard,
the paired tests and the targets into BENCHMARKS.md and benchmarks/results/policies.json.

    python benchmarks/policies.py [--seeds 3] [--workers 2] [--scheduler ADDRESS] [--out DIR]
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from common import ROOT, commit, machine, publish

from palpate.explore.method.catalog import METHODS, PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.sweeps.bounds import (
    coverage_bound,
    family_of,
    holes_per_press,
    holes_within,
    presses_to,
    reach,
)
from palpate.explore.sweeps.compare import at_mark, compare, felt_within, presses_to_recall
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.summaries import SweepResult
from palpate.explore.views.tables import markdown_lines, text_table
from palpate.sim import sim_rig
from palpate.sim.families import HELDOUT_SEED, family_set
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import measured_footprint
from palpate.sim.plate import bundled_configurations

BUDGET = Budget(8, 16, 48)  # the paper's phases, up to +64 samples past the prior
MARKS = (8, 16, 32, 64)
BASELINE = "random"  # the paper's baseline
# Named before the held-out set was run, on the tuning plates (the bundled ten and
# family_set(1, 2)): the best mean of AP, IoU and bead groups found at +8 .. +64.
BEST = "proposed-lse"
FIXED = "proposed-fixed"  # the paper's method with the fixes
FIGURES = ROOT / "benchmarks" / "figures"
RESULTS = ROOT / "benchmarks" / "results" / "policies.json"


def plates() -> dict[str, dict[str, str]]:
    """Plate texts by set: ``bundled`` and ``heldout``."""
    bundled = {p.stem: p.read_text() for p in bundled_configurations()}
    heldout = {name: c.to_text() for name, c in family_set(HELDOUT_SEED, 2).items()}
    return {"bundled": bundled, "heldout": heldout}


def plan(seeds: int, methods: Sequence[str]) -> SweepPlan:
    """The whole benchmark as one sweep."""
    texts = {name: text for group in plates().values() for name, text in group.items()}
    settings = EpisodeSettings(save_images=False)
    return SweepPlan(texts, [PolicySpec(m) for m in methods], range(seeds), BUDGET, settings)


def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.mean(finite)) if finite else math.nan


def leaderboard(result: SweepResult, names: Sequence[str]) -> list[dict[str, object]]:
    """One row per method on the configurations ``names``."""
    rows = []
    for policy in result.policies():
        chosen = [s for s in result.summaries if s.policy == policy and s.configuration in names]
        row: dict[str, object] = {"policy": policy, "episodes": len(chosen)}
        for metric in ("ap_clusters", "iou_clusters", "recall_groups"):
            for k in MARKS:
                row[f"{metric}@{k}"] = _mean([at_mark(s, metric, k) for s in chosen])
        row["null_ap_clusters@16"] = _mean([at_mark(s, "null_ap_clusters", 16) for s in chosen])
        reached = [presses_to_recall(s) for s in chosen if s.groups]
        row["to90_median"] = float(np.median([r for r in reached if r is not None] or [math.nan]))
        row["to90_reached"] = f"{sum(r is not None for r in reached)}/{len(reached)}"
        row["travel_m"] = _mean([at_mark(s, "travel_mm", None) / 1000.0 for s in chosen])
        row["rig_min"] = _mean([at_mark(s, "rig_time_s", None) / 60.0 for s in chosen])
        row["wall_s"] = _mean([s.wall_s for s in chosen])
        rows.append(row)
    return rows


def _format(value: object, digits: int = 3) -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)


def leaderboard_markdown(rows: list[dict[str, object]]) -> list[str]:
    """The leaderboard as a Markdown table."""
    head = ["policy"]
    head += [f"AP +{k}" for k in MARKS] + [f"IoU +{k}" for k in MARKS]
    head += [f"recall +{k}" for k in MARKS]
    head += ["AP +16, felt nothing", "presses to 90 % recall", "travel m", "rig min", "wall s"]
    lines = []
    for row in rows:
        cells = [str(row["policy"])]
        for metric, digits in (("ap_clusters", 3), ("iou_clusters", 3), ("recall_groups", 2)):
            cells += [_format(row[f"{metric}@{k}"], digits) for k in MARKS]
        to90 = f"{_format(row['to90_median'], 0)} ({row['to90_reached']})"
        cells += [_format(row["null_ap_clusters@16"]), to90]
        cells += [_format(row["travel_m"], 1), _format(row["rig_min"], 1)]
        cells.append(_format(row["wall_s"], 1))
        lines.append(cells)
    return markdown_lines(text_table("leaderboard", head, lines))


def paired_markdown(result: SweepResult, names: Sequence[str], against: str) -> list[str]:
    """Each method against ``against`` on AP at every mark: share of pairs won, Wilcoxon p."""
    head = ["policy"] + [f"AP +{k}: won, p" for k in MARKS]
    lines = []
    for policy in result.policies():
        if policy == against:
            continue
        cells = [policy]
        for k in MARKS:
            c = compare(result, policy, against, "ap_clusters", k, configurations=names)
            cells.append(f"{c.won}/{c.pairs} ({c.share_won:.0%}), p={c.p_value:.2g}")
        lines.append(cells)
    return markdown_lines(text_table(f"paired/{against}", head, lines))


def single_and_empty(result: SweepResult, heldout: dict[str, str]) -> list[str]:
    """Per method: single-bead plates felt within the exploration budget; false groups on empty."""
    single = [name for name in heldout if name.startswith("single")]
    empty = [name for name in heldout if name.startswith("empty")]
    explored = BUDGET.prior + BUDGET.exploration
    lines = [
        "| policy | single bead felt within 24 presses | within 72 | empty plate: episodes "
        "with a false group at the end |",
        "|---|---|---|---|",
    ]
    for policy in result.policies():
        ones = [s for s in result.summaries if s.policy == policy and s.configuration in single]
        nones = [s for s in result.summaries if s.policy == policy and s.configuration in empty]
        early = sum(bool(felt_within(s, explored)) for s in ones)
        late = sum(bool(felt_within(s, BUDGET.total)) for s in ones)
        false = sum(at_mark(s, "fp_area_mm2", None) > 0 for s in nones)
        lines.append(
            f"| {policy} | {early}/{len(ones)} | {late}/{len(ones)} | {false}/{len(nones)} |"
        )
    return lines


RASTER = "raster"


def bounds_markdown(result: SweepResult, names: Sequence[str]) -> list[str]:
    """Per family: the coverage bound, the raster's groups found, and how soon each policy got.

    "How soon": presses until every group is found and until IoU >= 0.5, median over the
    episodes that got there, with how many did.
    """
    plate = PlateGeometry()
    holes = plate.rows * plate.cols
    footprint = measured_footprint(plate.press_depth_mm)
    clear = footprint.clear_radius_mm(0.05)
    per_hole = holes_within(clear, plate.pitch_mm)
    per_press = holes_per_press(footprint, plate.pitch_mm)
    families = sorted({family_of(n) for n in names})
    chosen = [s for s in result.summaries if s.configuration in names]
    marks = [BUDGET.prior + k for k in MARKS]
    lines = [
        f"Coverage bound: k presses rule out at most the holes of k footprints. At the measured "
        f"footprint ({plate.press_depth_mm:g} mm press, `benchmarks/footprint.py`) a press rules "
        f"out {per_hole} holes at 95 % detection (clear radius {clear:.1f} mm) and probes at most "
        f"{per_press:.2f} holes weighted by P(felt), so k presses find one bead among {holes} "
        f"holes with probability at most k x {per_press:.2f} / {holes} (union bound).",
        "",
        "| family | episodes | "
        + " | ".join(f"bound +{k}" for k in MARKS)
        + " | "
        + " | ".join(f"raster found +{k}" for k in MARKS)
        + " |",
        "|" + "---|" * (2 + 2 * len(MARKS)),
    ]
    for family in families:
        mine = [s for s in chosen if family_of(s.configuration) == family]
        raster = [s for s in mine if s.policy == RASTER and s.groups]
        bound = [_format(coverage_bound(k, holes, per_press), 2) for k in marks]
        found = [_format(_mean([at_mark(s, "recall_groups", k) for s in raster]), 2) for k in MARKS]
        episodes = len({(s.configuration, s.seed) for s in mine if s.groups})
        lines.append(f"| {family} | {episodes} | " + " | ".join(bound + found) + " |")
    lines += [
        "",
        "Presses until every group is found (map p > 0.5) / until IoU >= 0.5: median over the "
        f"episodes that got there within {BUDGET.total} presses (got there / episodes).",
        "",
        "| policy | " + " | ".join(families) + " |",
        "|" + "---|" * (1 + len(families)),
    ]
    for policy in result.policies():
        cells = []
        for family in families:
            mine = [
                s for s in chosen if s.policy == policy and family_of(s.configuration) == family
            ]
            every = reach(mine, lambda s: presses_to(s, "recall_groups", 1.0))
            iou = reach(mine, lambda s: presses_to(s, "iou_clusters", 0.5))
            cells.append(f"{every.cell()} / {iou.cell()}")
        lines.append(f"| {policy} | " + " | ".join(cells) + " |")
    return lines


def _verdict(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def _policy_mean(
    result: SweepResult, names: Sequence[str], policy: str, metric: str, k: int
) -> float:
    rows = [s for s in result.summaries if s.policy == policy and s.configuration in names]
    return _mean([at_mark(s, metric, k) for s in rows])


def _set_targets(result: SweepResult, label: str, names: Sequence[str]) -> list[str]:
    """The per-set targets: best at +16 against random at +64, the fixes' pairs, no-info maps."""
    iou = _policy_mean(result, names, BEST, "iou_clusters", 16)
    recall = _policy_mean(result, names, BEST, "recall_groups", 16)
    r_iou = _policy_mean(result, names, BASELINE, "iou_clusters", 64)
    r_recall = _policy_mean(result, names, BASELINE, "recall_groups", 64)
    shares = [
        compare(result, FIXED, BASELINE, "ap_clusters", k, configurations=names) for k in MARKS
    ]
    won = ", ".join(f"+{k}: {c.share_won:.0%}" for k, c in zip(MARKS, shares, strict=True))
    matched, ties = [], []
    for policy in result.policies():
        rows = [s for s in result.summaries if s.policy == policy and s.configuration in names]
        rows = [s for s in rows if s.groups]
        ap = [at_mark(s, "ap_clusters", 16) for s in rows]
        null = [at_mark(s, "null_ap_clusters", 16) for s in rows]
        if _mean(ap) <= _mean(null):
            matched.append(f"`{policy}`")
        if no_better := sum(a <= b for a, b in zip(ap, null, strict=True)):
            ties.append(f"`{policy}` {no_better}/{len(rows)}")
    return [
        f"- {label}: `{BEST}` at +16 reaches `{BASELINE}` at +64 in IoU "
        f"{_verdict(iou >= r_iou)} ({iou:.3f} against {r_iou:.3f}) and in bead groups found "
        f"{_verdict(recall >= r_recall)} ({recall:.2f} against {r_recall:.2f}).",
        f"- {label}: `{FIXED}` beats `{BASELINE}` on AP in at least 80 % of pairs at every "
        f"checkpoint {_verdict(min(c.share_won for c in shares) >= 0.8)} ({won}).",
        f"- {label}: no policy's AP at +16 is matched by its map of presses that felt nothing "
        f"{_verdict(not matched)}"
        + (f" (episodes matched: {', '.join(matched)})." if matched else "."),
    ]


def targets(result: SweepResult, sets: dict[str, dict[str, str]], wall_s: float) -> list[str]:
    """The issue's targets, each with the numbers that decide it."""
    lines = [line for label, names in sets.items() for line in _set_targets(result, label, names)]
    heldout = sets["heldout"]
    held = [s for s in result.summaries if s.configuration in heldout]
    single = [s for s in held if s.policy == BEST and s.configuration.startswith("single")]
    felt = sum(bool(felt_within(s, BUDGET.prior + BUDGET.exploration)) for s in single)
    empty = [s for s in held if s.configuration.startswith("empty")]
    false = sorted({s.policy for s in empty if at_mark(s, "fp_area_mm2", None) > 0})
    claimed = f" (claimed by {', '.join(f'`{p}`' for p in false)})." if false else "."
    return [
        *lines,
        f"- Single bead: `{BEST}` feels it within the exploration budget (24 presses) in most "
        f"episodes {_verdict(felt > len(single) / 2)} ({felt} of {len(single)}).",
        f"- Empty plate: no policy's map claims a group at the end {_verdict(not false)}{claimed}",
        f"- The full benchmark in under 30 minutes here {_verdict(wall_s < 1800)} "
        f"({wall_s / 60:.1f} min: the episodes' own wall times over the workers).",
    ]


def figure_recall(result: SweepResult, names: Sequence[str], title: str, path: Path) -> Path:
    """Share of bead groups found against presses, mean over episodes, per method."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(8, 4.5), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots()
    # Okabe-Ito's colour-blind-safe eight, then three of Tol's muted scheme.
    palette = [
        "#0072B2",
        "#D55E00",
        "#009E73",
        "#CC79A7",
        "#E69F00",
        "#56B4E9",
        "#F0E442",
        "#000000",
        "#882255",
        "#44AA99",
        "#999933",
    ]
    for index, policy in enumerate(result.policies()):
        rows = [
            s.series["recall_groups"]
            for s in result.summaries
            if s.policy == policy and s.configuration in names and s.groups
        ]
        if not rows:
            continue
        curve = np.nanmean(np.array(rows, dtype=float), axis=0)
        style = "--" if policy in ("proposed", "random") else "-"
        presses = np.arange(1, curve.size + 1)
        axes.plot(presses, curve, style, color=palette[index % len(palette)], label=policy)
    axes.axvline(BUDGET.prior + 0.5, color="grey", linewidth=0.8)
    axes.axvline(BUDGET.prior + BUDGET.exploration + 0.5, color="grey", linewidth=0.8)
    axes.set(
        title=title,
        xlabel="presses (lines: end of the prior, end of exploration)",
        ylabel="share of bead groups found (p > 0.5)",
        ylim=(0, 1.02),
    )
    axes.legend(fontsize="small", ncol=3)
    axes.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scheduler", help="Dask scheduler address (default: local processes)")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "policies")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    args = parser.parse_args()
    scheduler = args.scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    methods = [m for m in args.methods.split(",") if m]
    started = time.perf_counter()
    result = run_sweep(
        plan(args.seeds, methods),
        args.out,
        sim_rig,
        engine="dask" if scheduler else "process",
        workers=args.workers,
        scheduler=scheduler,
    )
    wall = time.perf_counter() - started
    sets = plates()
    report = {"wall_s": wall, "commit": commit(), "sets": {}}
    lines = [
        f"Written by `benchmarks/policies.py` at commit `{commit()}` on "
        f"{time.strftime('%Y-%m-%d')}; machine: {machine()}.",
        "",
        f"{len(result.summaries)} episodes: {len(methods)} methods x "
        f"({len(sets['bundled'])} bundled + {len(sets['heldout'])} held-out plates) x "
        f"{args.seeds} seeds, budget 8 + 16 + 48 (the paper's phases up to +64 samples past the "
        f"prior). The episodes took {sum(s.wall_s for s in result.summaries) / 60:.0f} min of "
        f"worker time ({args.workers} workers); this invocation ran for {wall:.0f} s (a rerun "
        "only reads the finished episodes).",
    ]
    for label, names in sets.items():
        rows = leaderboard(result, list(names))
        report["sets"][label] = rows
        lines += ["", f"### Leaderboard, {label} plates ({len(names)})", ""]
        lines += leaderboard_markdown(rows)
        lines += ["", f"Paired against `{BASELINE}` (pairs: configuration x seed):", ""]
        lines += paired_markdown(result, list(names), BASELINE)
        lines += ["", f"Bounds and presses until, {label} plates:", ""]
        lines += bounds_markdown(result, list(names))
        title, path = f"Bead groups found, {label} plates", FIGURES / f"recall_{label}.png"
        figure = figure_recall(result, list(names), title, path)
        lines += ["", f"![recall_{label}](benchmarks/figures/{figure.name})"]
    lines += ["", "### Single beads and empty plates (held-out set)", ""]
    lines += single_and_empty(result, sets["heldout"])
    lines += ["", "### The targets", ""]
    lines += targets(result, sets, sum(s.wall_s for s in result.summaries) / args.workers)
    publish(RESULTS, report, args.markdown, lines, "benchmarks/policies.py")


if __name__ == "__main__":
    main()
