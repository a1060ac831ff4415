"""A held-out set's recorded episodes scored with a map drawn on the plate's holes.

The classifier's map is smooth at its length scale (5-15 mm), wider than a 6 mm bead, so a line of
beads or a lone bead covers little of what it calls present however it is pressed. `SiteMap`
draws the same classifier, read at the hole centres, as the beads it predicts. This script
rebuilds each recorded episode's classifier press by press (at the theta each step recorded;
nothing is pressed again) and gives heldout.py's tables and targets under that map, beside the
classifier map's own.

    python benchmarks/site_maps.py [--set fifth] [--foam paper] [--workers 2]

The scores are kept beside the set's runs (``site-maps.jsonl``), so a rerun reads them back.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from common import ROOT, commit, machine, publish
from heldout import MARKS, SETS, set_tables, under_foam
from threadpoolctl import threadpool_limits

from palpate.explore.sweeps.compare import at_mark
from palpate.explore.sweeps.reading import episode_directory, load_sweep
from palpate.explore.sweeps.site_scores import SITE_METRICS, site_series
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.sweeps.sweep_files import SweepDirectory
from palpate.sim.calibration import CALIBRATIONS, DEFAULT_CALIBRATION

SCORES = "site-maps.jsonl"
SCRIPT = "benchmarks/site_maps.py"


def _score(job: tuple[str, tuple[int, ...]]) -> dict[str, list[float]]:
    path, full_at = job
    with threadpool_limits(1):
        return site_series(path, full_at)


def _full_at(summary: EpisodeSummary) -> tuple[int, ...]:
    """The press counts of the checkpoints (AP is computed there only)."""
    prior = summary.phases.count("prior")
    return tuple(prior + k for k in MARKS)


def scored(out: Path, workers: int) -> tuple[dict[str, list[EpisodeSummary]], int]:
    """Every sweep of ``out`` by name with the site map's metrics, and how many were scored now.

    Scores already in ``out/site-maps.jsonl`` for the same episode (its identity) are read
    back; the others (and a line cut short) are computed and added.
    """
    if not out.is_dir():
        raise SystemExit(f"{out}: no recorded runs there (run benchmarks/heldout.py first)")
    cache = out / SCORES
    known: dict[str, dict[str, list[float]]] = {}
    sweeps = {p.name: load_sweep(p) for p in sorted(out.iterdir()) if SweepDirectory.holds_sweep(p)}
    identity = {f"{n}/{s.key}": s.identity for n, sweep in sweeps.items() for s in sweep.summaries}
    kept: list[str] = []
    if cache.is_file():
        for line in cache.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # cut short by a stop: scored again below
            if identity.get(row["episode"]) == row.get("identity"):
                known[row["episode"]] = row["series"]
                kept.append(line)
        cache.write_text("".join(f"{line}\n" for line in kept))  # appends start on a new line
    todo = [
        (episode, str(episode_directory(out / name, s.key)), _full_at(s))
        for name, sweep in sweeps.items()
        for s in sweep.summaries
        if (episode := f"{name}/{s.key}") not in known
    ]
    if todo:
        with ProcessPoolExecutor(workers) as pool, cache.open("a") as sink:
            jobs = [(path, full) for _, path, full in todo]
            scores = pool.map(_score, jobs, chunksize=4)
            for (episode, _, _), series in zip(todo, scores, strict=True):
                known[episode] = series
                row = {"episode": episode, "identity": identity[episode], "series": series}
                sink.write(json.dumps(row) + "\n")
    return {
        name: [
            dataclasses.replace(s, series={**s.series, **known[f"{name}/{s.key}"]})
            for s in sweep.summaries
        ]
        for name, sweep in sweeps.items()
    }, len(todo)


def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return float(np.mean(finite)) if finite else math.nan


def side_by_side(classifier: SweepResult, sites: SweepResult) -> list[str]:
    """Mean IoU and AP per policy at every checkpoint, the classifier's map against the site map."""
    marks = " | ".join(f"+{k}" for k in MARKS)
    lines = [
        f"| policy | metric | map | {marks} |",
        "|---|---|---|" + "---|" * len(MARKS),
    ]
    for policy in classifier.policies():
        for metric, label in (("iou_clusters", "IoU"), ("ap_clusters", "AP")):
            for name, result in (("classifier", classifier), ("sites", sites)):
                rows = [s for s in result.summaries if s.policy == policy and s.groups]
                cells = [f"{_mean([at_mark(s, metric, k) for s in rows]):.3f}" for k in MARKS]
                lines.append(f"| {policy} | {label} | {name} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=sorted(SETS), default="fifth")
    parser.add_argument("--best", default="search-footprint-paced", help="named best beforehand")
    parser.add_argument("--foam", choices=sorted(CALIBRATIONS), default=DEFAULT_CALIBRATION)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="the set's runs (default: its own)")
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    args = parser.parse_args()
    held_set = under_foam(SETS[args.set], args.foam)
    out = args.out or held_set.out
    started = time.perf_counter()
    sweeps, computed = scored(out, args.workers)
    wall = time.perf_counter() - started
    plates = [s for name, rows in sweeps.items() if name.startswith("plates") for s in rows]
    empty = [s for name, rows in sweeps.items() if name.startswith("empty") for s in rows]
    held = SweepResult(out / "plates", plates)
    recorded = [s for n in sweeps if n.startswith("plates") for s in load_sweep(out / n).summaries]
    classifier = SweepResult(out / "plates", recorded)
    seeds = sorted({s.seed for s in empty})
    seeds_text = f"{len(seeds)} seeds ({seeds[0]}-{seeds[-1]})" if seeds else "no seeds"
    empty_result = SweepResult(out / "empty", empty)
    body, targets, measured = set_tables(
        held, empty_result, args.best, args.foam, seeds_text, "site map"
    )
    lines = [
        f"Written by `{SCRIPT}` at commit `{commit()}` on {time.strftime('%Y-%m-%d')}; machine: "
        f"{machine()}.",
        "",
        f"{held_set.label}) as recorded by `heldout.py`, every episode's classifier rebuilt "
        f"press by press at its recorded theta and drawn on the holes (`SiteMap`); "
        f"{len(plates)} episodes on the plates, {len(empty)} on the empty plate; {computed} "
        f"scored now ({wall / 60:.1f} min, {args.workers} workers), the others read back from "
        f"`{SCORES}`.",
        "",
        "The classifier's map against the site map, mean over the episodes on plates with beads:",
        "",
        *side_by_side(classifier, held),
        "",
        "Under the site map:",
        "",
        *body,
        "",
        "Targets, under the site map:",
        "",
        *targets,
    ]
    report = {"commit": commit(), "set": held_set.name, "foam": args.foam, "best": args.best}
    report |= {"episodes": len(plates) + len(empty), "metrics": list(SITE_METRICS)}
    report |= measured
    results = ROOT / "benchmarks" / "results" / f"site-maps-{held_set.out.name}.json"
    publish(results, report, args.markdown, lines, _script(held_set.script))


def _script(heldout_script: str) -> str:
    """The generated block's name: this script with the held-out set's options."""
    return SCRIPT + heldout_script.removeprefix("benchmarks/heldout.py")


if __name__ == "__main__":
    main()
