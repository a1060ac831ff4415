"""Write gp-refits.npz: the classifier's training sets at chosen presses of recorded episodes.

    python tests/data/gp_refits.py runs/paper/mapping   # a sweep directory of benchmarks/paper.py

Each case is the training data an episode had at one refit and the theta the refit started from
(the theta recorded at the press before), the guard of tests/explore/method/test_gp_refits.py.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
# (episode key, press index): interior optima, theta on its bounds, early and late presses, both
# policies, chosen from the recorded thetas of the paper's comparison (benchmarks/paper.py).
CASES = (
    ("c01/proposed/s0", 23),
    ("c01/proposed/s0", 60),
    ("c01/proposed/s0", 151),
    ("c02/random/s0", 151),
    ("c03/proposed/s1", 7),
    ("c03/proposed/s1", 15),
    ("c04/proposed/s2", 151),
    ("c04/random/s0", 23),
    ("c04/random/s0", 151),
    ("c05/proposed/s0", 15),
)


def case(episode: Path, press: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, y, start theta) of the refit after press ``press`` (0-based) of a recorded episode."""
    steps = [json.loads(line) for line in (episode / "steps.jsonl").read_text().splitlines()]
    training = np.load(episode / "training.npz")
    n = int(steps[press]["n_train"])
    start = np.array(steps[press - 1]["theta"], dtype=float)
    return training["X"][:n], training["y"][:n].astype(np.int8), start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="a sweep directory of benchmarks/paper.py")
    parser.add_argument("--out", type=Path, default=HERE / "gp-refits.npz")
    args = parser.parse_args()
    arrays: dict[str, np.ndarray] = {}
    for i, (key, press) in enumerate(CASES):
        X, y, start = case(args.sweep / "episodes" / key, press)
        arrays |= {f"X_{i}": X, f"y_{i}": y, f"start_{i}": start}
    arrays["labels"] = np.array([f"{key}@{press}" for key, press in CASES])
    np.savez_compressed(args.out, **arrays)


if __name__ == "__main__":
    main()
