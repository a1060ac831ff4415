"""Steps per second of the Gymnasium environment at its default sizes, against `run_episode`.

A random agent and the proposed policy (as an agent) play whole default episodes (8 + 16 + 128
presses, 640 x 640 sensor, 64 x 64 deformation) at the env's defaults for learning (the reward on
the candidate grid, theta refitted every 8th press, the computed relief) and, for contrast, at the
paper's settings (``paper=True``: the reward on the 0.5 mm metric grid with every metric, theta
refitted at every press, the rangefinder's relief). "cold" is a new configuration's first episode,
"warm" a later one on the same plate and seed, "new plates" episodes that each draw a new plate,
as learning does; each row gives wall-clock steps/s and the process's CPU time per step. The
vector rows time `make_vec` of 1, 2 and 4 (async; with Gymnasium's shared memory and observation
copies on and off) with each copy's own wall and CPU time in its steps, and, as their baseline in
the same run, as many envs run free in separate processes, without a vector env. The relief rows
time new plates with the rangefinder's relief against the computed one; the precision rows new
plates with the grid variance in double against single precision (the default), alternating.
Each row keeps the fastest of --repeats runs. --groups picks the groups to run; the others keep
their last measurement in benchmarks/results/speed_env.json (with --relief-only,
speed_env_relief.json).

    python benchmarks/speed_env.py [--seed 0] [--repeats 2] [--groups learning,vector,...]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import platform
import resource
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from common import commit

from palpate.assets import asset_path
from palpate.explore.episode import run_episode
from palpate.explore.method.policies import ProposedPolicy
from palpate.explore.method.settings import EpisodeSettings
from palpate.sim import SensorParams
from palpate.sim.agent import PolicyAgent
from palpate.sim.env import ENV_ID, LEARNING_SETTINGS

RESULTS = Path(__file__).resolve().parent / "results"
PAPER = {"paper": True}
REDUCED = {
    "paper": True,
    "sensor": SensorParams(image_px=160, mm_per_px=0.22, contact_px=80),
    "settings": EpisodeSettings(metric_step_mm=1.0),
}
# The paper's classifier and relief with the fast reward; then the staged refit on the
# rangefinder: the env's defaults one step at a time.
FAST = {"paper": True, "reward_grid": "candidates"}
STAGED = {"reward_grid": "candidates", "sensor": SensorParams()}
LEARNING: dict[str, Any] = {}  # the env's defaults
RENDERERS = ("rangefinder", "computed")
# Vector-env variants: Gymnasium's defaults, then without shared memory, then without the copy
# of the stacked observation each step returns.
VECTOR_VARIANTS = {
    "shared memory, copy": {},
    "no shared memory": {"shared_memory": False},
    "shared memory, no copy": {"copy": False},
}
# The defaults with the candidates' variance in double precision, as before round 9.
DOUBLE = {
    "settings": replace(
        LEARNING_SETTINGS, gp=replace(LEARNING_SETTINGS.gp, grid_precision="double")
    )
}
GROUPS = ("learning", "paper", "reduced", "fast", "staged", "vector", "relief", "precision")
C01 = {"configuration": str(asset_path("configurations", "c01.txt"))}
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
    steps, choose, cpu, done = [], [], 0.0, False
    while not done:
        start = time.perf_counter()
        action = env.action_space.sample() if agent is None else agent.act(env)
        middle, cpu_start = time.perf_counter(), time.process_time()
        _, _, done, _, _ = env.step(action)
        cpu += time.process_time() - cpu_start
        choose.append(middle - start)
        steps.append(time.perf_counter() - middle)
    return summary(reset_s, steps, choose, cpu)


def summary(reset_s: float, steps: list[float], choose: list[float], cpu: float) -> dict[str, Any]:
    total = sum(steps)
    return {
        "presses": len(steps),
        "reset_s": reset_s,
        "steps_per_s": len(steps) / total,
        "cpu_ms_per_step": 1000.0 * cpu / len(steps),
        "load_average": os.getloadavg(),
        "agent_steps_per_s": len(steps) / (total + sum(choose)),
        "step_ms_median": 1000.0 * statistics.median(steps),
        "step_ms_by_presses": {
            f"{lo + 1}-{hi}": 1000.0 * statistics.mean(steps[lo:hi])
            for lo, hi in STAGES
            if hi <= len(steps)
        },
    }


def reference(env: gymnasium.Env, seed: int) -> dict[str, Any]:
    """`run_episode` on the env's own (warm) rig and seed: presses per second, stage times."""
    start = time.perf_counter()
    result = run_episode(
        env.unwrapped.rig, ProposedPolicy(), seed=seed, settings=env.unwrapped.settings
    )
    wall = time.perf_counter() - start
    stages = ("plan_s", "press_s", "perceive_s", "fit_s", "metrics_s")
    return {
        "steps_per_s": len(result.steps) / wall,
        "stage_ms_mean": {
            name: 1000.0 * statistics.mean(s.timing.get(name, 0.0) for s in result.steps)
            for name in stages
        },
    }


