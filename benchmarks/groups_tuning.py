"""Groups found and lone beads on tuning plates: search-footprint variants against the raster.

The third held-out set's make-up (`lone_heavy_set`: one plate of every family, four single and
four sparse) drawn from tuning seeds only, each policy in its own sweep, then won / tied / lost
with Wilcoxon p against the raster and `search-footprint`, and the lone-bead plates' episodes.

    python benchmarks/groups_tuning.py --policies raster,search-footprint [--plate-seeds 7,1729]
    python benchmarks/groups_tuning.py --report --policies raster,search-footprint,NAME

``--empty-seeds N`` also runs the empty plate over N seeds (false groups). ``--foam reference``
runs (and reports) the same under the `reference` foam calibration, into ``tSEED-reference``
and ``empty-reference``, with its own results file and section of BENCHMARKS.md; the `paper`
calibration's (the default) stay as they are. Held-out seeds are refused. `TUNING_SEEDS` lists
the plate seeds drawn for this (1729 was new: no plate of it had been drawn before).
``--report --site-map`` gives the tables under the map drawn on the holes (`site_maps.py`), with
presses until every group is found at IoU >= 0.5 per family, in a section of its own. A run
(without ``--report``) prints its tables and writes nothing, so that one process per policy
leaves the written sections alone; ``--report --tag NAME`` writes into a section and results file
of that name, beside the earlier rounds'.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from common import ROOT, commit, publish

from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.sweeps.bounds import presses_to, reach
from palpate.explore.sweeps.compare import at_mark, compare
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.reading import load_sweep
from palpate.explore.sweeps.summaries import EpisodeSpec, EpisodeSummary, SweepResult
from palpate.sim import SimRig
from palpate.sim.calibration import CALIBRATIONS, DEFAULT_CALIBRATION
from palpate.sim.families import (
    EIGHTH_HELDOUT_SEED,
    FIFTH_HELDOUT_SEED,
    FOURTH_HELDOUT_SEED,
    NEW_HELDOUT_SEED,
    NINTH_HELDOUT_SEED,
    SEVENTH_HELDOUT_SEED,
    SIXTH_HELDOUT_SEED,
    THIRD_HELDOUT_SEED,
    family_set,
    lone_heavy_set,
)
from palpate.sim.plate import BeadConfiguration, PlateGeometry
from palpate.sim.rig import calibrated_rig

# Plate seeds of this tuning: 7 (a tuning seed since round 3) and 1729 (drawn for it).
TUNING_SEEDS = (7, 1729)
HELD_OUT = (
    NEW_HELDOUT_SEED,
    THIRD_HELDOUT_SEED,
    FOURTH_HELDOUT_SEED,
    FIFTH_HELDOUT_SEED,
    SIXTH_HELDOUT_SEED,
    SEVENTH_HELDOUT_SEED,
    EIGHTH_HELDOUT_SEED,
    NINTH_HELDOUT_SEED,
)
MARKS = (8, 16, 32, 64)
BUDGET = Budget(8, 16, 80)  # the third held-out set's
OUT = ROOT / "runs" / "groups-tuning"
RESULTS = ROOT / "benchmarks" / "results" / "groups-tuning.json"
SCRIPT = "benchmarks/groups_tuning.py"
HOLES = np.asarray(PlateGeometry().object_region().sites)
# A press this close to a hole feels a bead there 78 % of the time or more (the squares' centres
# are 6.01 mm from their holes; the raster's rows sit 0.2 mm off them).
REACHED_MM = 6.25
# The deeper press of ``--deep``: its footprint feels a bead 6 mm off 95 times in 96 (12 mm: 75).
DEEP_MM = 12.5


def foam_suffix(foam: str) -> str:
    """``-NAME`` for a calibration other than the default (whose directories carry none)."""
    return "" if foam == DEFAULT_CALIBRATION else f"-{foam}"


def results_path(foam: str) -> Path:
    """The results JSON of a calibration's run."""
    return RESULTS.with_name(f"{RESULTS.stem}{foam_suffix(foam)}{RESULTS.suffix}")


def section(foam: str) -> str:
    """The name of a calibration's generated section of BENCHMARKS.md."""
    return SCRIPT if foam == DEFAULT_CALIBRATION else f"{SCRIPT} --foam {foam}"


def plates(seed: int) -> dict[str, str]:
    """The tuning plates of a plate seed, named ``FAMILY-I.tSEED`` (no empty plate)."""
    if seed in HELD_OUT:
        raise SystemExit(f"seed {seed} is a held-out set's: not for tuning")
    drawn = lone_heavy_set(seed, 1, 4)
    return {f"{n}.t{seed}": c.to_text() for n, c in drawn.items() if not n.startswith("empty")}


