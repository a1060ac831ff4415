"""Time the method's hot paths: one planning step (warm refit + acquisition) and the metrics.

Also times the same step with theta fixed, with a staged refit and with the candidates' variance
in single precision (`GPParams.grid_precision`). Compares against the composition a user would
write with scikit-learn's GPC and a Python loop over scipy.stats.qmc.discrepancy, measured in the
same run. Writes benchmarks/results/.

    python benchmarks/speed_explore.py [--repeats 15] [--clock cpu] [--sizes 50,150,450,1000]

``--clock cpu`` times with the process's CPU time (time.process_time) instead of the wall clock,
which other processes on a shared machine inflate less.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import resource
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.stats import qmc
from threadpoolctl import threadpool_limits

from palpate.explore import Grid, GroundTruth, Workspace
from palpate.explore.method.gp import LaplaceGPC, probit_average
from palpate.explore.method.metrics import evaluate_maps
from palpate.explore.method.policies import Candidates, Phase, PlanningState, ProposedPolicy
from palpate.explore.method.settings import Budget

RESULTS = Path(__file__).resolve().parent / "results"
WORKSPACE = Workspace()
CENTRES = np.array([[60.0, 30.0], [150.0, 60.0], [240.0, 35.0]])


def training_set(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """N points over the plate, labelled 1 near three clusters (like an episode's data)."""
    X = WORKSPACE.from_unit(rng.random((n, 2)))
    near = np.min(np.hypot(*(X[:, None, :] - CENTRES[None]).transpose(2, 0, 1)), axis=1)
    y = (near < 20.0).astype(int)
    flip = rng.random(n) < 0.05
    return X, np.where(flip, 1 - y, y)


def truth(grid: Grid) -> GroundTruth:
    points = grid.points()
    near = np.min(np.hypot(*(points[:, None, :] - CENTRES[None]).transpose(2, 0, 1)), axis=1)
    beads = (near < 15.0).reshape(grid.shape)
    return GroundTruth(grid, beads, beads, np.where(beads, 4.2, 0.0))


# The clock every timing reads; main sets it from --clock.
clock = time.perf_counter


def median_ms(samples: list[float]) -> float:
    return 1000.0 * statistics.median(samples)


def planning_step(n: int, repeats: int, rng: np.random.Generator, **gp: object) -> dict[str, float]:
    """Median of: warm refit after one new point (`LaplaceGPC.add`), then the exploration choice.

    ``gp`` are `LaplaceGPC` options (``optimize=False`` keeps theta, ``refit_every=k`` fits it
    at every k-th refit: then the median is over whole cycles of k steps, divided by k).
    """
    X, y = training_set(n, rng)
    presses = X[: max(1, n // 2)]
    every = int(gp.get("refit_every", 1))
    before = LaplaceGPC(**gp).fit(X[:-every], y[:-every])
    candidates = Candidates(WORKSPACE)
    for x, yy in presses:
        candidates.mark_pressed(x, yy)
    policy = ProposedPolicy()
    policy.reset(WORKSPACE, Budget().prior, rng)
    fit, choose = [], []
    for _ in range(repeats):
        model = copy.deepcopy(before)
        model._refits = 0  # the cycle starts with the refit that fits theta
        spent_fit = spent_choose = 0.0
        for k in range(every, 0, -1):
            start = clock()
            model.add(X[len(X) - k : len(X) - k + 1], y[len(X) - k : len(X) - k + 1])
            middle = clock()
            state = PlanningState(WORKSPACE, Phase.EXPLORATION, n, 0, presses, model, candidates)
            policy.choose(state)
            spent_fit += middle - start
            spent_choose += clock() - middle
        fit.append(spent_fit / every)
        choose.append(spent_choose / every)
    total = [a + b for a, b in zip(fit, choose, strict=True)]
    return {
        "refit_ms": median_ms(fit),
        "acquisition_ms": median_ms(choose),
        "step_ms": median_ms(total),
    }


def metrics_step(n: int, repeats: int, rng: np.random.Generator) -> float:
    X, y = training_set(n, rng)
    gp = LaplaceGPC().fit(X, y)
    grid = WORKSPACE.grid(0.5)
    gt = truth(grid)
    height = np.zeros(grid.shape, dtype=np.float32)
    samples = []
    for _ in range(repeats):
        start = clock()
        mean, var = gp.latent_grid(grid)
        evaluate_maps(probit_average(mean, var), var, height, gt)
        samples.append(clock() - start)
    return median_ms(samples)


def baseline_step(n: int, repeats: int, rng: np.random.Generator) -> float:
    """scikit-learn GPC fit + predict_proba on the candidates + a loop over qmc.discrepancy."""
    from sklearn.gaussian_process import GaussianProcessClassifier
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    X, y = training_set(n, rng)
    presses = WORKSPACE.to_unit(X[: max(1, n // 2)])
    candidates = WORKSPACE.grid(2.5).points()
    unit = WORKSPACE.to_unit(candidates)
    kernel = ConstantKernel(15.0**2, (0.25, 400.0)) * RBF(30.0, (5.0, 100.0)) + WhiteKernel(
        1e-5, "fixed"
    )
    samples = []
    for _ in range(repeats):
        start = clock()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = GaussianProcessClassifier(kernel=kernel).fit(X, y)
        model.predict_proba(candidates)
        for c in unit:
            qmc.discrepancy(np.vstack([presses, c[None]]), method="CD")
        samples.append(clock() - start)
    return median_ms(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--baseline-repeats", type=int, default=3)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    parser.add_argument("--sizes", default="50,150,450,1000", help="training-set sizes, n")
    parser.add_argument("--out", type=Path, default=RESULTS / "speed_explore.json")
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=1,
        help="BLAS threads for both sides (1, as palpate's CLI and sweep workers use)",
    )
    args = parser.parse_args()
    global clock
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    with threadpool_limits(limits=args.blas_threads, user_api="blas"):
        run(args)


def run(args: argparse.Namespace) -> None:
    rng = np.random.default_rng(0)
    rows = {}
    print(f"BLAS threads: {args.blas_threads}; clock: {args.clock}; load {os.getloadavg()}")
    for n in (int(size) for size in args.sizes.split(",")):
        repeats = args.repeats if n < 1000 else max(3, args.repeats // 5)
        same_draw = copy.deepcopy(rng)  # the single-precision step's: the same training set
        row = planning_step(n, repeats, rng)
        row["metrics_ms"] = metrics_step(n, max(3, repeats // 3), rng)
        if n <= 450:  # the composition takes minutes at n = 1000
            row["baseline_step_ms"] = baseline_step(n, args.baseline_repeats, rng)
            row["speedup"] = row["baseline_step_ms"] / row["step_ms"]
        row["theta_fixed_step_ms"] = planning_step(n, repeats, rng, optimize=False)["step_ms"]
        row["staged_5_step_ms"] = planning_step(n, max(3, repeats // 3), rng, refit_every=5)[
            "step_ms"
        ]
        # The paper's step with the candidates' variance in single precision (the env's
        # default, not the paper's) on the step's own training set: what that alone would buy.
        single = planning_step(n, repeats, same_draw, grid_precision="single")
        row["single_grid_step_ms"] = single["step_ms"]
        row["single_grid_acquisition_ms"] = single["acquisition_ms"]
        rows[n] = row
        baseline = (
            f"sklearn+scipy loop {row['baseline_step_ms']:8.1f} ms  ({row['speedup']:.0f}x)"
            if "speedup" in row
            else "(no baseline at this size)"
        )
        print(
            f"n={n:4d}  step {row['step_ms']:7.1f} ms (refit {row['refit_ms']:6.1f}, "
            f"acquisition {row['acquisition_ms']:5.1f}; theta fixed "
            f"{row['theta_fixed_step_ms']:6.1f}, staged x5 {row['staged_5_step_ms']:6.1f}, "
            f"single-precision grid {row['single_grid_step_ms']:6.1f})  "
            f"metrics {row['metrics_ms']:6.1f} ms  {baseline}"
        )
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory {peak_mb:.0f} MB")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    report = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "blas_threads": args.blas_threads,
        "clock": args.clock,
        "load_average": os.getloadavg(),
        "rows": rows,
        "peak_rss_mb": peak_mb,
        "targets": {"step_150_ms": 10, "step_450_ms": 60, "speedup_at_least": 10},
    }
    args.out.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
