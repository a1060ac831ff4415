"""The paper's 60-episode comparison timed as specified and with staged refits, and what changes.

Runs the comparison (10 bundled configurations x proposed, random x SEEDS seeds, 8 + 16 + 128)
with theta refitted at every press (the paper's; its tables) and at every Nth press only, and
reports the wall time of each and how far the staged runs' checkpoint numbers move from the
paper's. Writes benchmarks/results/speed_paper.json.

    python benchmarks/speed_paper.py [--seeds 3] [--workers 2] [--every 4,8]
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np
from common import ROOT, commit, machine
from paper import MAPPING, plan

from palpate.explore.method.gp import GPParams
from palpate.explore.sweeps.experiment import run_sweep
from palpate.explore.sweeps.summaries import SweepResult
from palpate.explore.views.report import mark_index
from palpate.sim import sim_rig

RESULTS = ROOT / "benchmarks" / "results"
METRICS = ("ap_clusters", "iou_clusters", "recall_groups", "ce_clusters", "mse_height")
CHECKPOINTS = (0, 8, 16, 32, 64)


def checkpoint_means(result: SweepResult) -> dict[str, dict[str, list[float]]]:
    """Metric -> policy -> the mean over episodes after +0, +8, +16, +32, +64 and at the end."""
    means: dict[str, dict[str, list[float]]] = {m: {} for m in METRICS}
    for policy in result.policies():
        episodes = [s for s in result.summaries if s.policy == policy]
        for metric in METRICS:
            at = [
                [s.series[metric][mark_index(s, "prior", k)] for s in episodes] for k in CHECKPOINTS
            ]
            at.append([s.series[metric][-1] for s in episodes])
            means[metric][policy] = [float(np.nanmean(values)) for values in at]
    return means


def largest_change(paper: dict, staged: dict) -> dict[str, float]:
    """Metric -> the largest absolute difference of a checkpoint mean, over both policies."""
    return {
        metric: max(
            float(np.max(np.abs(np.subtract(staged[metric][p], paper[metric][p]))))
            for p in paper[metric]
        )
        for metric in METRICS
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--every", default="4,8", help="staged refit intervals to time")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "speed_paper")
    args = parser.parse_args()
    rows: dict[str, dict] = {}
    paper: dict | None = None
    for every in [1, *(int(n) for n in args.every.split(",") if n)]:
        directory = args.out / f"refit-every-{every}"
        shutil.rmtree(directory, ignore_errors=True)
        started = time.perf_counter()
        sweep = plan(args.seeds, MAPPING, gp=GPParams(refit_every=every))
        result = run_sweep(sweep, directory, sim_rig, workers=args.workers)
        wall = time.perf_counter() - started
        means = checkpoint_means(result)
        paper = means if every == 1 else paper
        row = {
            "wall_s": wall,
            "episodes": len(result.summaries),
            "episode_s_mean": float(np.mean([s.wall_s for s in result.summaries])),
            "timing_s": result.timing(),
            "checkpoint_means": means,
            "largest_change_from_paper": largest_change(paper, means),
        }
        rows[f"refit_every_{every}"] = row
        changes = ", ".join(f"{m} {v:.3f}" for m, v in row["largest_change_from_paper"].items())
        print(f"theta every {every}: {wall:6.1f} s wall; largest change: {changes}", flush=True)
    out = {"commit": commit(), "machine": machine(), "workers": args.workers, "runs": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "speed_paper.json").write_text(json.dumps(out, indent=1))
    print(f"wrote {RESULTS / 'speed_paper.json'}")


if __name__ == "__main__":
    main()