def fastest(run: Callable[[], dict[str, Any]], repeats: int) -> dict[str, Any]:
    """The fastest of ``repeats`` runs: the machine is shared, and slowdowns are not the code's."""
    return max((run() for _ in range(repeats)), key=lambda row: row["steps_per_s"])


def rows_of(kwargs: dict[str, Any], seed: int, repeats: int, full: bool) -> dict[str, Any]:
    """Cold and warm random-agent episodes; with ``full``, the proposed agent and run_episode."""

    def cold() -> dict[str, Any]:
        env = gymnasium.make(ENV_ID, **kwargs)
        row = play(env, None, seed)
        env.close()
        return row

    rows = {"random_cold": fastest(cold, repeats)}
    rows["random_new_plates"] = new_plates(kwargs, seed)
    env = gymnasium.make(ENV_ID, **kwargs)
    play(env, None, seed)  # renders the relief tiles the later episodes reuse
    rows["random_warm"] = fastest(lambda: play(env, None, seed), repeats)
    if full:
        agent = PolicyAgent(ProposedPolicy())
        rows["proposed_warm"] = fastest(lambda: play(env, agent, seed), repeats)
        rows["run_episode_proposed_warm"] = fastest(lambda: reference(env, seed), repeats)
    env.close()
    return rows


def new_plates(kwargs: dict[str, Any], seed: int, episodes: int = 4) -> dict[str, Any]:
    """How a learner meets the env: every reset draws a new plate (its relief rendered as it goes).

    The env's first episode is left out (the process's one-time costs: the plate mesh, the
    bead-free plate's relief); the row is the mean over the next ``episodes``.
    """
    env = gymnasium.make(ENV_ID, **kwargs)
    play(env, None, seed)
    rows = [play(env, None, seed + 1 + k) for k in range(episodes)]
    env.close()
    steps = sum(row["presses"] for row in rows)
    seconds = sum(row["presses"] / row["steps_per_s"] for row in rows)
    cpu = sum(row["presses"] * row["cpu_ms_per_step"] for row in rows) / steps
    return {
        "presses": steps,
        "episodes": episodes,
        "reset_s": statistics.mean(row["reset_s"] for row in rows),
        "steps_per_s": steps / seconds,
        "steps_per_s_with_resets": steps / (seconds + sum(row["reset_s"] for row in rows)),
        "cpu_ms_per_step": cpu,
        "cpu_steps_per_s": 1000.0 / cpu,  # what one free core would give
        "load_average": os.getloadavg(),
    }


def relief_rows(seed: int) -> dict[str, Any]:
    """New plates at the env's defaults and with the fast path, each relief beside the other."""
    rows: dict[str, Any] = {}
    for setting, kwargs in (("paper", PAPER), ("fast reward, staged refit", LEARNING)):
        for renderer in RENDERERS:
            sensor = SensorParams(renderer=renderer)
            rows[f"{setting}, {renderer}"] = new_plates({**kwargs, "sensor": sensor}, seed)
    return rows


class StepTimer(gymnasium.Wrapper):
    """Puts the wall and CPU time of each step inside the sub-environment, s, in ``info``."""

    def step(self, action: Any) -> tuple[Any, ...]:
        """The wrapped env's step, timed (``step_s`` wall, ``step_cpu_s`` process CPU)."""
        start, cpu = time.perf_counter(), time.process_time()
        observation, reward, terminated, truncated, info = self.env.step(action)
        info["step_s"] = time.perf_counter() - start
        info["step_cpu_s"] = time.process_time() - cpu
        return observation, reward, terminated, truncated, info