def family(configuration: str) -> str:
    """``sparse-2.t7`` -> ``sparse``."""
    return configuration.split(".")[0].rpartition("-")[0]


def deep_rig(spec: EpisodeSpec) -> SimRig:
    """The simulated rig pressing `DEEP_MM` deep (its footprint follows: `Rig.footprint`)."""
    plate = PlateGeometry(press_depth_mm=DEEP_MM)
    return SimRig(BeadConfiguration.parse(spec.plate), seed=spec.seed, plate=plate)


def run(
    policies: Sequence[str],
    seeds: Sequence[int],
    rig_seeds: int,
    empty: int,
    deep: bool = False,
    foam: str = DEFAULT_CALIBRATION,
) -> None:
    """Every policy on every plate seed's plates (one sweep per policy and seed), then empty.

    Policies are the outer loop, so a run cut short has the first ones on every plate seed.
    ``deep``: the lone-bead plates only, pressed `DEEP_MM` deep, into ``tSEED-deep``. ``foam``:
    the simulated sensor's calibration, into ``tSEED-FOAM`` unless it is the default.
    """
    settings = EpisodeSettings(save_images=False)
    suffix = "-deep" if deep else foam_suffix(foam)
    rig = deep_rig if deep else calibrated_rig(foam)
    for policy in policies:
        for seed in seeds:
            texts = plates(seed)
            if deep:
                texts = {n: t for n, t in texts.items() if family(n) in ("single", "sparse")}
            plan = SweepPlan(texts, [PolicySpec(policy)], range(rig_seeds), BUDGET, settings)
            run_sweep(plan, OUT / f"t{seed}{suffix}" / policy, rig, engine="inline")
    if empty:
        blank = {"empty": family_set(1, 1, ("empty",))["empty-0"].to_text()}
        for policy in policies:
            plan = SweepPlan(blank, [PolicySpec(policy)], range(empty), BUDGET, settings)
            run_sweep(plan, OUT / f"empty{suffix}" / policy, rig, engine="inline")


def gathered(
    policies: Sequence[str], seeds: Sequence[int], where: str = "", suffix: str = ""
) -> SweepResult:
    """The finished episodes of the policies on the plate seeds (or ``where``: ``empty``)."""
    summaries = []
    for directory in [OUT / where] if where else [OUT / f"t{s}{suffix}" for s in seeds]:
        for policy in policies:
            if (directory / policy).is_dir():
                summaries += load_sweep(directory / policy).summaries
    return SweepResult(OUT, summaries)


PAIRED = (("ap_clusters", "AP"), ("recall_groups", "groups found"))
WITH_IOU = (*PAIRED, ("iou_clusters", "IoU"))


def paired_lines(
    result: SweepResult, policy: str, against: str, metrics: Sequence[tuple[str, str]] = PAIRED
) -> list[str]:
    """Won / tied / lost, mean difference and Wilcoxon p of each metric at the marks."""
    lines = []
    for metric, label in metrics:
        cells = []
        for k in MARKS:
            c = compare(result, policy, against, metric, k)
            lost = c.pairs - c.won - c.tied
            cells.append(f"{c.won}/{c.tied}/{lost}, {c.mean_difference:+.3f}, p={c.p_value:.2g}")
        lines.append(f"| {policy} vs {against} | {label} | " + " | ".join(cells) + " |")
    return lines


def unreached(summary: EpisodeSummary, suffix: str = "") -> int | None:
    """Holes no press of the episode came within `REACHED_MM` of (None: steps not found)."""
    seed = summary.configuration.rpartition(".t")[2]
    steps = OUT / f"t{seed}{suffix}" / summary.policy / "episodes" / summary.key / "steps.jsonl"
    if not steps.is_file():
        return None
    presses = np.array([(r["x"], r["y"]) for r in map(json.loads, steps.open())])
    d = np.hypot(*(HOLES[:, None, :] - presses[None, :, :]).transpose(2, 0, 1))
    return int(np.count_nonzero(d.min(axis=1) > REACHED_MM))


