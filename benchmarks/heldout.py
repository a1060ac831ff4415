"""Issue 19's targets on the fresh held-out set: the best policy against the raster and random.

Runs (or resumes) the methods once on `new_heldout_set()` (every family, plates no tuning looked
at) with a budget long enough for the raster to find every group (+128 past the prior), and on the
empty plate over many seeds; writes the paired tests at every checkpoint, the presses until every
group is found with IoU >= 0.5 against the raster's, the lone beads against the coverage bound and
the empty plate's false groups into BENCHMARKS.md and benchmarks/results/heldout.json.

    python benchmarks/heldout.py [--best search-map] [--seeds 3] [--empty-seeds 30] [--workers 2]

``--set third`` runs the third held-out set (`third_heldout_set()`, `THIRD_HELDOUT_SEED`: more
single and sparse plates) into its own directory, results file and BENCHMARKS.md block; the
default ``--set new`` is the fresh set's run as it was. ``--set fourth`` runs the fourth
(`fourth_heldout_set()`, `FOURTH_HELDOUT_SEED`, the third's make-up) likewise, ``--set fifth``
the fifth (`fifth_heldout_set()`: run it with ``--per-family 3 --lone 12``, three times the
fourth's plates), ``--set sixth`` the sixth (`sixth_heldout_set()`, the fifth's make-up on a new
seed, after the footprint was measured again), ``--set seventh`` the seventh (the same make-up on
another seed, after `search-footprint-mapped` was added), ``--set eighth`` the eighth (the same
make-up on another seed, no method changed). ``--empty-first N`` starts the
empty plate's rig seeds at N: seeds 0-29 replay the same episodes in every set. ``--foam
reference`` runs a set under the `reference` foam calibration (`palpate.sim.calibration`; the
rig reports that calibration's footprint, which the policies read, and the coverage bound uses
it) into its own directory, results file and block; the default `paper` calibration's stay as
they were.
``--families single,sparse`` runs only those families' plates (and the empty plate only if it is
named), into their own directory, results file and block, with the tables of lone beads only:
what a budget longer than the set's says of the coverage bound (the first presses are the set's
own episodes again, press for press). ``--rerun footprint96`` runs a set again after a change
named in `RERUNS` into its own directory, results file and block (the policies that do not read
the footprint press as they did). A killed
run resumes where it stopped; ``--report-only`` writes the tables from the episodes finished so
far without running any.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from common import ROOT, commit, machine, publish

from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.sweeps.bounds import (
    family_of,
    holes_per_press,
    presses_to,
    reach,
)
from palpate.explore.sweeps.compare import at_mark, compare, winnable
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.reading import load_sweep
from palpate.explore.sweeps.summaries import SweepResult
from palpate.explore.views.tables import markdown_lines, text_table
from palpate.sim.calibration import CALIBRATIONS, DEFAULT_CALIBRATION
from palpate.sim.families import (
    EIGHTH_HELDOUT_SEED,
    FAMILIES,
    FIFTH_HELDOUT_SEED,
    FOURTH_HELDOUT_SEED,
    NEW_HELDOUT_SEED,
    NINTH_HELDOUT_SEED,
    SEVENTH_HELDOUT_SEED,
    SIXTH_HELDOUT_SEED,
    THIRD_HELDOUT_SEED,
    eighth_heldout_set,
    fifth_heldout_set,
    fourth_heldout_set,
    generate_family,
    lone_heavy_set,
    new_heldout_set,
    ninth_heldout_set,
    seventh_heldout_set,
    sixth_heldout_set,
    third_heldout_set,
)
from palpate.sim.params import measured_footprint
from palpate.sim.plate import BeadConfiguration, PlateGeometry
from palpate.sim.rig import calibrated_rig

MARKS = (8, 16, 32, 64)
# Why a set may be run again into its own run (--rerun TAG): the change each tag stands for.
RERUNS = {"footprint96": "with the footprint measured from 288 presses an offset (was 96)"}
AGAINST = ("raster", "random")
METHODS = ("proposed", "random", "raster", "proposed-lse")
LONE = ("single", "sparse")  # families of lone beads: judged against the coverage bound
WON_SHARE, P_LEVEL = 0.7, 0.01
RESULTS = ROOT / "benchmarks" / "results" / "heldout.json"


class HeldoutSet(NamedTuple):
    """One held-out set: its seed, its plates, and where its run and results go.

    Attributes:
        name: ``new`` (the fresh set, run once), a numbered one (``third`` to ``ninth``) or
            ``dev``.
        seed: The set's seed in `palpate.sim.families`.
        draw: ``(per_family, lone_per_family) -> plates`` (the fresh set has no lone count).
        label: How the generated text names it.
        methods: The methods run beside the best policy.
        results: The results JSON.
        out: The default run directory.
        script: The name of its generated block in BENCHMARKS.md.
    """

    name: str
    seed: int
    draw: Callable[[int, int], dict[str, BeadConfiguration]]
    label: str
    methods: tuple[str, ...]
    results: Path
    out: Path
    script: str


def _numbered(
    name: str,
    seed: int,
    draw: Callable[[int, int], dict[str, BeadConfiguration]],
    label: str,
    methods: tuple[str, ...],
) -> HeldoutSet:
    """A numbered set (``--set NAME``): its results, runs and block are named after it."""
    return HeldoutSet(
        name,
        seed,
        draw,
        label,
        methods,
        ROOT / "benchmarks" / "results" / f"heldout-{name}.json",
        ROOT / "runs" / f"heldout-{name}",
        f"benchmarks/heldout.py --set {name}",
    )


SETS = {
    "new": HeldoutSet(
        "new",
        NEW_HELDOUT_SEED,
        lambda per_family, _lone: new_heldout_set(per_family),
        "The fresh held-out set (`new_heldout_set()`",
        METHODS,
        RESULTS,
        ROOT / "runs" / "heldout",
        "benchmarks/heldout.py",
    ),
    "third": _numbered(
        "third",
        THIRD_HELDOUT_SEED,
        third_heldout_set,
        "The third held-out set (`third_heldout_set()`, more single and sparse plates",
        ("proposed", "random", "raster", "search-map"),
    ),
    "fourth": _numbered(
        "fourth",
        FOURTH_HELDOUT_SEED,
        fourth_heldout_set,
        "The fourth held-out set (`fourth_heldout_set()`, the third set's make-up",
        ("proposed", "random", "raster", "search-footprint"),
    ),
    "fifth": _numbered(
        "fifth",
        FIFTH_HELDOUT_SEED,
        fifth_heldout_set,
        "The fifth held-out set (`fifth_heldout_set()`, three times the fourth set's plates",
        ("proposed", "random", "raster"),
    ),
    "sixth": _numbered(
        "sixth",
        SIXTH_HELDOUT_SEED,
        sixth_heldout_set,
        "The sixth held-out set (`sixth_heldout_set()`, the fifth set's make-up, after the "
        "footprint was measured again",
        ("proposed", "random", "raster"),
    ),
    "seventh": _numbered(
        "seventh",
        SEVENTH_HELDOUT_SEED,
        seventh_heldout_set,
        "The seventh held-out set (`seventh_heldout_set()`, the fifth set's make-up, after "
        "`search-footprint-mapped` was added",
        ("proposed", "random", "raster", "search-footprint-paced"),
    ),
    "eighth": _numbered(
        "eighth",
        EIGHTH_HELDOUT_SEED,
        eighth_heldout_set,
        "The eighth held-out set (`eighth_heldout_set()`, the fifth set's make-up, no method "
        "changed since the seventh",
        ("proposed", "random", "raster", "search-footprint-paced"),
    ),
    "ninth": _numbered(
        "ninth",
        NINTH_HELDOUT_SEED,
        ninth_heldout_set,
        "The ninth held-out set (`ninth_heldout_set()`, the fifth set's make-up, after the "
        "footprint was measured around nine holes and `search-footprint-late` was added",
        ("proposed", "random", "raster", "search-footprint-paced", "search-footprint-late"),
    ),
    # The third set's make-up drawn from the development seed: a tuning plate set that runs
    # this script end to end (the held-out seeds' plates stay unseen).
    "dev": HeldoutSet(
        "dev",
        1,
        lambda per_family, lone: lone_heavy_set(1, per_family, lone),
        "The development seed in the third set's make-up (`lone_heavy_set(1)`: tuning plates",
        ("proposed", "random", "raster", "search-map"),
        ROOT / "benchmarks" / "results" / "heldout-dev.json",
        ROOT / "runs" / "heldout-dev",
        "benchmarks/heldout.py --set dev",
    ),
}


def under_foam(held: HeldoutSet, foam: str) -> HeldoutSet:
    """``held`` under a foam calibration: its own run directory, results file and block.

    The default calibration's are the set's own, so the runs already reported stay where they are.
    """
    if foam == DEFAULT_CALIBRATION:
        return held
    return held._replace(
        label=f"{held.label}, under the `{foam}` foam calibration",
        results=held.results.with_name(f"{held.results.stem}-{foam}{held.results.suffix}"),
        out=held.out.with_name(f"{held.out.name}-{foam}"),
        script=f"{held.script} --foam {foam}",
    )


def as_rerun(held: HeldoutSet, tag: str, why: str) -> HeldoutSet:
    """``held`` run again after a change (``why``): its own run directory, results file and block.

    The set's own run, results and block stay as they were, so the two read side by side.
    """
    return held._replace(
        label=f"{held.label}; run again {why}",
        results=held.results.with_name(f"{held.results.stem}-{tag}{held.results.suffix}"),
        out=held.out.with_name(f"{held.out.name}-{tag}"),
        script=f"{held.script} --rerun {tag}",
    )


def only_families(held: HeldoutSet, families: Sequence[str]) -> HeldoutSet:
    """``held`` with only ``families``' plates: its own run directory, results file and block."""
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown:
        raise SystemExit(f"--families: unknown {unknown}; use some of {', '.join(FAMILIES)}")
    tag = "-".join(families)

    def draw(per_family: int, lone: int) -> dict[str, BeadConfiguration]:
        return {n: c for n, c in held.draw(per_family, lone).items() if family_of(n) in families}

    return held._replace(
        draw=draw,
        label=f"{held.label}; its {', '.join(families)} plates only",
        results=held.results.with_name(f"{held.results.stem}-{tag}{held.results.suffix}"),
        out=held.out.with_name(f"{held.out.name}-{tag}"),
        script=f"{held.script} --families {','.join(families)}",
    )


