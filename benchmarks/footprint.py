"""The sensor's footprint, measured: P(felt | a bead at offset d) from simulated presses.

Presses of the real testbed (SimRig, perception at eps 1.55 mm and the 4 mm^2 minimum area) at
offsets 0-10 mm from a lone bead and from a bead with neighbours, along a row, a column and the
diagonal, at several press depths and noise seeds; and presses on bare foam for the
false-positive rate. Writes benchmarks/results/footprint.json and benchmarks/figures/footprint.png.

    nice -n 10 .venv/bin/python benchmarks/footprint.py [--seeds 96] [--depths 8,10,11,12,12.5]
        [--foam paper|reference]

``--holes`` measures a lone bead at several holes; with ``--around`` each in eight directions
(both ways along the row, the column and the two diagonals), so that a press between four holes,
where a cover's presses sit, is measured in every quadrant (footprint_around[_FOAM].json).

``--foam`` measures another calibration of the contact model (`palpate.sim.calibration`); its
results go to footprint_NAME.json and footprint_NAME.png unless --out and --figure say otherwise.

The foam is 12.7 mm thick, so no press goes deeper than 12.7 mm (`PlateGeometry` refuses it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from palpate.explore.method.footprint import Footprint, estimate_footprint, wilson_interval
from palpate.explore.method.perception import PerceptionParams, perceive
from palpate.explore.rig import Touch
from palpate.sim.calibration import DEFAULT_CALIBRATION
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.plate import BeadConfiguration
from palpate.sim.rig import SimRig
from palpate.sim.sensor import DenseTact

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "footprint.json"
DEFAULT_FIGURE = ROOT / "benchmarks" / "figures" / "footprint.png"

TARGET = (5, 17)  # the bead whose footprint is measured, mid-plate
# Its neighbours lie on the side away from the presses (-x, -y), so that every offset measures
# the target bead with neighbours beside it, not the neighbours themselves.
NEIGHBOURS = ((5, 16), (4, 17), (4, 16))
DIRECTIONS = {"row (+x)": (1.0, 0.0), "column (+y)": (0.0, 1.0), "diagonal": (1.0, 1.0)}
# Every way out of a hole along the lattice: the axes reach the next hole at 8.5 mm, the
# diagonals pass between four holes (6.0 mm from each) first.
AXES = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}
DIAGONALS = {"+x+y": (1.0, 1.0), "-x+y": (-1.0, 1.0), "-x-y": (-1.0, -1.0), "+x-y": (1.0, -1.0)}
AROUND = AXES | DIAGONALS
STEP_MM = 0.5
MAX_OFFSET_MM = 10.0


class Press(NamedTuple):
    """One press of the measurement: where, and what perception made of it."""

    offset_mm: float
    direction: str
    seed: int
    felt_bead: bool
    any_cluster: bool


def felt_bead(touch: Touch, bead_xy: tuple[float, float], radius_mm: float, params) -> bool:
    """Whether a perceived cluster reaches the bead: its hull within a bead radius of the centre.

    The bump of a bead seen off the axis lies on its near side, so its hull need not cover the
    bead's centre; a cluster that comes within a bead radius of it is that bead's.
    """
    for cluster in perceive(touch, params).clusters:
        hull = touch.pixels_to_workspace(cluster.hull[:, 1], cluster.hull[:, 0])
        contour = hull.astype(np.float32).reshape(-1, 1, 2)
        if len(contour) < 3:
            distance = -float(np.min(np.hypot(*(hull - bead_xy).T)))
        else:
            distance = cv2.pointPolygonTest(contour, bead_xy, True)
        if distance >= -radius_mm:
            return True
    return False


def offsets() -> np.ndarray:
    """The offsets measured, mm."""
    return np.arange(0.0, MAX_OFFSET_MM + STEP_MM / 2, STEP_MM)


def press_series(
    configuration: BeadConfiguration,
    plate: PlateGeometry,
    seeds: Sequence[int],
    params: PerceptionParams,
    sensor: SensorParams | None = None,
    target: tuple[int, int] = TARGET,
    directions: dict[str, tuple[float, float]] = DIRECTIONS,
) -> list[Press]:
    """Every (direction, offset, seed) press around the bead in hole ``target`` (row, col)."""
    sensor = sensor or SensorParams()
    device = DenseTact(configuration, plate, sensor, plate.workspace())
    ((bx, by),) = plate.hole_centres_mm(np.array([target[0]]), np.array([target[1]]))
    bead = (float(bx), float(by))
    out = []
    try:
        for seed in seeds:
            rig = SimRig(configuration, seed=seed, sensor=sensor, plate=plate, device=device)
            for k, (name, (ux, uy)) in enumerate(directions.items()):
                norm = math.hypot(ux, uy)
                # The axis press is the same point in every direction: each direction presses
                # it under a seed of its own, so that the axis gets as many draws as any offset.
                axis = SimRig(
                    configuration,
                    seed=seed + k * len(seeds) * 1000,
                    sensor=sensor,
                    plate=plate,
                    device=device,
                )
                for d in offsets():
                    x, y = bead[0] + d * ux / norm, bead[1] + d * uy / norm
                    touch = (axis if d == 0 else rig).press(x, y)
                    found = perceive(touch, params)
                    out.append(
                        Press(
                            float(d),
                            name,
                            int(seed),
                            felt_bead(touch, bead, plate.bead_radius_mm, params),
                            bool(found.clusters),
                        )
                    )
    finally:
        device.close()
    return out


def false_positives(
    plate: PlateGeometry,
    seeds: Sequence[int],
    per_seed: int,
    params: PerceptionParams,
    sensor: SensorParams | None = None,
) -> dict:
    """Presses on bare foam at seeded uniform points: how many report a cluster."""
    empty = BeadConfiguration.empty(plate)
    sensor = sensor or SensorParams()
    device = DenseTact(empty, plate, sensor, plate.workspace())
    workspace = plate.workspace()
    positives = presses = 0
    try:
        for seed in seeds:
            rig = SimRig(empty, seed=seed, sensor=sensor, plate=plate, device=device)
            rng = np.random.default_rng([seed, 7])
            points = rng.uniform(
                [workspace.x_min, workspace.y_min],
                [workspace.x_max, workspace.y_max],
                (per_seed, 2),
            )
            for x, y in points:
                positives += bool(perceive(rig.press(float(x), float(y)), params).clusters)
                presses += 1
    finally:
        device.close()
    low, high = wilson_interval(positives, presses)
    return {
        "presses": presses,
        "positives": positives,
        "rate": positives / presses,
        "wilson95": [low, high],
    }


def summarize(
    presses: list[Press], depth_mm: float, directions: dict[str, tuple[float, float]] = DIRECTIONS
) -> dict:
    """The pooled footprint, the radii, and each direction's curve."""
    d = np.array([p.offset_mm for p in presses])
    footprint = estimate_footprint(d, [p.felt_bead for p in presses], press_depth_mm=depth_mm)
    anything = estimate_footprint(d, [p.any_cluster for p in presses], press_depth_mm=depth_mm)
    by_direction = {}
    for name in directions:
        mine = [p for p in presses if p.direction == name]
        curve = estimate_footprint(
            [p.offset_mm for p in mine], [p.felt_bead for p in mine], press_depth_mm=depth_mm
        )
        by_direction[name] = {"p_felt": list(curve.p_felt), **radii(curve)}
    return {
        "footprint": footprint.to_json(),
        **radii(footprint),
        "clear_radius_95_conservative_mm": footprint.clear_radius_mm(0.05, conservative=True),
        "any_cluster_p": list(anything.p_felt),
        "directions": by_direction,
    }