def vector(
    kwargs: dict[str, Any],
    envs: int,
    seed: int,
    repeats: int,
    options: dict[str, Any] | None = None,
    episodes: int = 1,
) -> dict[str, Any]:
    """Steps per second (all sub-environments together) of make_vec over whole warm episodes.

    Every sub-environment presses c01 (its relief cache warm after the first episode), so the
    rows compare like with like; ``envs == 1`` is the same code path with one copy. Each copy's
    own time in its steps, and the sum over steps of the slowest copy's (what lock-step
    stepping waits for), split the wall time into work, waiting and the rest (the resets, the
    pipes). ``options`` go to the vector env (``shared_memory``, ``copy``). A timed run is
    ``episodes`` episodes of every copy back to back, resets included (copy i's k-th on seed
    ``seed + i + k * envs``).
    """
    vec = gymnasium.make_vec(
        ENV_ID,
        num_envs=envs,
        vectorization_mode="async",
        vector_kwargs=options or {},
        wrappers=[StepTimer],
        **kwargs,
    )

    def episode() -> dict[str, Any]:
        start, steps, times, cpu, resets = time.perf_counter(), 0, [], [], 0
        for k in range(episodes):
            vec.reset(seed=[seed + i + k * envs for i in range(envs)], options=C01)
            vec.action_space.seed(seed + k)
            done = np.zeros(envs, dtype=bool)
            while not done.all():
                _, _, terminated, _, info = vec.step(vec.action_space.sample())
                if "step_s" not in info:
                    # Gymnasium 1.4 without shared memory: the first step after an explicit
                    # reset of a finished vector autoresets every copy again instead of
                    # stepping it.
                    resets += 1
                    continue
                times.append(info["step_s"])
                cpu.append(info["step_cpu_s"])
                steps += envs
                done |= terminated
        wall, per_step = time.perf_counter() - start, np.array(times)
        return {
            "steps_per_s": steps / wall,
            "envs": envs,
            "episodes_per_copy": episodes,
            "wall_s": wall,
            "autoreset_calls": resets,
            "in_steps_s": per_step.sum(axis=0).tolist(),  # each copy's own work
            "cpu_ms_per_step": 1000.0 * float(np.mean(cpu)),  # each copy's CPU in its steps
            "slowest_copy_s": float(per_step.max(axis=1).sum()),  # what lock-step waits for
            "load_average": os.getloadavg(),
        }

    episode()  # renders every copy's relief tiles
    row = fastest(episode, repeats)
    vec.close()
    return row


def _alone(kwargs: dict[str, Any], seeds: list[int], barrier: Any, queue: Any) -> None:
    """One env in its own process: a warm episode, then one timed run of an episode a seed."""
    env = gymnasium.make(ENV_ID, **kwargs)

    def episode(seed: int) -> int:
        env.reset(seed=seed, options=C01)
        env.action_space.seed(seed)
        steps, done = 0, False
        while not done:
            _, _, done, _, _ = env.step(env.action_space.sample())
            steps += 1
        return steps

    episode(seeds[0])  # renders the relief tiles
    barrier.wait()
    start, cpu = time.perf_counter(), time.process_time()
    steps = sum(episode(seed) for seed in seeds)
    queue.put((steps, time.perf_counter() - start, time.process_time() - cpu))
    env.close()


def side_by_side(
    kwargs: dict[str, Any], envs: int, seed: int, repeats: int, episodes: int = 1
) -> dict[str, Any]:
    """Steps per second of ``envs`` independent envs in as many processes at once.

    The same episodes as `vector` (c01, process i's k-th on seed ``seed + i + k * envs``)
    without a vector env: no lock-step, no pipes: what the copies get on this machine without
    a vector env.
    """
    context = multiprocessing.get_context("spawn")

    def run() -> dict[str, Any]:
        barrier, queue = context.Barrier(envs), context.Queue()
        workers = [
            context.Process(
                target=_alone,
                args=(kwargs, [seed + i + k * envs for k in range(episodes)], barrier, queue),
            )
            for i in range(envs)
        ]
        for worker in workers:
            worker.start()
        results = [queue.get() for _ in workers]
        for worker in workers:
            worker.join()
        steps, walls = sum(s for s, _, _ in results), [w for _, w, _ in results]
        return {
            "steps_per_s": steps / max(walls),
            "envs": envs,
            "episodes_per_copy": episodes,
            "walls_s": walls,
            "cpu_ms_per_step": 1000.0 * sum(c for _, _, c in results) / steps,
            "load_average": os.getloadavg(),
        }

    return fastest(run, repeats)