def plan(
    methods: Sequence[str],
    seeds: int,
    per_family: int,
    budget: Budget,
    held: HeldoutSet = SETS["new"],
    lone: int = 5,
) -> SweepPlan:
    """Every method on the held-out set's plates (the empty plate runs on its own)."""
    drawn = held.draw(per_family, lone).items()
    texts = {n: c.to_text() for n, c in drawn if family_of(n) != "empty"}
    settings = EpisodeSettings(save_images=False)
    return SweepPlan(texts, [PolicySpec(m) for m in methods], range(seeds), budget, settings)


def empty_plan(
    methods: Sequence[str],
    seeds: int,
    budget: Budget,
    seed: int = NEW_HELDOUT_SEED,
    first: int = 0,
) -> SweepPlan:
    """Every method on the empty plate over ``seeds`` rig seeds from ``first`` (false groups)."""
    empty = generate_family("empty", np.random.default_rng([seed, 0, 0])).to_text()
    settings = EpisodeSettings(save_images=False)
    specs = [PolicySpec(m) for m in methods]
    return SweepPlan({"empty-0": empty}, specs, range(first, first + seeds), budget, settings)


def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.mean(finite)) if finite else math.nan


def checkpoint_rows(result: SweepResult) -> list[str]:
    """Mean AP and share of groups found per policy at every checkpoint."""
    head = ["policy", "episodes"] + [f"AP +{k}" for k in MARKS] + [f"groups +{k}" for k in MARKS]
    head += ["AP end", "groups end"]
    lines = []
    for policy in result.policies():
        rows = [s for s in result.summaries if s.policy == policy]
        cells = [policy, str(len(rows))]
        cells += [f"{_mean([at_mark(s, 'ap_clusters', k) for s in rows]):.3f}" for k in MARKS]
        cells += [f"{_mean([at_mark(s, 'recall_groups', k) for s in rows]):.2f}" for k in MARKS]
        cells.append(f"{_mean([at_mark(s, 'ap_clusters', None) for s in rows]):.3f}")
        cells.append(f"{_mean([at_mark(s, 'recall_groups', None) for s in rows]):.2f}")
        lines.append(cells)
    return markdown_lines(text_table("checkpoints", head, lines))


