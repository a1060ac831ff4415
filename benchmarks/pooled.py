"""Held-out sets run under the same code, pooled: the best policy against the baselines.

Reads the finished episodes of `heldout.py` runs (nothing is pressed), keeps each set's plates
apart (a plate is named by its set), and writes the checkpoint means and the paired tests over
every pair of the sets into BENCHMARKS.md and benchmarks/results/pooled-SETS[-FOAM].json:

    python benchmarks/pooled.py --sets fifth:footprint96,sixth [--foam reference]

A set is ``name`` or ``name:rerun`` (a `heldout.py --rerun` of it). Pool only sets whose methods
and settings were the same: the script cannot tell from the episodes alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path

from common import ROOT, commit, machine, publish
from heldout import (
    AGAINST,
    RERUNS,
    SETS,
    HeldoutSet,
    as_rerun,
    checkpoint_rows,
    paired,
    target_lines,
    under_foam,
)

from palpate.explore.sweeps.bounds import family_of
from palpate.explore.sweeps.compare import differences_by
from palpate.explore.sweeps.reading import load_sweep
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.sim.calibration import CALIBRATIONS, DEFAULT_CALIBRATION

BEST = "search-footprint-paced"  # the policy named best since the fourth set
MARKS = (8, 16, 32, 64)
# The by-family table's metrics: (results' name, the table's).
FAMILY_METRICS = (("ap_clusters", "AP"), ("recall_groups", "groups found"))


def named_set(spec: str, foam: str) -> HeldoutSet:
    """The held-out set ``name`` or ``name:rerun`` under ``foam``, as `heldout.py` ran it.

    Raises:
        SystemExit: An unknown set or rerun.
    """
    name, _, rerun = spec.partition(":")
    if name not in SETS:
        raise SystemExit(f"--sets: unknown set {name!r}; use some of {', '.join(SETS)}")
    held = under_foam(SETS[name], foam)
    if not rerun:
        return held
    if rerun not in RERUNS:
        raise SystemExit(f"--sets: unknown rerun {rerun!r}; use one of {', '.join(RERUNS)}")
    return as_rerun(held, rerun, RERUNS[rerun])


def episodes(held: HeldoutSet, spec: str) -> list[EpisodeSummary]:
    """The set's finished episodes on its plates, each plate named ``spec/plate``.

    Raises:
        SystemExit: The set has no finished run.
    """
    stages = sorted(held.out.glob("plates*"))
    if not stages:
        raise SystemExit(f"--sets: {spec} has no run in {held.out}; run heldout.py first")
    return [
        dataclasses.replace(s, configuration=f"{spec}/{s.configuration}")
        for stage in stages
        for s in load_sweep(stage).summaries
    ]


def pooled(specs: Sequence[str], foam: str) -> SweepResult:
    """Every named set's episodes as one result (plates kept apart by their set)."""
    summaries = [s for spec in specs for s in episodes(named_set(spec, foam), spec)]
    return SweepResult(Path("pooled"), summaries)


def family_rows(result: SweepResult, best: str, against: str) -> list[str]:
    """``best`` minus ``against`` by family at each mark: where the pooled lead comes from."""
    family = {
        metric: differences_by(result, best, against, metric, MARKS, _family)
        for metric, _ in FAMILY_METRICS
    }
    marks = [f"+{k}" for k in MARKS]
    lines = [
        "| family | pairs | "
        + " | ".join(f"{name} {m}" for _, name in FAMILY_METRICS for m in marks)
        + " |",
        "|---|---|" + "---|" * (len(FAMILY_METRICS) * len(MARKS)),
    ]
    for name in family[FAMILY_METRICS[0][0]]:
        pairs = family[FAMILY_METRICS[0][0]][name][0]
        cells = [f"{v:+.3f}" for metric, _ in FAMILY_METRICS for v in family[metric][name][1]]
        lines.append(f"| {name} | {pairs} | " + " | ".join(cells) + " |")
    return lines


def _family(configuration: str) -> str:
    """A pooled plate's family: its name after the set's prefix."""
    return family_of(configuration.partition("/")[2])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", required=True, help="sets to pool: name or name:rerun, ...")
    parser.add_argument("--best", default=BEST, help="the policy tested")
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    parser.add_argument("--foam", choices=sorted(CALIBRATIONS), default=DEFAULT_CALIBRATION)
    args = parser.parse_args()
    specs = args.sets.split(",")
    result = pooled(specs, args.foam)
    plates = {s.configuration for s in result.summaries}
    ran = {(s.configuration.partition("/")[0], s.policy) for s in result.summaries}
    missing = [
        f"{policy} not in {spec}'s"
        for policy in (args.best, *AGAINST)
        for spec in specs
        if (spec, policy) not in ran
    ]
    table, met, out_of_reach = paired(result, args.best)
    foam = "" if args.foam == DEFAULT_CALIBRATION else f" --foam {args.foam}"
    lines = [
        f"Written by `benchmarks/pooled.py` at commit `{commit()}` on "
        f"{time.strftime('%Y-%m-%d')}; machine: {machine()}.",
        "",
        f"The held-out sets {', '.join(f'`{s}`' for s in specs)} pooled under the `{args.foam}` "
        f"calibration, read from their runs: {len(plates)} plates, {len(result.summaries)} "
        "episodes" + (f" ({', '.join(missing)} run)." if missing else "."),
        "",
        *checkpoint_rows(result),
        "",
        f"`{args.best}` paired against the baselines (pairs: plate x seed; on groups found, "
        "winnable is the share of pairs in which the baseline had not found every group):",
        "",
        *table,
        "",
        f"`{args.best}` minus the raster by family, mean over the pairs (AP, share of groups "
        "found):",
        "",
        *family_rows(result, args.best, "raster"),
        "",
        target_lines(args.best, met, {}, {}, 0, "", out_of_reach)[0],
    ]
    stem = "-".join(["pooled", *(spec.replace(":", "-") for spec in specs)])
    stem += foam.replace(" --foam ", "-")
    best = "" if args.best == BEST else f" --best {args.best}"
    stem += best.replace(" --best ", "-")
    report = {"commit": commit(), "sets": specs, "foam": args.foam, "best": args.best}
    report |= {"episodes": len(result.summaries), "met": met, "out_of_reach": out_of_reach}
    results = ROOT / "benchmarks" / "results" / f"{stem}.json"
    block = f"benchmarks/pooled.py --sets {args.sets}{foam}{best}"
    publish(results, report, args.markdown, lines, block)


if __name__ == "__main__":
    main()