def lone_lines(result: SweepResult, policies: Sequence[str], suffix: str = "") -> list[str]:
    """Single and sparse plates: episodes where the map found every bead, median presses."""
    lines = []
    for fam in ("single", "sparse"):
        for policy in policies:
            rows = [s for s in result.summaries if s.policy == policy]
            rows = [s for s in rows if family(s.configuration) == fam and s.groups]
            if not rows:
                continue
            counted = [presses_to(s, "recall_groups", 1.0) for s in rows]
            got = [c for c in counted if c is not None]
            median = float(np.median([c if c is not None else math.inf for c in counted]))
            holes = [h for s in rows if (h := unreached(s, suffix)) is not None]
            left = f"{np.median(holes):g} ({max(holes)})" if holes else "-"
            lines.append(f"| {fam} | {policy} | {len(got)}/{len(rows)} | {median:g} | {left} |")
    return lines


def means(result: SweepResult, policies: Sequence[str]) -> list[str]:
    """Mean AP and groups found at the marks per policy."""
    lines = []
    for policy in policies:
        rows = [s for s in result.summaries if s.policy == policy]
        ap = [np.nanmean([at_mark(s, "ap_clusters", k) for s in rows]) for k in MARKS]
        grouped = [s for s in rows if s.groups]
        groups = [np.nanmean([at_mark(s, "recall_groups", k) for s in grouped]) for k in MARKS]
        cells = [f"{v:.3f}" for v in ap] + [f"{v:.2f}" for v in groups]
        lines.append(f"| {policy} | {len(rows)} | " + " | ".join(cells) + " |")
    return lines


def site_mapped(policies: Sequence[str], seeds: Sequence[int], suffix: str = "") -> SweepResult:
    """The finished episodes of the policies on the plate seeds, scored with the site map."""
    from site_maps import scored  # it imports heldout: only when asked

    summaries = []
    for seed in seeds:
        directory = OUT / f"t{seed}{suffix}"
        if directory.is_dir():
            sweeps, _ = scored(directory, workers=2)
            summaries += [s for policy in policies for s in sweeps.get(policy, [])]
    return SweepResult(OUT, summaries)


def iou_lines(result: SweepResult, policies: Sequence[str]) -> list[str]:
    """Per family: presses until every group is found at IoU >= 0.5 (median, got there)."""
    from heldout import LONE, every_group_with_iou

    families = sorted({family(s.configuration) for s in result.summaries} - set(LONE))
    lines = ["| family | " + " | ".join(policies) + " |", "|---|" + "---|" * len(policies)]
    for fam in families:
        cells = []
        for policy in policies:
            rows = [s for s in result.summaries if s.policy == policy]
            got = reach([s for s in rows if family(s.configuration) == fam], every_group_with_iou)
            cells.append(got.cell())
        lines.append(f"| {fam} | " + " | ".join(cells) + " |")
    return lines


