"""Steps per second of the Gymnasium environment at its default sizes, against `run_episode`.

A random agent and the proposed policy (as an agent) play whole default episodes (8 + 16 + 128
presses, 640 x 640 sensor, 0.5 mm metric grid, 64 x 64 deformation); `run_episode` with the
same policy, configuration and seed gives the per-stage times of the same work. A reduced
setting (160 px sensor, 1 mm metric grid) is timed for contrast. Writes benchmarks/results/.

    python benchmarks/speed_env.py [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

import sim  # noqa: F401 - registers palpate/EmbeddedBeads-v0
from explore.episode import EpisodeSettings, run_episode
from explore.policies import ProposedPolicy
from sim import SensorParams, SimRig
from sim.env import ENV_ID, PolicyAgent

RESULTS = Path(__file__).resolve().parent / "results"
REDUCED = {
    "sensor": SensorParams(image_px=160, mm_per_px=0.22, contact_px=80),
    "settings": EpisodeSettings(metric_step_mm=1.0),
}
# Press counts that split an episode into the prior + exploration and two halves of mapping.
STAGES = ((0, 24), (24, 88), (88, 152))


def play(env: gymnasium.Env, agent: PolicyAgent | None, seed: int) -> dict[str, Any]:
    """One whole episode; wall time of the reset and of every step (agent's choice excluded)."""
    env.action_space.seed(seed)
    start = time.perf_counter()
    env.reset(seed=seed)
    reset_s = time.perf_counter() - start
    if agent is not None:
        agent.begin(env)
    steps, choose, done = [], [], False
    while not done:
        start = time.perf_counter()
        action = env.action_space.sample() if agent is None else agent.act(env)
        middle = time.perf_counter()
        _, _, done, _, _ = env.step(action)
        choose.append(middle - start)
        steps.append(time.perf_counter() - middle)
    return summary(reset_s, steps, choose)


def summary(reset_s: float, steps: list[float], choose: list[float]) -> dict[str, Any]:
    total = sum(steps)
    return {
        "presses": len(steps),
        "reset_s": reset_s,
        "steps_per_s": len(steps) / total,
        "agent_steps_per_s": len(steps) / (total + sum(choose)),
        "step_ms_median": 1000.0 * statistics.median(steps),
        "step_ms_by_presses": {
            f"{lo + 1}-{hi}": 1000.0 * statistics.mean(steps[lo:hi])
            for lo, hi in STAGES
            if hi <= len(steps)
        },
    }


def reference(env: gymnasium.Env, seed: int, sensor: SensorParams) -> dict[str, Any]:
    """`run_episode` on the env's configuration and seed: presses per second and stage times."""
    rig = SimRig(env.unwrapped.rig.configuration, seed=seed, sensor=sensor)
    start = time.perf_counter()
    result = run_episode(rig, ProposedPolicy(), seed=seed, settings=env.unwrapped.settings)
    wall = time.perf_counter() - start
    rig.close()
    stages = ("plan_s", "press_s", "perceive_s", "fit_s", "metrics_s")
    return {
        "presses_per_s": len(result.steps) / wall,
        "stage_ms_mean": {
            name: 1000.0 * statistics.mean(s.timing.get(name, 0.0) for s in result.steps)
            for name in stages
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    args = parser.parse_args()
    rows: dict[str, Any] = {}
    default = gymnasium.make(ENV_ID)
    # A new configuration's first episode also renders its relief tiles (the cost of every
    # episode when each reset draws a new configuration); later ones on it reuse them.
    rows["default_random_cold"] = play(default, None, args.seed)
    rows["default_random"] = play(default, None, args.seed)
    rows["default_proposed"] = play(default, PolicyAgent(ProposedPolicy()), args.seed)
    rows["run_episode_proposed"] = reference(default, args.seed, default.unwrapped.sensor)
    default.close()
    reduced = gymnasium.make(ENV_ID, **REDUCED)
    rows["reduced_random_cold"] = play(reduced, None, args.seed)
    rows["reduced_random"] = play(reduced, None, args.seed)
    reduced.close()
    report = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "seed": args.seed,
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "rows": rows,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / "speed_env.json"
    path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    for name, row in rows.items():
        rate = row.get("steps_per_s", row.get("presses_per_s"))
        print(f"{name:22s} {rate:6.2f} steps/s")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
