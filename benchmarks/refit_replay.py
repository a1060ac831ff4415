"""Replay recorded episodes' refits with and without the carried curvature: evaluations and theta.

Reads the episodes of a `paper.py` sweep (``--out``, its ``mapping`` sweep by default) and refits
each one's classifier press by press on its recorded training set, twice in one process: with
`GPParams.carry_curvature` (a refit after `add` searches theta from the last search's inverse
Hessian, `quasi_newton`) and without it (the paper's refit: L-BFGS-B from the identity). Counts
evaluations per refit and the carried searches that fell back on L-BFGS-B, compares the two
thetas and their marginal likelihoods (the refits where one is higher by more than 1e-6
relative), and checks the paper's replay against the theta the episode recorded. Writes
benchmarks/results/refit_replay.json.

    python benchmarks/refit_replay.py runs/paper [--sweep-name mapping] [--episodes 60]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from common import commit, machine
from threadpoolctl import threadpool_limits

from palpate.explore.method import quasi_newton
from palpate.explore.method.gp import GPParams, LaplaceGPC

RESULTS = Path(__file__).resolve().parent / "results"


class Counter:
    """Counts a classifier's evaluations of the marginal likelihood and its gradient."""

    def __init__(self) -> None:
        self.evaluations = 0

    def wrap(self, gp: LaplaceGPC) -> None:
        """Count every evaluation ``gp`` makes from now on."""
        evaluate = gp._lml_and_gradient

        def counted(theta: tuple[float, float]) -> tuple[float, np.ndarray]:
            self.evaluations += 1
            return evaluate(theta)

        gp._lml_and_gradient = counted  # type: ignore[method-assign]


def replay(episode: Path, carried: bool) -> dict[str, list[float]]:
    """Every refit of one episode: evaluations, CPU seconds, theta and its log likelihood."""
    steps = [json.loads(line) for line in (episode / "steps.jsonl").read_text().splitlines()]
    training = np.load(episode / "training.npz")
    X, y = training["X"], training["y"].astype(float)
    gp = GPParams(carry_curvature=carried).build()
    counter = Counter()
    counter.wrap(gp)
    rows: dict[str, list[float]] = {"evaluations": [], "cpu_s": [], "lml": [], "recorded": []}
    thetas = []
    done = 0
    for step in steps:
        n = int(step["n_train"])
        before = counter.evaluations
        start = time.process_time()
        gp.add(X[done:n], y[done:n])
        rows["cpu_s"].append(time.process_time() - start)
        rows["evaluations"].append(counter.evaluations - before)
        rows["lml"].append(float(gp.log_marginal_likelihood()))
        thetas.append(np.log(gp.theta))
        rows["recorded"].append(float(np.max(np.abs(thetas[-1] - np.log(step["theta"])))))
        done = n
    rows["log_theta"] = [list(t) for t in thetas]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="a paper.py --out directory")
    parser.add_argument("--sweep-name", default="mapping")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--out", type=Path, default=RESULTS / "refit_replay.json")
    args = parser.parse_args()
    root = args.sweep / args.sweep_name / "episodes"
    episodes = sorted(p.parent for p in root.glob("*/*/*/steps.jsonl"))[: args.episodes]
    declined = _count_declines()
    per_episode = []
    with threadpool_limits(1):
        for episode in episodes:
            new, old = replay(episode, True), replay(episode, False)
            theta_moved = np.max(np.abs(np.array(new["log_theta"]) - old["log_theta"]), axis=1)
            # The carried search's log likelihood against the paper's, relative to its size.
            gain = (np.array(new["lml"]) - old["lml"]) / np.maximum(1, np.abs(old["lml"]))
            per_episode.append(
                {
                    "episode": str(episode.relative_to(root)),
                    "refits": len(new["evaluations"]),
                    "evaluations": [sum(new["evaluations"]), sum(old["evaluations"])],
                    "cpu_s": [sum(new["cpu_s"]), sum(old["cpu_s"])],
                    "theta_moved_max": float(theta_moved.max()),
                    "theta_moved_over_1e-6": int(np.sum(theta_moved > 1e-6)),
                    "lml_lower_max_rel": float(np.max(-gain)),
                    "lml_lower_refits": [int(i) for i in np.flatnonzero(gain < -1e-6)],
                    "lml_higher_refits": [int(i) for i in np.flatnonzero(gain > 1e-6)],
                    "old_against_recorded_max": float(max(old["recorded"])),
                }
            )
            print(json.dumps(per_episode[-1]))
    summary = _summary(per_episode, declined())
    print(json.dumps(summary, indent=1))
    args.out.write_text(
        json.dumps(
            {"commit": commit(), "machine": machine(), "summary": summary, "episodes": per_episode},
            indent=1,
        )
        + "\n"
    )


def _count_declines():
    """Count the carried searches that declined (None: L-BFGS-B then ran) from here on."""
    minimize = quasi_newton.minimize
    counts = {"declined": 0, "searches": 0}

    def counted(*args, **kwargs):
        found = minimize(*args, **kwargs)
        counts["searches"] += 1
        counts["declined"] += found is None
        return found

    quasi_newton.minimize = counted
    return lambda: dict(counts)


def _summary(per_episode: list[dict], declined: dict[str, int]) -> dict:
    refits = sum(e["refits"] for e in per_episode)
    new, old = (sum(e["evaluations"][i] for e in per_episode) for i in (0, 1))
    cpu_new, cpu_old = (sum(e["cpu_s"][i] for e in per_episode) for i in (0, 1))
    return {
        "episodes": len(per_episode),
        "refits": refits,
        "evaluations_per_refit": [new / refits, old / refits],
        "cpu_s": [cpu_new, cpu_old],
        "speed_up": cpu_old / cpu_new,
        "carried_searches": declined["searches"],
        "declined": declined["declined"],
        "theta_moved_max": max(e["theta_moved_max"] for e in per_episode),
        "theta_moved_over_1e-6": sum(e["theta_moved_over_1e-6"] for e in per_episode),
        "lml_lower_max_rel": max(e["lml_lower_max_rel"] for e in per_episode),
        "lml_lower_refits": sum(len(e["lml_lower_refits"]) for e in per_episode),
        "lml_higher_refits": sum(len(e["lml_higher_refits"]) for e in per_episode),
        "old_against_recorded_max": max(e["old_against_recorded_max"] for e in per_episode),
    }


if __name__ == "__main__":
    main()
