"""How far the env's reward moves when theta is refitted every K presses instead of at every one.

The same generated plates, seeds and random actions are played with each cadence (fast reward,
computed relief, the default budget); each step's reward and each episode's return are compared
with the full refit's, and each cadence's process CPU time per step is kept. Writes
benchmarks/results/refit_cadence.json; the env's default cadence is chosen from it. With
``--single`` each cadence is also played with the grid variance in single precision
(`GPParams.grid_precision`), compared with the full refit and with the same cadence in double
(benchmarks/results/refit_cadence_single.json).

    python benchmarks/refit_cadence.py [--plates 6] [--cadences 1,2,4,8,16] [--seed 100] [--single]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import commit, machine

from palpate.explore.method.gp import GPParams
from palpate.explore.method.settings import EpisodeSettings
from palpate.sim import SensorParams
from palpate.sim.env import EmbeddedBeadsEnv

RESULTS = Path(__file__).resolve().parent / "results" / "refit_cadence.json"


def episode(cadence: int, seed: int, precision: str = "double") -> dict[str, Any]:
    """One episode at ``cadence`` on the plate and noise of ``seed``, with seed's actions."""
    env = EmbeddedBeadsEnv(
        reward_grid="candidates",
        sensor=SensorParams(renderer="computed"),
        settings=EpisodeSettings(gp=GPParams(refit_every=cadence, grid_precision=precision)),
    )
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (env.budget.total, 2))
    rewards, start = [], time.process_time()
    for action in actions:
        _, reward, terminated, _, _ = env.step(action)
        rewards.append(reward)
        if terminated:
            break
    cpu = time.process_time() - start
    env.close()
    return {"rewards": rewards, "cpu_ms_per_step": 1000.0 * cpu / len(rewards)}


def differences(rewards: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """How far one set of episodes' step rewards and returns are from ``reference``'s."""
    step = np.abs(rewards - reference)
    ret = np.abs(rewards.sum(axis=1) - reference.sum(axis=1))
    return {
        "step_abs_diff_mean": float(step.mean()),
        "step_abs_diff_p95": float(np.quantile(step, 0.95)),
        "step_abs_diff_max": float(step.max()),
        "step_correlation": float(np.corrcoef(rewards.ravel(), reference.ravel())[0, 1]),
        "return_abs_diff_mean": float(ret.mean()),
        "return_abs_diff_max": float(ret.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plates", type=int, default=6, help="generated plates (default 6)")
    parser.add_argument("--cadences", default="1,2,4,8,16", help="refit_every values, 1 first")
    parser.add_argument("--seed", type=int, default=100, help="first plate's seed")
    parser.add_argument(
        "--single", action="store_true", help="also play each cadence in single precision"
    )
    args = parser.parse_args()
    cadences = [int(c) for c in args.cadences.split(",")]
    if cadences[0] != 1:
        raise SystemExit("the first cadence must be 1 (the full refit, the reference)")
    seeds = [args.seed + i for i in range(args.plates)]
    played = [(str(c), c, "double") for c in cadences]
    if args.single:
        played += [(f"{c} single", c, "single") for c in cadences]
    runs = {label: [episode(c, s, precision) for s in seeds] for label, c, precision in played}
    full = np.array([r["rewards"] for r in runs["1"]])
    rows = {}
    for label, cadence, precision in played:
        rewards = np.array([r["rewards"] for r in runs[label]])
        rows[label] = {
            "cpu_ms_per_step": float(np.mean([r["cpu_ms_per_step"] for r in runs[label]])),
            **differences(rewards, full),
            "step_reward_abs_mean_full": float(np.abs(full).mean()),
            "return_mean": float(rewards.sum(axis=1).mean()),
            "return_mean_full": float(full.sum(axis=1).mean()),
        }
        if precision == "single":
            same = np.array([r["rewards"] for r in runs[str(cadence)]])
            rows[label]["against_double"] = differences(rewards, same)
    report = {
        "commit": commit(),
        "machine": machine(),
        "load_average": os.getloadavg(),
        "plates_seeds": seeds,
        "presses": int(full.shape[1]),
        "rows": rows,
        "episodes": {label: [r["rewards"] for r in runs[label]] for label in runs},
    }
    out = RESULTS.with_name("refit_cadence_single.json") if args.single else RESULTS
    out.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    print(
        f"{'K':>9} {'cpu ms/step':>11} {'|dr| mean':>10} {'p95':>9} {'max':>9} "
        f"{'corr':>7} {'|dR| mean':>10} {'max':>9} {'R mean':>8}"
    )
    for label, row in rows.items():
        print(
            f"{label:>9} {row['cpu_ms_per_step']:11.2f} {row['step_abs_diff_mean']:10.5f} "
            f"{row['step_abs_diff_p95']:9.5f} {row['step_abs_diff_max']:9.5f} "
            f"{row['step_correlation']:7.4f} {row['return_abs_diff_mean']:10.5f} "
            f"{row['return_abs_diff_max']:9.5f} {row['return_mean']:8.4f}"
        )
        if "against_double" in row:
            near = row["against_double"]
            print(
                f"{'':>9} against double at {label.split()[0]}: |dr| mean "
                f"{near['step_abs_diff_mean']:.2e}, max {near['step_abs_diff_max']:.2e}; "
                f"|dR| mean {near['return_abs_diff_mean']:.2e}, "
                f"max {near['return_abs_diff_max']:.2e}"
            )
    print(f"mean |r| per step (full refit) {rows['1']['step_reward_abs_mean_full']:.5f}")
    print(f"load average {os.getloadavg()}; wrote {out}")


if __name__ == "__main__":
    main()