def paired(result: SweepResult, best: str) -> tuple[list[str], bool, list[str]]:
    """``best`` against each baseline on AP and groups found at every checkpoint.

    Returns:
        The table's lines; whether the target is met; and where it is out of any policy's
        reach: the baseline and mark at which fewer than `WON_SHARE` of the pairs can be won
        on groups found, because the baseline had found every group in the rest.
    """
    head = ["against", "metric"] + [f"+{k}: won/tied/lost (won; winnable), p" for k in MARKS]
    lines, out_of_reach = [], []
    met = True
    for against in AGAINST:
        if not compare(result, best, against, "ap_clusters", None).pairs:
            met = False  # a baseline not run: the target is not measured
            continue
        for metric, label in (("ap_clusters", "AP"), ("recall_groups", "groups found")):
            cells = [against, label]
            for k in MARKS:
                c = compare(result, best, against, metric, k)
                ok = c.share_won >= WON_SHARE and c.p_value < P_LEVEL and c.mean_difference > 0
                met &= ok
                lost = c.pairs - c.won - c.tied
                cell = f"{c.won}/{c.tied}/{lost} ({c.share_won:.0%}"
                if metric == "recall_groups" and c.pairs:
                    reachable = winnable(result, best, against, metric, k, 1.0) / c.pairs
                    cell += f"; {reachable:.0%}"
                    if reachable < WON_SHARE:
                        out_of_reach.append(f"{against} +{k} ({reachable:.0%})")
                cells.append(f"{cell}), p={c.p_value:.2g}")
            lines.append(cells)
    return markdown_lines(text_table(f"paired/{best}", head, lines)), met, out_of_reach


