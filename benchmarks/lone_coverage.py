"""The lone plates' searches judged by what their presses looked at, not by where beads lay.

A held-out set's lone plates hold one to eight beads each, so the median presses until every bead
is found, over a dozen plates, moves with where those few beads lie. This script reads the
recorded presses of a held-out run's single and sparse plates and gives, per family and policy,
against the coverage bound: the measured presses until every bead was felt and found, and what
the measured footprint (as `sim.params` keeps it now) predicts for as many beads anywhere (the
search order's worth, free of the draw), beside a greedy design. It also holds the footprint's
prediction to what the presses felt, as a check of the simulated sensor on plates the footprint
was not measured on.

    python benchmarks/lone_coverage.py [--set fifth] [--foam paper] [--families single,sparse]

It presses nothing: it reads ``runs/`` as benchmarks/heldout.py left them (run that first).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from common import ROOT, commit, machine, publish
from heldout import LONE, SETS, only_families, under_foam

from palpate.explore.method.footprint import Footprint
from palpate.explore.method.soft_coverage import felt_at
from palpate.explore.sweeps.bounds import (
    all_felt_chance,
    family_of,
    first_reaching,
    greedy_design,
    hole_shares,
    holes_per_press,
    presses_to,
)
from palpate.explore.sweeps.reading import episode_directory, load_sweep
from palpate.explore.sweeps.summaries import EpisodeSummary
from palpate.sim.calibration import CALIBRATIONS, DEFAULT_CALIBRATION
from palpate.sim.params import measured_footprint
from palpate.sim.plate import BeadConfiguration, PlateGeometry

SCRIPT = "benchmarks/lone_coverage.py"
CHECK_BIN_MM = 0.5  # the footprint check's distance bins
CHECK_MIN_PRESSES = 20  # a bin with fewer presses is left out of the check
BOOTSTRAP_DRAWS = 4000  # resamples of the beads for the check's interval
BOOTSTRAP_SEED = 0
GREEDY_STEP_MM = 0.5  # the greedy design's candidate grid (the policies' is 2.5 mm)


@dataclass(frozen=True)
class LoneEpisode:
    """One recorded episode on a lone plate, in press counts (None: not within the episode).

    Attributes:
        configuration: The plate's name.
        family: ``single`` or ``sparse``.
        policy: Policy key.
        beads: Beads on the plate.
        found: Presses until the map found every bead (recall 1).
        felt: Presses until every bead had been felt by a press.
        anywhere: Presses until the footprint gives even odds that the presses felt as many
            beads placed at random holes (a policy that re-presses what it felt gains nothing
            here, unlike on the plate's own beads).
        bound: The coverage bound's median presses for that many beads.
        distances: ``(k, b)`` each press's distance to each bead, mm.
        first_felt: The press index that first felt each bead (None: none did).
    """

    configuration: str
    family: str
    policy: str
    beads: int
    found: int | None
    felt: int | None
    anywhere: int | None
    bound: float
    distances: np.ndarray
    first_felt: tuple[int | None, ...]


def _presses(directory: Path) -> tuple[np.ndarray, str]:
    """The episode's press positions in order (mm) and its plate's text."""
    steps = [json.loads(line) for line in (directory / "steps.jsonl").read_text().splitlines()]
    run = json.loads((directory / "run.json").read_text())
    return np.array([(s["x"], s["y"]) for s in steps]), run["rig"]["identity"]["configuration"]


def _holes(plate: PlateGeometry) -> np.ndarray:
    """``(N, 2)`` every hole's centre, mm."""
    rows, cols = np.meshgrid(np.arange(plate.rows), np.arange(plate.cols), indexing="ij")
    return plate.hole_centres_mm(rows.ravel(), cols.ravel())


def lone_episodes(sweep_dir: Path, foam: str) -> list[LoneEpisode]:
    """Every recorded episode of ``sweep_dir`` on a single or sparse plate."""
    plate = PlateGeometry()
    holes = _holes(plate)
    footprint = measured_footprint(plate.press_depth_mm, foam)
    per_press = holes_per_press(footprint, plate.pitch_mm)
    episodes = []
    for s in load_sweep(sweep_dir).summaries:
        if family_of(s.configuration) not in LONE or not s.groups:
            continue
        presses, text = _presses(episode_directory(sweep_dir, s.key))
        beads = BeadConfiguration.parse(text, plate=plate).centres_mm(plate)
        shares = hole_shares(footprint, presses, holes)
        episodes.append(
            LoneEpisode(
                s.configuration,
                family_of(s.configuration),
                s.policy,
                len(beads),
                presses_to(s, "recall_groups", 1.0),
                _all_felt(s),
                first_reaching(all_felt_chance(shares, len(beads))),
                len(holes) / per_press * 0.5 ** (1 / len(beads)),
                np.hypot(*(presses[:, None, :] - beads[None, :, :]).transpose(2, 0, 1)),
                tuple(s.first_felt),
            )
        )
    return episodes


def _all_felt(summary: EpisodeSummary) -> int | None:
    if not summary.first_felt or any(f is None for f in summary.first_felt):
        return None
    return max(f for f in summary.first_felt if f is not None) + 1


def _median(values: Sequence[int | None]) -> float:
    """The median press count, an episode that never got there counting as beyond the budget."""
    return float(np.median([math.inf if v is None else v for v in values]))


def _cell(values: Sequence[int | None], bound: float) -> str:
    median = _median(values)
    got = sum(v is not None for v in values)
    shown = "-" if math.isinf(median) else f"{median:g}"
    return f"{shown} ({got}/{len(values)}), {median / bound:.2f}"


def reach_table(episodes: Sequence[LoneEpisode], greedy: dict[int, int | None]) -> list[str]:
    """Per family and policy: measured and predicted presses, each as a ratio to the bound.

    ``greedy`` gives, per bead count, the presses of the greedy design (`greedy_design`); its row
    takes each episode's bead count, so it is judged on the same plates.
    """
    lines = [
        "| family | policy | bound | found (measured) | felt (measured) | "
        "felt, predicted for beads anywhere |",
        "|---|---|---|---|---|---|",
    ]
    for family in LONE:
        mine = [e for e in episodes if e.family == family]
        if not mine:
            continue
        bound = float(np.median([e.bound for e in mine]))
        for policy in sorted({e.policy for e in mine}):
            rows = [e for e in mine if e.policy == policy]
            cells = [_cell([getattr(e, f) for e in rows], bound) for f in ("found", "felt")]
            cells.append(_cell([e.anywhere for e in rows], bound))
            lines.append(f"| {family} | {policy} | {bound:.0f} | " + " | ".join(cells) + " |")
        design = _cell([greedy[e.beads] for e in mine], bound)
        lines.append(f"| {family} | greedy design | {bound:.0f} | | | {design} |")
    return lines


def greedy_reach(foam: str, beads: Sequence[int], presses: int) -> dict[int, int | None]:
    """Per bead count: the greedy design's presses until even odds of every bead felt."""
    plate = PlateGeometry()
    holes = _holes(plate)
    footprint = measured_footprint(plate.press_depth_mm, foam)
    candidates = plate.workspace().grid(GREEDY_STEP_MM).points()
    shares = hole_shares(footprint, greedy_design(footprint, candidates, holes, presses), holes)
    return {b: first_reaching(all_felt_chance(shares, b)) for b in sorted(set(beads))}


def felt_check(episodes: Sequence[LoneEpisode], footprint: Footprint) -> list[str]:
    """The presses near a bead, up to the one that first felt it, against P(felt | d).

    Each press within the footprint's reach of a bead that no press had felt yet is one trial at
    its distance: felt if it is the first press to feel the bead. Where such a press went did not
    depend on that bead's outcome (every earlier press near it felt nothing), so the trials are
    a fair sample for any policy; later presses near a felt bead are not trials: they were made
    knowing it. A bead's trials share its seat in its hole, so the interval resamples beads (a
    seeded bootstrap), not presses.
    """
    trials: dict[tuple[str, int], list[tuple[float, bool]]] = {}
    for e in episodes:
        for bead, first in enumerate(e.first_felt):
            last = len(e.distances) if first is None else first + 1
            for j in range(last):
                if e.distances[j, bead] <= footprint.offsets_mm[-1]:
                    trials.setdefault((e.configuration, bead), []).append(
                        (float(e.distances[j, bead]), j == first)
                    )
    lines = [
        "| distance to the bead | presses (beads) | felt | 95 % interval, beads resampled | "
        "the footprint's P(felt) |",
        "|---|---|---|---|---|",
    ]
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    for low in np.arange(0.0, footprint.offsets_mm[-1], CHECK_BIN_MM):
        per_bead = [
            [(d, f) for d, f in t if low <= d < low + CHECK_BIN_MM] for t in trials.values()
        ]
        per_bead = [t for t in per_bead if t]
        felt = np.array([sum(f for _, f in t) for t in per_bead])
        pressed = np.array([len(t) for t in per_bead])
        if pressed.sum() < CHECK_MIN_PRESSES:
            continue
        draws = rng.integers(0, len(per_bead), (BOOTSTRAP_DRAWS, len(per_bead)))
        shares = felt[draws].sum(axis=1) / pressed[draws].sum(axis=1)
        low_ci, high_ci = np.percentile(shares, [2.5, 97.5])
        distances = np.array([d for t in per_bead for d, _ in t])
        predicted = float(np.mean(felt_at(footprint, distances)))
        lines.append(
            f"| {low:.1f}-{low + CHECK_BIN_MM:.1f} mm | {pressed.sum()} ({len(per_bead)}) | "
            f"{felt.sum() / pressed.sum():.2f} | {low_ci:.2f}-{high_ci:.2f} | {predicted:.2f} |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=sorted(SETS), default="fifth", help="which held-out set")
    parser.add_argument("--families", default="single,sparse", help="the run's families")
    parser.add_argument(
        "--foam", choices=sorted(CALIBRATIONS), default=DEFAULT_CALIBRATION, help="its calibration"
    )
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    args = parser.parse_args()
    held = under_foam(SETS[args.set], args.foam)
    if args.families:
        held = only_families(held, args.families.split(","))
    # One sweep per stage of a staged run (plates-1, plates-2, ...), or one (plates).
    sweeps = sorted(held.out.glob("plates*"))
    if not sweeps:
        raise SystemExit(f"{held.out}: no recorded runs there (run benchmarks/heldout.py first)")
    episodes = [e for sweep in sweeps for e in lone_episodes(sweep, args.foam)]
    longest = max(e.distances.shape[0] for e in episodes)
    greedy = greedy_reach(args.foam, [e.beads for e in episodes], longest)
    script = f"{SCRIPT} --set {args.set}" + (f" --foam {args.foam}" if args.foam != "paper" else "")
    lines = [
        f"Written by `{SCRIPT}` at commit `{commit()}`; machine: {machine()}.",
        "",
        f"{held.label}): {len(episodes)} episodes on lone plates, read from "
        f"`{held.out.relative_to(ROOT)}`; the footprint is the `{args.foam}` calibration's. "
        "Each cell: median presses (episodes that got there), its ratio to the bound; an episode "
        "that never got there counts as beyond the budget.",
        "",
        *reach_table(episodes, greedy),
        "",
        "The footprint against the presses on these plates: each press near a bead no "
        "press had felt yet, up to the one that felt it (0.5 mm bins of at least "
        f"{CHECK_MIN_PRESSES} presses):",
        "",
        *felt_check(episodes, measured_footprint(PlateGeometry().press_depth_mm, args.foam)),
    ]
    report = {"commit": commit(), "set": args.set, "foam": args.foam, "episodes": len(episodes)}
    results = ROOT / "benchmarks" / "results" / f"lone-coverage-{held.out.name}.json"
    publish(results, report | {"table": lines}, args.markdown, lines, script)


if __name__ == "__main__":
    main()