def radii(footprint: Footprint) -> dict[str, float]:
    """The clear radii at 90 and 95 % detection and the half-detection radius, mm."""
    return {
        "clear_radius_90_mm": footprint.clear_radius_mm(0.10),
        "clear_radius_95_mm": footprint.clear_radius_mm(0.05),
        "half_radius_mm": footprint.radius_at(0.5),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=96, help="noise seeds per offset (96)")
    parser.add_argument("--depths", default="8,10,11,12,12.5", help="press depths, mm")
    parser.add_argument("--foam-presses", type=int, default=40, help="bare-foam presses per seed")
    parser.add_argument("--foam", default=DEFAULT_CALIBRATION, help="contact calibration (paper)")
    parser.add_argument("--out", type=Path, help="results (default footprint[_FOAM].json)")
    parser.add_argument("--figure", type=Path, help="figure (default footprint[_FOAM].png)")
    parser.add_argument(
        "--replot", action="store_true", help="redraw the figure from --out, pressing nothing"
    )
    parser.add_argument("--workers", type=int, default=2, help="processes for --holes")
    parser.add_argument(
        "--holes",
        default="",
        help="ROW,COL;ROW,COL...: a lone bead's footprint at each of these holes instead (at the "
        "first of --depths), into footprint_holes[_FOAM].json",
    )
    parser.add_argument(
        "--around",
        action="store_true",
        help="with --holes: eight directions at each hole, into footprint_around[_FOAM].json",
    )
    args = parser.parse_args()
    if args.holes:
        by_hole(args)
        return
    sensor = SensorParams(calibration=args.foam)
    args.out = args.out or DEFAULT_OUT.with_name(f"footprint{_suffix(args.foam)}.json")
    args.figure = args.figure or DEFAULT_FIGURE.with_name(f"footprint{_suffix(args.foam)}.png")
    if args.replot:
        figure(json.loads(args.out.read_text()), args.figure)
        return
    depths = [float(v) for v in args.depths.split(",")]
    seeds = list(range(args.seeds))
    params = PerceptionParams()
    lone = BeadConfiguration.from_holes([TARGET])
    group = BeadConfiguration.from_holes([TARGET, *NEIGHBOURS])
    started = time.perf_counter()
    results: dict = {
        "perception": {"eps_mm": params.eps_mm, "min_area_mm2": params.min_area_mm2},
        "sensor": "SensorParams() defaults"
        if args.foam == DEFAULT_CALIBRATION
        else f"SensorParams(calibration={args.foam!r})",
        "seeds": args.seeds,
        "offsets_mm": offsets().tolist(),
        "directions": list(DIRECTIONS),
        "target_hole": list(TARGET),
        "neighbours": [list(h) for h in NEIGHBOURS],
        "depths": {},
    }
    for depth in depths:
        plate = replace(PlateGeometry(), press_depth_mm=depth)
        print(f"press depth {depth:g} mm ...", file=sys.stderr)
        row = {
            "lone": summarize(press_series(lone, plate, seeds, params, sensor), depth),
            "neighbours": summarize(press_series(group, plate, seeds, params, sensor), depth),
            "bare_foam": false_positives(plate, seeds, args.foam_presses, params, sensor),
        }
        results["depths"][f"{depth:g}"] = row
    results["wall_s"] = time.perf_counter() - started
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1) + "\n")
    print_table(results)
    print(f"wrote {args.out}")
    if figure(results, args.figure):
        print(f"wrote {args.figure}")