def _median_until(rows: Sequence, until) -> tuple[float, int, int]:
    got = reach(rows, until)
    return got.median_presses, got.reached, got.episodes


def every_group_with_iou(s) -> int | None:
    """Presses until every group is found and IoU >= 0.5 (both at once)."""
    every, iou = presses_to(s, "recall_groups", 1.0), presses_to(s, "iou_clusters", 0.5)
    return None if every is None or iou is None else max(every, iou)


def large_objects(result: SweepResult, best: str) -> tuple[list[str], dict[str, float]]:
    """Per family of objects larger than one hole: presses until every group at IoU >= 0.5."""
    families = sorted({family_of(s.configuration) for s in result.summaries} - set(LONE))
    lines = [
        "| family | "
        + " | ".join(result.policies())
        + f" | {best} / raster, where the raster got there |",
        "|" + "---|" * (len(result.policies()) + 2),
    ]
    ratios: dict[str, float] = {}
    for family in families:
        mine = [s for s in result.summaries if family_of(s.configuration) == family]
        cells = []
        for policy in result.policies():
            rows = [s for s in mine if s.policy == policy]
            median, got, of = _median_until(rows, every_group_with_iou)
            cells.append(f"{'-' if math.isnan(median) else f'{median:g}'} ({got}/{of})")
        pairs = [
            (every_group_with_iou(s), raster)
            for s in mine
            if s.policy == best and (raster := raster_of(mine, s)) is not None
        ]
        found = [a / b for a, b in pairs if a is not None]
        missed = sum(a is None for a, _ in pairs)
        ratio = float(np.median(found + [math.inf] * missed)) if pairs else math.nan
        ratios[family] = ratio
        cells.append(f"{ratio:.2f} over {len(pairs)} episodes" if pairs else "-")
        lines.append(f"| {family} | " + " | ".join(cells) + " |")
    return lines, ratios


def raster_of(rows: Sequence, summary) -> int | None:
    """The raster's presses until every group at IoU >= 0.5 on ``summary``'s plate and seed."""
    for s in rows:
        if s.policy == "raster" and (s.configuration, s.seed) == (
            summary.configuration,
            summary.seed,
        ):
            return every_group_with_iou(s)
    return None