def precision_rows(seed: int, repeats: int) -> dict[str, Any]:
    """New plates at the defaults, the grid variance in double then single, ``repeats`` rounds.

    The two alternate so that the machine's drift falls on both; each keeps its fastest round
    and every round's steps/s.
    """
    runs: dict[str, list[dict[str, Any]]] = {"double": [], "single (the default)": []}
    for _ in range(repeats):
        runs["double"].append(new_plates(DOUBLE, seed))
        runs["single (the default)"].append(new_plates(LEARNING, seed))
    return {
        label: max(rows, key=lambda row: row["steps_per_s"])
        | {"rounds_steps_per_s": [row["steps_per_s"] for row in rows]}
        for label, rows in runs.items()
    }


def vector_rows(seed: int, repeats: int, episodes: int = 1) -> dict[str, Any]:
    """make_vec of 1, 2 and 4 in each variant against as many free-running processes."""
    rows: dict[str, Any] = {}
    for envs in (1, 2, 4):
        alone = side_by_side(LEARNING, envs, seed, repeats, episodes)
        rows[f"free-running {envs}"] = alone
        for variant, options in VECTOR_VARIANTS.items():
            if envs == 1 and options:
                continue
            row = vector(LEARNING, envs, seed, repeats, options, episodes)
            row["share_of_free_running"] = row["steps_per_s"] / alone["steps_per_s"]
            rows[f"make_vec {envs}, {variant}"] = row
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument("--repeats", type=int, default=2, help="runs per row, fastest kept")
    parser.add_argument(
        "--groups", default=",".join(GROUPS), help=f"groups to run (of {', '.join(GROUPS)})"
    )
    parser.add_argument(
        "--relief-only", action="store_true", help="time only the relief rows (new plates)"
    )
    parser.add_argument(
        "--vector-episodes",
        type=int,
        default=4,
        help="episodes a copy in each timed run of the vector rows (default 4)",
    )
    args = parser.parse_args()
    if args.relief_only:
        write({"relief (random, new plates)": relief_rows(args.seed)}, args, "speed_env_relief")
        return
    groups = args.groups.split(",")
    unknown = sorted(set(groups) - set(GROUPS))
    if unknown:
        raise SystemExit(f"unknown group(s) {unknown}; expected some of {list(GROUPS)}")
    settings = {
        "learning": ("defaults (learning)", LEARNING, True),
        "paper": ("paper", PAPER, True),
        "reduced": ("paper, reduced", REDUCED, False),
        "fast": ("paper, fast reward", FAST, False),
        "staged": ("fast reward, staged refit, rangefinder", STAGED, False),
    }
    for group in groups:  # each group is written as soon as it is measured
        if group in settings:
            label, kwargs, full = settings[group]
            write({label: rows_of(kwargs, args.seed, args.repeats, full)}, args, "speed_env")
        elif group == "vector":
            rows = vector_rows(args.seed, args.repeats, args.vector_episodes)
            write({"vector (defaults)": rows}, args, "speed_env")
        elif group == "relief":
            write({"relief (random, new plates)": relief_rows(args.seed)}, args, "speed_env")
        elif group == "precision":
            rows = precision_rows(args.seed, args.repeats)
            write({"grid precision (random, new plates)": rows}, args, "speed_env")


def write(rows: dict[str, Any], args: argparse.Namespace, name: str) -> None:
    """Write the report as benchmarks/results/NAME.json and print its steps/s."""
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    # Groups not run this time keep their last measurement (each group says when it was taken).
    kept = json.loads(path.read_text())["rows"] if path.is_file() else {}
    stamp = {"commit": commit(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    report = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "seed": args.seed,
        "repeats": args.repeats,
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "load_average_end": os.getloadavg(),
        "rows": kept | {label: {"measured": stamp, **group} for label, group in rows.items()},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    for setting, group in rows.items():
        for label, row in group.items():
            if isinstance(row, dict):
                cpu = row.get("cpu_ms_per_step", math.nan)
                print(
                    f"{setting:36s} {label:34s} {row['steps_per_s']:7.2f} steps/s, "
                    f"{cpu:6.2f} ms CPU/step"
                )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
