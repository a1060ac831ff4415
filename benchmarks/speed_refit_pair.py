"""Time one planning step with this gp.py and a previous one in the same process, interleaved.

Loads the previous ``gp.py`` from its file (a checkout of an earlier commit), and for each size
times the warm refit after one new point plus the exploration choice with both classifiers,
alternating which goes first, so that other processes' load hits both alike (process CPU time).
Counts L-BFGS-B evaluations and factorizations of B per refit, checks that both choose the same
candidate, and writes benchmarks/results/speed_refit_pair.json.

    git worktree add /tmp/previous 06bb74c
    python benchmarks/speed_refit_pair.py --previous /tmp/previous/explore/method/gp.py
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import json
import os
import statistics
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from speed_explore import WORKSPACE, training_set
from threadpoolctl import threadpool_limits

from palpate.explore.method import gp as new_gp
from palpate.explore.method.policies import Candidates, Phase, PlanningState, ProposedPolicy
from palpate.explore.method.settings import Budget

RESULTS = Path(__file__).resolve().parent / "results"


def load_previous(path: Path) -> ModuleType:
    """The previous gp module, imported from its file under another name."""
    spec = importlib.util.spec_from_file_location("gp_previous", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules["gp_previous"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def counted(module: Any) -> dict[str, int]:
    """Count the module's factorizations of B and marginal-likelihood evaluations."""
    counts = {"evaluations": 0, "factorizations": 0}
    factor, evaluate = module._chol_b, module.LaplaceGPC._lml_and_gradient

    def counted_factor(*args: Any) -> Any:
        counts["factorizations"] += 1
        return factor(*args)

    def counted_evaluation(self: Any, theta: Any) -> Any:
        counts["evaluations"] += 1
        return evaluate(self, theta)

    module._chol_b = counted_factor
    module.LaplaceGPC._lml_and_gradient = counted_evaluation
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--previous", type=Path, required=True, help="the previous gp.py")
    parser.add_argument("--sizes", default="50,150,450,1000")
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--seeds", type=int, default=1, help="training sets per size")
    parser.add_argument("--out", type=Path, default=RESULTS / "speed_refit_pair.json")
    args = parser.parse_args()
    modules = {"previous": load_previous(args.previous), "new": new_gp}
    counts = {key: counted(module) for key, module in modules.items()}
    rows: dict[str, Any] = {}
    with threadpool_limits(limits=1, user_api="blas"):
        for n in (int(size) for size in args.sizes.split(",")):
            for seed in range(args.seeds):
                rows[f"{n}/{seed}"] = pair(n, seed, args.repeats, modules, counts)
    report = {"clock": "process_time", "load_average_end": os.getloadavg(), "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")


def pair(
    n: int,
    seed: int,
    repeats: int,
    modules: dict[str, Any],
    counts: dict[str, dict[str, int]],
) -> dict[str, Any]:
    """Median step, refit and acquisition of both codes on one training set of ``n`` points."""
    rng = np.random.default_rng([n, seed])
    X, y = training_set(n, rng)
    presses = X[: max(1, n // 2)]
    candidates = Candidates(WORKSPACE)
    for x, label in presses:
        candidates.mark_pressed(x, label)
    policy = ProposedPolicy()
    policy.reset(WORKSPACE, Budget().prior, rng)
    before = {key: module.LaplaceGPC().fit(X[:-1], y[:-1]) for key, module in modules.items()}
    times: dict[str, dict[str, list[float]]] = {key: {"refit": [], "choice": []} for key in before}
    choices: dict[str, tuple[float, float]] = {}
    for r in range(repeats if n < 1000 else max(5, repeats // 3)):
        for key in ("previous", "new") if r % 2 == 0 else ("new", "previous"):
            model = copy.deepcopy(before[key])
            counts[key].update(evaluations=0, factorizations=0)
            start = time.process_time()
            model.add(X[-1:], y[-1:])
            middle = time.process_time()
            state = PlanningState(WORKSPACE, Phase.EXPLORATION, n, 0, presses, model, candidates)
            choices[key] = policy.choose(state)
            times[key]["refit"].append(middle - start)
            times[key]["choice"].append(time.process_time() - middle)
    row: dict[str, Any] = {"same_choice": choices["previous"] == choices["new"]}
    for key, spent in times.items():
        steps = [a + b for a, b in zip(spent["refit"], spent["choice"], strict=True)]
        row[key] = {
            "step_ms": 1e3 * statistics.median(steps),
            "refit_ms": 1e3 * statistics.median(spent["refit"]),
            "acquisition_ms": 1e3 * statistics.median(spent["choice"]),
            **counts[key],
        }
    row["speedup"] = row["previous"]["step_ms"] / row["new"]["step_ms"]
    new, old = row["new"], row["previous"]
    print(
        f"n={n:4d} set {seed}: step {new['step_ms']:6.1f} ms against {old['step_ms']:6.1f} "
        f"({row['speedup']:.2f}x; refit {new['refit_ms']:.1f} / {old['refit_ms']:.1f}); "
        f"{new['evaluations']} / {old['evaluations']} evaluations, {new['factorizations']} / "
        f"{old['factorizations']} factorizations; same choice {row['same_choice']}; "
        f"load {os.getloadavg()[0]:.2f}",
        flush=True,
    )
    return row


if __name__ == "__main__":
    main()