def _suffix(foam: str) -> str:
    """A results file's name suffix for a calibration ("" for the default)."""
    return "" if foam == DEFAULT_CALIBRATION else f"_{foam}"


# The offsets where the curve is steep at the 12 mm press, compared between holes.
STEEP_MM = (5.5, 6.0, 6.5, 7.0)


def _hole_footprint(job: tuple) -> dict:
    """The lone-bead footprint (as JSON) of one hole, and each direction's counts felt.

    A worker's share of `by_hole`.
    """
    hole, plate, seeds, params, sensor, directions = job
    print(f"hole {hole} ...", file=sys.stderr)
    lone = BeadConfiguration.from_holes([hole])
    presses = press_series(lone, plate, seeds, params, sensor, hole, directions)
    felt = {
        name: [
            sum(p.felt_bead for p in presses if p.direction == name and p.offset_mm == d)
            for d in offsets()
        ]
        for name in directions
    }
    return {
        **summarize(presses, plate.press_depth_mm, directions)["footprint"],
        "by_direction": felt,
    }


def by_hole(args: argparse.Namespace) -> None:
    """A lone bead's footprint at several holes, and whether they differ beyond sampling.

    At each of `STEEP_MM` the holes' counts felt are one contingency table; the chi-square test
    of homogeneity (`scipy.stats.chi2_contingency`) says whether one curve fits every hole.
    """
    from scipy.stats import chi2_contingency

    holes = [tuple(int(v) for v in h.split(",")) for h in args.holes.split(";")]
    depth = float(args.depths.split(",")[0])
    plate = replace(PlateGeometry(), press_depth_mm=depth)
    sensor, params, seeds = (
        SensorParams(calibration=args.foam),
        PerceptionParams(),
        range(args.seeds),
    )
    started = time.perf_counter()
    directions = AROUND if args.around else DIRECTIONS
    jobs = [(hole, plate, seeds, params, sensor, directions) for hole in holes]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        found = list(pool.map(_hole_footprint, jobs))
    curves = {f"{hole[0]},{hole[1]}": curve for hole, curve in zip(holes, found, strict=True)}
    at = {offset: offsets().tolist().index(offset) for offset in STEEP_MM}
    steep = {}
    for offset, k in at.items():
        felt = [c["felt"][k] for c in curves.values()]
        pressed = [c["presses"][k] for c in curves.values()]
        table = np.array([felt, [n - f for f, n in zip(felt, pressed, strict=True)]])
        p = float(chi2_contingency(table)[1]) if table.min(axis=1).all() else math.nan
        steep[f"{offset:g}"] = {"felt": felt, "presses": pressed, "homogeneity_p": p}
    results = {
        "foam": args.foam,
        "depth_mm": depth,
        "seeds": args.seeds,
        "holes": curves,
        "steep": steep,
        "directions": list(directions),
        "wall_s": time.perf_counter() - started,
    }
    if args.around:
        results["axes_against_diagonals"] = axes_against_diagonals(curves, len(seeds))
    name = "footprint_around" if args.around else "footprint_holes"
    out = args.out or DEFAULT_OUT.with_name(f"{name}{_suffix(args.foam)}.json")
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"{'hole':>8} " + " ".join(f"{o:>6g}" for o in STEEP_MM))
    for name, curve in curves.items():
        cells = [curve["felt"][k] / curve["presses"][k] for k in at.values()]
        print(f"{name:>8} " + " ".join(f"{c:6.3f}" for c in cells))
    print(
        "homogeneity p: " + ", ".join(f"{o} mm {v['homogeneity_p']:.3g}" for o, v in steep.items())
    )
    for offset, row in results.get("axes_against_diagonals", {}).items():
        print(
            f"{offset} mm: axes {row['axes']:.3f} ({row['axes_presses']}), diagonals "
            f"{row['diagonals']:.3f} ({row['diagonals_presses']}), Fisher p {row['fisher_p']:.3g}"
        )
    print(f"wrote {out}")