def lone_beads(
    result: SweepResult, best: str, foam: str = DEFAULT_CALIBRATION
) -> tuple[list[str], dict[str, float]]:
    """Single and sparse plates: presses until every bead is found against the coverage bound.

    The bound: a press probes at most m holes weighted by P(felt) (the measured footprint), so k
    presses find one given bead with probability at most k m / N; all b lone beads at once with
    at most (k m / N)^b, whose median is at k = N / m 0.5^(1 / b). The footprint is ``foam``'s,
    the one the rig reported.
    """
    plate = PlateGeometry()
    holes = plate.rows * plate.cols
    per_press = holes_per_press(measured_footprint(plate.press_depth_mm, foam), plate.pitch_mm)
    lines = [
        f"Coverage bound: a press probes at most {per_press:.2f} of the {holes} holes weighted by "
        "P(felt); b lone beads are all found with probability at most (k m / N)^b, median at "
        "k = N / m 0.5^(1/b).",
        "",
        "| family | policy | median presses until every bead is found (got there) | "
        "median bound | ratio |",
        "|---|---|---|---|---|",
    ]
    ratios: dict[str, float] = {}
    for family in LONE:
        mine = [s for s in result.summaries if family_of(s.configuration) == family and s.groups]
        if not mine:
            continue
        bound = float(np.median([holes / per_press * 0.5 ** (1 / s.groups) for s in mine]))
        for policy in result.policies():
            rows = [s for s in mine if s.policy == policy]
            median, got, of = _median_until(rows, lambda s: presses_to(s, "recall_groups", 1.0))
            if got < of:  # an episode that never got there counts as beyond the budget
                counted = [presses_to(s, "recall_groups", 1.0) for s in rows]
                median = float(np.median([c if c is not None else math.inf for c in counted]))
            ratio = median / bound
            if policy == best:
                ratios[family] = ratio
            lines.append(
                f"| {family} | {policy} | {median:g} ({got}/{of}) | {bound:.0f} | {ratio:.2f} |"
            )
    return lines, ratios


def empty_plate(result: SweepResult) -> tuple[list[str], dict[str, int]]:
    """Per policy: episodes whose final map claims a group (p > 0.5) on the empty plate."""
    lines = [
        "| policy | episodes with a false group at the end | largest false area at the end, mm^2 |",
        "|---|---|---|",
    ]
    false: dict[str, int] = {}
    for policy in result.policies():
        areas = [at_mark(s, "fp_area_mm2", None) for s in result.summaries if s.policy == policy]
        false[policy] = sum(a > 0 for a in areas)
        lines.append(f"| {policy} | {false[policy]}/{len(areas)} | {max(areas, default=0):.0f} |")
    return lines, false


def _verdict(met: bool) -> str:
    return "**met**" if met else "**not met**"


def target_lines(
    best: str,
    won: bool,
    large_ratios: dict[str, float],
    lone_ratios: dict[str, float],
    false_groups: int,
    seeds: str,
    out_of_reach: Sequence[str] = (),
) -> list[str]:
    """The issue's targets, one line each, with what was measured and whether each is met."""
    reach_note = (
        ""
        if not out_of_reach
        else "; on groups found no policy could win that share against "
        + ", ".join(out_of_reach)
        + " (the share of pairs in which the baseline had not found every group)"
    )
    return [
        f"- `{best}` beats the raster and random on AP and groups found at every checkpoint "
        f"(at least {WON_SHARE:.0%} of pairs won, Wilcoxon p < {P_LEVEL}): {_verdict(won)}"
        f"{reach_note}.",
        "- Objects larger than one hole, every group at IoU >= 0.5 in at most half the raster's "
        "presses (median ratio <= 0.5): "
        + ", ".join(f"{f} {r:.2f}" for f, r in large_ratios.items())
        + f" ({_verdict(all(r <= 0.5 for r in large_ratios.values()))}).",
        lone_target(lone_ratios),
        f"- Empty plate, no false group at the end in any of {seeds}: {false_groups} episodes "
        f"with one ({_verdict(false_groups == 0)}).",
    ]


def lone_target(ratios: dict[str, float]) -> str:
    """The lone beads' target line: each family's median ratio to the coverage bound."""
    return (
        "- Lone beads within 1.25x the coverage bound's presses (median): "
        + ", ".join(f"{f} {r:.2f}" for f, r in ratios.items())
        + f" ({_verdict(all(r <= 1.25 for r in ratios.values()))})."
    )


