"""How sweeps scale: one sweep on the process pool (1 and 2 workers) and on a local Dask cluster.

The same plan (the same episodes, the same code path) each time; reports wall time, speed-up,
the per-episode cost, what each episode writes to the sweep directory, and a projection for a
1,000-episode sweep on N workers. Writes benchmarks/results/speed_sweeps.json.

    python benchmarks/speed_sweeps.py [--configs 4] [--seeds 2]
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.summaries import SweepResult
from palpate.sim import sim_rig
from palpate.sim.plate import bundled_configurations

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def plan(configurations: int, seeds: int) -> SweepPlan:
    """A small sweep: the paper's method and the best fixed one, the exploration budget."""
    plates = {p.stem: p.read_text() for p in bundled_configurations()[:configurations]}
    policies = [PolicySpec("proposed"), PolicySpec("proposed-lse")]
    settings = EpisodeSettings(save_images=False)
    return SweepPlan(plates, policies, range(seeds), Budget(8, 16, 24), settings)


def written(directory: Path) -> tuple[int, int]:
    """Files and bytes in a sweep directory."""
    files = [p for p in directory.rglob("*") if p.is_file()]
    return len(files), sum(p.stat().st_size for p in files)


def timed(name: str, directory: Path, run: Callable[[Path], SweepResult]) -> dict[str, float]:
    shutil.rmtree(directory, ignore_errors=True)
    started = time.perf_counter()
    result: SweepResult = run(directory)
    wall = time.perf_counter() - started
    files, size = written(directory)
    episodes = len(result.summaries)
    row = {
        "wall_s": wall,
        "episodes": episodes,
        "episode_s_mean": float(np.mean([s.wall_s for s in result.summaries])),
        "files_per_episode": files / episodes,
        "kb_per_episode": size / episodes / 1024,
    }
    print(f"{name:<26} {wall:7.1f} s  {row['episode_s_mean']:.2f} s/episode", flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", type=int, default=4)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "speed_sweeps")
    args = parser.parse_args()
    sweep = plan(args.configs, args.seeds)
    rows = {}
    for workers in (1, 2):
        rows[f"process pool, {workers} worker{'s' if workers > 1 else ''}"] = timed(
            f"process pool x{workers}",
            args.out / f"process-{workers}",
            lambda d, w=workers: run_sweep(sweep, d, sim_rig, engine="process", workers=w),
        )
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        address = cluster.scheduler_address
        rows["Dask local cluster, 2 workers"] = timed(
            "Dask local cluster x2",
            args.out / "dask-2",
            lambda d: run_sweep(sweep, d, sim_rig, engine="dask", scheduler=address),
        )
        client.close()
    one = rows["process pool, 1 worker"]["wall_s"]
    for row in rows.values():
        row["speedup_vs_one_worker"] = one / row["wall_s"]
    per_episode = (
        rows["process pool, 1 worker"]["wall_s"] / rows["process pool, 1 worker"]["episodes"]
    )
    projection = {f"{n} workers": 1000 * per_episode / n / 60 for n in (2, 8, 32, 128)}
    report = {"plan": {"configurations": args.configs, "seeds": args.seeds}, "rows": rows}
    report["projection_1000_episodes_min"] = projection
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "speed_sweeps.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
