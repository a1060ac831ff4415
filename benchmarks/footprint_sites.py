"""P(felt) where the coverage searches press: a square's centre (6.01 mm) and an edge's midpoint.

The footprint benchmark measures one bead mid-plate; the searches press the centres of squares of
four holes (6.01 mm from each, diagonally) and, on a second look, edges' midpoints (4.25 mm).
This presses lone beads across the plate (edge rows and columns too) at those points under the
episodes' rig and perception (felt: any cluster, as an episode counts it), several noise seeds,
and prints the felt rate per case with its Wilson 95 % interval.

    nice -n 10 python benchmarks/footprint_sites.py [--seeds 6]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from common import ROOT

from palpate.explore.method.footprint import wilson_interval
from palpate.explore.method.perception import PerceptionParams, perceive
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.plate import BeadConfiguration
from palpate.sim.rig import SimRig
from palpate.sim.sensor import DenseTact

# Lone beads: the plate's first and last rows and columns, and inside.
BEADS = ((0, 0), (0, 16), (9, 33), (9, 8), (4, 0), (5, 33), (2, 5), (5, 17), (7, 25), (3, 12))
RESULTS = ROOT / "benchmarks" / "results" / "footprint_sites.json"


def press_points(plate: PlateGeometry, row: int, col: int) -> dict[str, list[tuple[float, float]]]:
    """The bead's square centres (diagonal) and edge midpoints (row, column) inside the plate."""
    (x, y), half = plate.hole_centres_mm(np.array([row]), np.array([col]))[0], plate.pitch_mm / 2
    workspace = plate.workspace()
    points = {
        "square centre (6.01 mm)": [
            (x + sx * half, y + sy * half) for sx in (-1, 1) for sy in (-1, 1)
        ],
        "edge midpoint (4.25 mm)": [(x + half, y), (x - half, y), (x, y + half), (x, y - half)],
    }
    return {k: [p for p in v if workspace.contains(*p)] for k, v in points.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=6)
    args = parser.parse_args()
    plate, sensor, params = PlateGeometry(), SensorParams(), PerceptionParams()
    counts: dict[str, list[int]] = {}
    for row, col in BEADS:
        configuration = BeadConfiguration.from_holes([(row, col)], plate)
        device = DenseTact(configuration, plate, sensor, plate.workspace())
        edge = row in (0, plate.rows - 1) or col in (0, plate.cols - 1)
        try:
            for seed in range(args.seeds):
                rig = SimRig(configuration, seed=seed, sensor=sensor, plate=plate, device=device)
                for kind, points in press_points(plate, row, col).items():
                    for x, y in points:
                        felt = bool(perceive(rig.press(x, y), params).clusters)
                        for key in (kind, f"{kind}, {'edge' if edge else 'inside'} beads"):
                            counts.setdefault(key, [0, 0])
                            counts[key][0] += felt
                            counts[key][1] += 1
        finally:
            device.close()
    rows = {}
    print("| press at | felt / presses | P(felt) | Wilson 95 % |")
    print("|---|---|---|---|")
    for key, (felt, n) in sorted(counts.items()):
        lo, hi = wilson_interval(felt, n)
        rows[key] = {"felt": felt, "presses": n, "lower": lo, "upper": hi}
        print(f"| {key} | {felt}/{n} | {felt / n:.2f} | {lo:.2f}-{hi:.2f} |")
    RESULTS.write_text(json.dumps({"beads": BEADS, "seeds": args.seeds, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