def set_tables(
    held: SweepResult, empty: SweepResult, best: str, foam: str, seeds: str, on: str = ""
) -> tuple[list[str], list[str], dict[str, Any]]:
    """A set's tables (Markdown lines), its targets, and what they measured.

    Args:
        held: The episodes on the set's plates.
        empty: The episodes on the empty plate.
        best: The policy named best before the run.
        foam: The calibration the set ran under (the coverage bound's footprint).
        seeds: How the tables name the empty plate's rig seeds.
        on: The map the metrics are of, as the text names it ("": the classifier's).
    """
    pair_lines, won, out_of_reach = paired(held, best)
    large, large_ratios = large_objects(held, best)
    lone, lone_ratios = lone_beads(held, best, foam)
    empty_lines, false = empty_plate(empty)
    lines = [
        *checkpoint_rows(held),
        "",
        f"`{best}` paired against the baselines (pairs: plate x seed; on groups found, "
        "winnable is the share of pairs in which the baseline had not found every group, the "
        "most any policy could win):",
        "",
        *pair_lines,
        "",
        f"Presses until every group is found with IoU >= 0.5{f' on the {on}' if on else ''}, "
        "median over the episodes that got there (got there / episodes):",
        "",
        *large,
        "",
        *lone,
        "",
        "Empty plate:",
        "",
        *empty_lines,
    ]
    targets = target_lines(
        best, won, large_ratios, lone_ratios, false.get(best, 0), seeds, out_of_reach
    )
    measured = {"large_ratios": large_ratios, "lone_ratios": lone_ratios, "false_groups": false}
    measured["out_of_reach"] = out_of_reach
    return lines, targets, measured


def _stages(
    args: argparse.Namespace, methods: list[str], on_empty: list[str]
) -> list[tuple[str, list[str], list[str]]]:
    """(directory suffix, methods on the plates, methods on the empty plate) per stage.

    One stage by default; with ``--first`` the named methods run first (the plates, then the
    empty plate with the best policy alone), so that a run cut short still pairs them.
    """
    if not args.first:
        return [("", methods, on_empty)]
    first = list(dict.fromkeys([args.best, *args.first.split(",")]))
    rest = [m for m in methods if m not in first]
    return [
        ("-1", first, [args.best]),
        ("-2", rest, [m for m in on_empty if m != args.best]),
    ]


def _seeds(args: argparse.Namespace) -> str:
    """The empty plate's rig seeds, as the tables name them."""
    if not args.empty_first:
        return f"{args.empty_seeds} seeds"
    last = args.empty_first + args.empty_seeds - 1
    return f"{args.empty_seeds} seeds ({args.empty_first}-{last})"


def _planned(sweep: SweepPlan) -> int:
    """Episodes a sweep plan runs."""
    return len(sweep.configurations) * len(sweep.policies) * len(sweep.seeds)