def axes_against_diagonals(curves: dict[str, dict], seeds: int) -> dict[str, dict]:
    """Where the curve is steep, the share felt along the axes and along the diagonals.

    At every offset where the holes' pooled P(felt) lies between 0.02 and 0.98 (the other
    offsets cannot tell directions apart). Every direction of every hole presses each offset
    once per seed, so a class's presses are its directions times holes times seeds. Fisher's
    exact test (`scipy.stats.fisher_exact`) says whether the two classes differ beyond sampling.
    """
    from scipy.stats import fisher_exact

    classes = (("axes", AXES), ("diagonals", DIAGONALS))
    pressed = {group: len(names) * len(curves) * seeds for group, names in classes}
    out = {}
    for k, offset in enumerate(offsets().tolist()):
        felt = {
            group: sum(c["by_direction"][name][k] for c in curves.values() for name in names)
            for group, names in classes
        }
        if not 0.02 < sum(felt.values()) / sum(pressed.values()) < 0.98:
            continue
        table = [[felt[g], pressed[g] - felt[g]] for g in ("axes", "diagonals")]
        out[f"{offset:g}"] = {
            "axes": felt["axes"] / pressed["axes"],
            "axes_presses": pressed["axes"],
            "diagonals": felt["diagonals"] / pressed["diagonals"],
            "diagonals_presses": pressed["diagonals"],
            "fisher_p": float(fisher_exact(table)[1]),
        }
    return out


def print_table(results: dict) -> None:
    print(
        f"{'depth':>6} {'case':11} {'clear 90%':>9} {'clear 95%':>9} {'95% cons.':>9} "
        f"{'P=0.5':>6} {'bare-foam FP':>20}"
    )
    for depth, row in results["depths"].items():
        foam = row["bare_foam"]
        for case in ("lone", "neighbours"):
            r = row[case]
            fp = (
                f"{foam['positives']}/{foam['presses']} ({100 * foam['rate']:.2f} %)"
                if case == "lone"
                else ""
            )
            clear = (r["clear_radius_90_mm"], r["clear_radius_95_mm"])
            print(
                f"{depth:>6} {case:11} {clear[0]:9.2f} {clear[1]:9.2f}"
                f" {r['clear_radius_95_conservative_mm']:9.2f} {r['half_radius_mm']:6.2f} {fp:>20}"
            )


def figure(results: dict, path: Path) -> bool:
    """P(felt) against offset per depth (lone bead, Wilson band) and with neighbours (dashed)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        print("matplotlib is missing (the plot extra): no figure", file=sys.stderr)
        return False
    fig = Figure(figsize=(7.5, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for k, (depth, row) in enumerate(results["depths"].items()):
        color = f"C{k}"
        lone = Footprint.from_json(row["lone"]["footprint"])
        ax.plot(lone.offsets_mm, lone.p_felt, color=color, label=f"{depth} mm, lone bead")
        ax.fill_between(lone.offsets_mm, lone.lower, lone.upper, color=color, alpha=0.15, lw=0)
        near = Footprint.from_json(row["neighbours"]["footprint"])
        ax.plot(near.offsets_mm, near.p_felt, color=color, ls="--", lw=1)
    ax.axhline(0.95, color="0.5", lw=0.6, ls=":")
    ax.set_xlabel("bead offset from the press axis, mm")
    ax.set_ylabel("P(felt)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(
        f"Sensor footprint ({results['seeds']} seeds; dashed: with neighbours; band: Wilson 95 %)",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(0.0, 0.45))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return True


if __name__ == "__main__":
    main()