def report(
    policies: Sequence[str],
    seeds: Sequence[int],
    foam: str = DEFAULT_CALIBRATION,
    site_map: bool = False,
    against: Sequence[str] = ("raster", "search-footprint"),
    iou: bool = False,
) -> list[str]:
    """The tables, as Markdown lines (``foam``: of that calibration's episodes).

    Args:
        policies: The policies, in the tables' order.
        seeds: The plate seeds.
        foam: The calibration.
        site_map: Score with the map drawn on the holes.
        against: The policies each other one is paired against (those among ``policies``).
        iou: Pair IoU too, and give the presses until every group is found at IoU >= 0.5.
    """
    suffix = foam_suffix(foam)
    if site_map:
        result = site_mapped(policies, seeds, suffix)
    else:
        result = gathered(policies, seeds, suffix=suffix)
    marks = " | ".join(f"+{k}" for k in MARKS)
    wall = [s.wall_s for s in result.summaries]
    under = "" if foam == DEFAULT_CALIBRATION else f" under `--foam {foam}` at the 12 mm press"
    lines = [
        f"Written by `benchmarks/groups_tuning.py` at commit `{commit()}`{under}: plate seeds "
        f"{', '.join(map(str, seeds))} (`lone_heavy_set(seed, 1, 4)`: one plate of each family, "
        f"four single and four sparse; no empty plate) x rig seeds 0-2, budget {BUDGET.prior} + "
        f"{BUDGET.exploration} + {BUDGET.mapping} (the third held-out set's); "
        f"{sum(wall) / 60:.0f} min of episode time, one process"
        + (f" ({np.mean(wall):.1f} s an episode)." if wall else "."),
        "",
        f"| policy | episodes | AP {marks} | groups {marks} |",
        "|---|---|" + "---|" * 2 * len(MARKS),
        *means(result, policies),
        "",
        f"| pair | metric | {marks} (won/tied/lost, mean difference, Wilcoxon p) |",
        "|---|---|" + "---|" * len(MARKS),
    ]
    metrics = WITH_IOU if iou else PAIRED
    for other in [a for a in against if a in policies]:
        for policy in policies:
            if policy not in (other, "raster"):
                lines += paired_lines(result, policy, other, metrics)
    if iou and not site_map:
        lines += [
            "",
            "Presses until every group is found with IoU >= 0.5, median (got there / episodes):",
            "",
            *iou_lines(result, policies),
        ]
    if site_map:
        lines[0] += " Scored with the map drawn on the holes (`benchmarks/site_maps.py`)."
        return [
            *lines,
            "",
            "Presses until every group is found with IoU >= 0.5 on the site map, median (got "
            "there / episodes):",
            "",
            *iou_lines(result, policies),
        ]
    lines += [
        "",
        "| family | policy | episodes where the map found every bead | median presses "
        f"(never: inf) | holes no press came within {REACHED_MM:g} mm of at the end, median "
        "(most) |",
        "|---|---|---|---|---|",
        *lone_lines(result, policies, suffix),
    ]
    deep = gathered(policies, seeds, suffix="-deep")
    if deep.summaries and foam == DEFAULT_CALIBRATION:
        lines += [
            "",
            f"The same single and sparse plates pressed {DEEP_MM:g} mm deep (`--deep`):",
            "",
            "| family | policy | episodes where the map found every bead | median presses "
            "(never: inf) | holes no press came within 6.25 mm of at the end |",
            "|---|---|---|---|---|",
            *lone_lines(deep, policies, "-deep"),
        ]
    empties = [("empty", "12 mm"), ("empty-deep", f"{DEEP_MM:g} mm deep")]
    if foam != DEFAULT_CALIBRATION:
        empties = [(f"empty{suffix}", f"12 mm, `{foam}` calibration")]
    for where, label in empties:
        empty = gathered(policies, seeds, where)
        if not empty.summaries:
            continue
        lines += ["", f"| policy | empty plate, {label}: false group at the end |", "|---|---|"]
        for policy in policies:
            areas = [at_mark(s, "fp_area_mm2", None) for s in empty.summaries if s.policy == policy]
            if areas:
                lines.append(f"| {policy} | {sum(a > 0 for a in areas)}/{len(areas)} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", default="raster,search-footprint")
    parser.add_argument("--plate-seeds", default=",".join(map(str, TUNING_SEEDS)))
    parser.add_argument("--seeds", type=int, default=3, help="rig noise seeds per plate")
    parser.add_argument("--empty-seeds", type=int, default=0)
    parser.add_argument("--deep", action="store_true", help=f"lone plates, {DEEP_MM:g} mm deep")
    parser.add_argument(
        "--foam",
        choices=sorted(CALIBRATIONS),
        default=DEFAULT_CALIBRATION,
        help="the simulated sensor's contact calibration (palpate.sim.calibration)",
    )
    parser.add_argument("--report", action="store_true", help="tables of finished episodes only")
    parser.add_argument("--site-map", action="store_true", help="the tables under the site map")
    parser.add_argument(
        "--against",
        default="raster,search-footprint",
        help="--report: pair every other policy against these",
    )
    parser.add_argument("--iou", action="store_true", help="--report: pair IoU too")
    parser.add_argument(
        "--tag",
        default="",
        help="--report: write into a block and results file of this name (default: the first)",
    )
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    args = parser.parse_args()
    policies = args.policies.split(",")
    seeds = [int(s) for s in args.plate_seeds.split(",")]
    if args.deep and args.foam != DEFAULT_CALIBRATION:
        # Only the default calibration's footprint was measured at the deeper press.
        raise SystemExit(f"--deep runs the {DEFAULT_CALIBRATION} calibration only")
    for seed in seeds:
        plates(seed)  # refuses a held-out seed before anything runs
    if not args.report:
        run(policies, seeds, args.seeds, args.empty_seeds, args.deep, args.foam)
    lines = report(policies, seeds, args.foam, args.site_map, args.against.split(","), args.iou)
    if not args.report:  # one process per policy: a run prints, `--report` writes the tables
        print("\n".join(lines))
        return
    report_ = {"commit": commit(), "plate_seeds": seeds, "policies": policies, "markdown": lines}
    results, block = results_path(args.foam), section(args.foam)
    if args.site_map:
        results, block = results.with_stem(f"{results.stem}-site-map"), f"{block} --site-map"
    if args.tag:
        results, block = (
            results.with_stem(f"{results.stem}-{args.tag}"),
            f"{block} --tag {args.tag}",
        )
    publish(results, {**report_, "foam": args.foam}, args.markdown, lines, block)


if __name__ == "__main__":
    main()