def _recorded_wall(results: Path, default: float) -> float:
    """The wall clock the set's results file recorded for its run (``default`` if none)."""
    try:
        return float(json.loads(results.read_text())["wall_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return default


def _report_only_note(report_only: bool, finished: int, planned: int) -> str:
    """How a report of recorded episodes says what it read (the sentence's end)."""
    if not report_only:
        return "."
    if finished < planned:
        return f", tables of the {finished} of {planned} episodes finished so far."
    return ", tables written again from the recorded episodes."


def _merged(directory: Path, parts: Sequence[SweepResult | None]) -> SweepResult:
    """The stages' finished episodes as one result."""
    summaries = [s for part in parts if part is not None for s in part.summaries]
    return SweepResult(directory, summaries)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--best", default="search-map", help="the policy named best beforehand")
    parser.add_argument("--set", choices=sorted(SETS), default="new", help="which held-out set")
    parser.add_argument("--methods", default="", help="methods beside the best (default: set's)")
    parser.add_argument("--empty-methods", default="", help="on the empty plate (default: all)")
    parser.add_argument("--report-only", action="store_true", help="tables of finished episodes")
    parser.add_argument("--first", default="", help="methods run first, with the best (stages)")
    parser.add_argument("--lone", type=int, default=5, help="single/sparse plates (third set)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--empty-seeds", type=int, default=30)
    parser.add_argument(
        "--empty-first",
        type=int,
        default=0,
        help="the empty plate's first rig seed (0-29 replay the same episodes every set)",
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--per-family", type=int, default=2, help="plates per family")
    parser.add_argument("--budget", default="8,16,112", help="P,E,M (a smoke run: 8,4,4)")
    parser.add_argument("--out", type=Path, default=None, help="default: the set's")
    parser.add_argument(
        "--rerun",
        default="",
        help=f"run the set again into its own run, results and block ({', '.join(RERUNS)})",
    )
    parser.add_argument(
        "--families", default="", help="only these families' plates (lone-bead tables only)"
    )
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    parser.add_argument(
        "--foam",
        choices=sorted(CALIBRATIONS),
        default=DEFAULT_CALIBRATION,
        help="the simulated sensor's contact calibration (palpate.sim.calibration)",
    )
    args = parser.parse_args()
    held_set = under_foam(SETS[args.set], args.foam)
    if args.rerun:
        if args.rerun not in RERUNS:
            raise SystemExit(f"--rerun: unknown {args.rerun!r}; use one of {', '.join(RERUNS)}")
        held_set = as_rerun(held_set, args.rerun, RERUNS[args.rerun])
    families = args.families.split(",") if args.families else []
    if families:
        held_set = only_families(held_set, families)
    rig = calibrated_rig(args.foam)
    out = args.out or held_set.out
    named = args.methods.split(",") if args.methods else held_set.methods
    methods = list(dict.fromkeys([*named, args.best]))
    on_empty = list(dict.fromkeys([*args.empty_methods.split(","), args.best]))
    on_empty = on_empty if args.empty_methods else methods
    budget = Budget(*(int(v) for v in args.budget.split(",")))
    started = time.perf_counter()
    stages = _stages(args, methods, on_empty)
    held_parts, empty_parts, planned = [], [], 0
    for suffix, stage_methods, stage_empty in stages:
        plates_dir, empty_dir = out / f"plates{suffix}", out / f"empty{suffix}"
        held_plan = plan(stage_methods, args.seeds, args.per_family, budget, held_set, args.lone)
        sweeps = [(held_plan, plates_dir, held_parts)]
        # No empty stage when --empty-methods named the best alone (it ran in the first stage)
        # or the families asked for leave it out.
        if stage_empty and (not families or "empty" in families):
            empty_sweep = empty_plan(
                stage_empty, args.empty_seeds, budget, held_set.seed, args.empty_first
            )
            sweeps.append((empty_sweep, empty_dir, empty_parts))
        for sweep, directory, parts in sweeps:
            planned += _planned(sweep)
            if not args.report_only:
                parts.append(run_sweep(sweep, directory, rig, workers=args.workers))
            elif directory.is_dir():
                parts.append(load_sweep(directory))
    held, empty = _merged(out / "plates", held_parts), _merged(out / "empty", empty_parts)
    wall = time.perf_counter() - started
    if args.report_only:  # the run's own wall clock, not the report's
        wall = _recorded_wall(held_set.results, wall)
    worker_min = sum(s.wall_s for s in held.summaries + empty.summaries) / 60
    if families:  # a part of the set: its lone beads, not the set's targets
        lone_lines, ratios = lone_beads(held, args.best, args.foam)
        body, targets = [*checkpoint_rows(held), "", *lone_lines], [lone_target(ratios)]
    else:
        body, targets, _ = set_tables(held, empty, args.best, args.foam, _seeds(args))
        targets.append(
            f"- The whole benchmark under 30 min here: {worker_min / args.workers:.1f} min "
            f"({_verdict(worker_min / args.workers < 30)})."
        )
    plates = sorted({s.configuration for s in held.summaries})
    lines = [
        f"Written by `benchmarks/heldout.py` at commit `{commit()}` on "
        f"{time.strftime('%Y-%m-%d')}; machine: {machine()}.",
        "",
        f"{held_set.label}, seed {held_set.seed}, run once after "
        f"the methods were fixed): {len(plates)} plates of {len({family_of(p) for p in plates})} "
        f"families x {args.seeds} seeds, budget {budget.prior} + {budget.exploration} + "
        f"{budget.mapping} (+{budget.total - budget.prior} past the prior)"
        + (
            ""
            if families and "empty" not in families
            else f", and the empty plate over {_seeds(args)}"
        )
        + f"; `{args.best}` was named the best policy before the run. "
        f"{worker_min:.0f} min of worker time ({args.workers} workers)"
        + _report_only_note(args.report_only, len(held.summaries) + len(empty.summaries), planned),
        "",
        *body,
        "",
        "Targets:",
        "",
        *targets,
    ]
    report = {"commit": commit(), "wall_s": wall, "best": args.best, "targets": targets}
    report |= {"set": held_set.name, "seed": held_set.seed, "episodes": len(held.summaries)}
    report |= {"foam": args.foam}
    publish(held_set.results, report, args.markdown, lines, held_set.script)


if __name__ == "__main__":
    main()
