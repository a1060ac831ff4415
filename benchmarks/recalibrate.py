"""Recalibrate the layered contact model against the reference press (issue 20, item 4).

Solves the reference (sim.reference, with the layered model's own foam law and gel: the
structure alone) once for the fit's presses and caches its deformation grids in
benchmarks/results/recalibrate_reference.json; fits the layered model's free constants to them
with scipy.optimize; then compares both calibrations with the reference press by press.

    nice -n 10 .venv/bin/python benchmarks/recalibrate.py [--resolve] [--pitch 0.44]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import cv2
import numpy as np
from common import commit, write_generated
from fidelity import centre_of, configuration, summary, testbed_materials
from scipy.optimize import least_squares

from palpate.sim.calibration import CALIBRATIONS, EXTRA_CONSTANTS, FREE_CONSTANTS
from palpate.sim.contact import ContactModel
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.reference.press import ReferencePress, detection_offset_mm
from palpate.sim.sensor import DenseTact

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "benchmarks" / "results" / "recalibrate_reference.json"
OUT = ROOT / "benchmarks" / "results" / "recalibrate.json"
FIGURE = ROOT / "benchmarks" / "figures" / "fidelity_calibrations.png"
OFFSETS_MM = np.arange(0.0, 10.25, 0.5)
DEPTHS_MM = (8.0, 10.0, 11.0, 12.5)  # checked, not fitted
PROFILE_HALF_MM = 12.0  # the profile is compared within 12 mm of the axis (as fidelity.py)
# The targets.
TARGET_DETECTION_MM, TARGET_PEAK, TARGET_RMS_MM = 1.0, 0.15, 0.3
# Where the fit may look: physically plausible, and inside `SensorParams`' checks.
BOUNDS = {
    "spread_mm": (0.3, 6.0),
    "gel_modulus_mpa": (0.02, 2.0),
    "gel_thickness_mm": (1.0, 10.0),
    "foam_plateau_kpa": (1.0, 100.0),
    "foam_modulus_mpa": (0.05, 5.0),
    "foam_densification_strain": (0.5, 0.99),
    "foam_densification_mpa": (0.05, 20.0),
}


def fit_presses(plate: PlateGeometry) -> list[dict]:
    """The fit's presses (12 mm): offsets 0-10 mm in 0.5 mm steps, between two, four, bare."""
    from fidelity import BARE_XY, PAIR, QUAD, SINGLE

    sx, sy = centre_of(plate, SINGLE)
    out = [{"name": f"offset {d:g} mm", "xy": (sx + d, sy), "near": [(sx, sy)]} for d in OFFSETS_MM]
    for name, holes in (("between two", PAIR), ("between four", QUAD)):
        rows, cols = np.array(holes).T
        near = [tuple(float(v) for v in p) for p in plate.hole_centres_mm(rows, cols)]
        out.append({"name": name, "xy": centre_of(plate, holes), "near": near})
    out.append({"name": "bare foam", "xy": BARE_XY, "near": []})
    return [{**p, "depth_mm": plate.press_depth_mm} for p in out]


def depth_presses(plate: PlateGeometry) -> list[dict]:
    """Presses the fit does not see: on the axis, 4 and 8 mm off, bare foam, at other depths."""
    chosen = ("offset 0 mm", "offset 4 mm", "offset 8 mm", "bare foam")
    points = [p for p in fit_presses(plate) if p["name"] in chosen]
    return [{**p, "depth_mm": d} for d in DEPTHS_MM for p in points]


def all_presses(plate: PlateGeometry) -> list[dict]:
    return fit_presses(plate) + depth_presses(plate)


def solve_reference(pitch_mm: float) -> dict:
    """Solve the reference (the layered model's constants) for every press; the cache."""
    plate, sensor = PlateGeometry(), replace(SensorParams(), noise_mm=0.0)
    centres = configuration(plate).centres_mm(plate)
    materials, law = testbed_materials(sensor)
    started = time.perf_counter()
    ref = ReferencePress(materials, plate, sensor, pitch_mm=pitch_mm, foam_law=law, max_strain=0.99)
    grids, start = [], None
    for p in all_presses(plate):
        result = ref.press(*p["xy"], centres, press_depth_mm=p["depth_mm"], start=start)
        start = result.solution.pressure_mpa
        grids.append(np.round(result.deformation_mm, 4).tolist())
        print(
            f"reference {p['name']} at {p['depth_mm']:g} mm: peak {result.image_mm.max():.3f} mm",
            file=sys.stderr,
        )
    return {
        "what": "reference press (sim.reference) with the layered model's own foam law and gel "
        "(benchmarks/fidelity.py testbed_materials), noise-free",
        "materials": asdict(materials),
        "pitch_mm": ref.pitch_mm,
        "grid_px": ref.n,
        "solve_s": time.perf_counter() - started,
        "presses": [
            {"name": p["name"], "xy": list(p["xy"]), "depth_mm": p["depth_mm"]}
            for p in all_presses(plate)
        ],
        "deformation_mm": grids,
    }


def reference_images(cache: dict, sensor: SensorParams) -> list[np.ndarray]:
    """The cached reference grids resampled to the sensor's image (as `ReferencePress`)."""
    n = sensor.image_px
    offsets = (np.arange(n) - (n - 1) / 2) * sensor.mm_per_px
    inside = np.hypot(offsets[None, :], offsets[:, None]) <= sensor.dome_radius_mm
    out = []
    for grid in cache["deformation_mm"]:
        image = cv2.resize(
            np.asarray(grid, dtype=np.float32), (n, n), interpolation=cv2.INTER_LINEAR
        )
        out.append(np.where(inside, image, np.float32(0)))
    return out


class Layered:
    """The layered model on given presses, reliefs rendered once (a fit runs no MuJoCo)."""

    def __init__(self, sensor: SensorParams, points: list[dict]) -> None:
        self.plate = PlateGeometry()
        self.points = points
        device = DenseTact(configuration(self.plate), self.plate, sensor, self.plate.workspace())
        try:
            self.reliefs = [device.relief(*p["xy"]) for p in points]
            self._to_image = device._to_image
        finally:
            device.close()

    def images(self, sensor: SensorParams) -> list[np.ndarray]:
        """Each press's noise-free deformation image under ``sensor``'s constants, mm."""
        models: dict[float, ContactModel] = {}
        out = []
        for p, relief in zip(self.points, self.reliefs, strict=True):
            depth = p.get("depth_mm", self.plate.press_depth_mm)
            if depth not in models:
                models[depth] = ContactModel(sensor, replace(self.plate, press_depth_mm=depth))
            out.append(self._to_image(models[depth].deformation(relief)))
        return out


def _profile(image: np.ndarray, sensor: SensorParams) -> np.ndarray:
    n = sensor.image_px
    r = np.abs((np.arange(n) - (n - 1) / 2) * sensor.mm_per_px)
    return image[n // 2, r <= PROFILE_HALF_MM]


def residuals(layered: list[np.ndarray], reference: list[np.ndarray], sensor) -> np.ndarray:
    """The fit's residuals: each press's profile (mm, every 4th pixel), its peak's error.

    The peak's relative error is weighted so that 15 % of peak counts as three profile samples
    0.3 mm off (the targets' ratio).
    """
    out = []
    for a, b in zip(layered, reference, strict=True):
        out.append((_profile(a, sensor) - _profile(b, sensor))[::4])
        out.append([(a.max() / b.max() - 1) * TARGET_RMS_MM / TARGET_PEAK * 3])
    return np.concatenate([np.asarray(v, dtype=float) for v in out])


def with_constants(base: SensorParams, values: dict[str, float]) -> SensorParams:
    return replace(base, **{n: float(v) for n, v in values.items()})


def fit(
    layered: Layered, reference: list[np.ndarray], names: tuple[str, ...], start: SensorParams
) -> dict:
    """Least squares over the constants ``names`` (log-scaled, bounded), from ``start``."""
    x0 = np.log([getattr(start, n) for n in names])
    low, high = (np.log([BOUNDS[n][k] for n in names]) for k in (0, 1))
    x0 = np.clip(x0, low + 1e-9, high - 1e-9)
    calls = [0]

    def cost(x: np.ndarray) -> np.ndarray:
        calls[0] += 1
        sensor = with_constants(start, dict(zip(names, np.exp(x), strict=True)))
        return residuals(layered.images(sensor), reference, sensor)

    started = time.perf_counter()
    result = least_squares(cost, x0, bounds=(low, high), diff_step=1e-3, max_nfev=300)
    return {
        "free": list(names),
        "start": {n: getattr(start, n) for n in names},
        "values": {n: float(v) for n, v in zip(names, np.exp(result.x), strict=True)},
        "cost": float(result.cost),
        "rms_residual": float(np.sqrt(np.mean(result.fun**2))),
        "evaluations": calls[0],
        "status": result.message,
        "s": time.perf_counter() - started,
    }


def compare(
    points: list[dict], images: list[np.ndarray], reference: list[np.ndarray], sensor
) -> dict:
    """Each press's peak, profile RMS and felt verdict against the reference; the targets."""
    rows = []
    for p, a, b in zip(points, images, reference, strict=True):
        depth = p.get("depth_mm", 12.0)
        la = summary(a, *p["xy"], p["near"], sensor, depth)
        rb = summary(b, *p["xy"], p["near"], sensor, depth)
        rms = float(np.sqrt(np.mean((_profile(a, sensor) - _profile(b, sensor)) ** 2)))
        rows.append(
            {
                "press": p["name"],
                "depth_mm": depth,
                "peak_mm": [la["peak_mm"], rb["peak_mm"]],
                "peak_error": la["peak_mm"] / rb["peak_mm"] - 1,
                "clusters": [la["clusters"], rb["clusters"]],
                "felt": [la["felt"], rb["felt"]],
                "centroid_error_mm": [la["centroid_error_mm"], rb["centroid_error_mm"]],
                "profile_rms_mm": rms,
                "profile_mm": [la["profile_mm"], rb["profile_mm"]],
            }
        )
    return rows


def targets(rows: list[dict]) -> dict:
    """The issue's targets over the 12 mm presses (detection over the 0-10 mm offsets)."""
    rows = [r for r in rows if r["depth_mm"] == 12.0]
    offs = [r for r in rows if r["press"].startswith("offset")]
    offsets = [float(r["press"].split()[1]) for r in offs]
    det = [detection_offset_mm(np.array(offsets), [r["felt"][k] for r in offs]) for k in (0, 1)]
    whole = [r for r in offs if float(r["press"].split()[1]).is_integer()]
    det_1mm = [
        detection_offset_mm(np.arange(len(whole), dtype=float), [r["felt"][k] for r in whole])
        for k in (0, 1)
    ]
    peaks = [abs(r["peak_error"]) for r in rows]
    rms = [r["profile_rms_mm"] for r in rows]
    return {
        "detection_mm": det,
        "detection_1mm_steps_mm": det_1mm,
        "detection_error_mm": det[0] - det[1],
        "worst_peak_error": max(peaks),
        "worst_peak_press": rows[int(np.argmax(peaks))]["press"],
        "worst_peak_error_felt": max(
            abs(r["peak_error"]) for r in rows if r["felt"][1] or r["felt"][0]
        ),
        "worst_profile_rms_mm": max(rms),
        "worst_profile_press": rows[int(np.argmax(rms))]["press"],
        "mean_profile_rms_mm": float(np.mean(rms)),
        "verdicts_agree": sum(r["felt"][0] == r["felt"][1] for r in rows),
        "presses": len(rows),
        "met": {
            "detection": bool(abs(det[0] - det[1]) <= TARGET_DETECTION_MM),
            "peak": bool(max(peaks) <= TARGET_PEAK),
            "profile": bool(max(rms) <= TARGET_RMS_MM),
        },
    }


def literature_check(sensor: SensorParams) -> dict:
    """Against the literature-materials reference of fidelity.json (its stored profiles)."""
    from fidelity import OUT as FIDELITY
    from fidelity import presses as fidelity_presses

    stored = json.loads(FIDELITY.read_text())["presses"]
    plate = PlateGeometry()
    points = fidelity_presses(plate)
    images = Layered(sensor, points).images(sensor)
    n = sensor.image_px
    r = np.abs((np.arange(n) - (n - 1) / 2) * sensor.mm_per_px)[::8]
    rows = []
    for p, image, ref in zip(points, images, stored, strict=True):
        mine = summary(image, *p["xy"], p["near"], sensor, plate.press_depth_mm)
        theirs = ref["reference"]
        a, b = np.asarray(mine["profile_mm"]), np.asarray(theirs["profile_mm"])
        rows.append(
            {
                "press": p["name"],
                "peak_mm": [mine["peak_mm"], theirs["peak_mm"]],
                "felt": [mine["felt"], theirs["felt"]],
                "profile_rms_mm": float(np.sqrt(np.mean((a - b)[r <= PROFILE_HALF_MM] ** 2))),
            }
        )
    offs = [row for row in rows if row["press"].startswith("offset")]
    det = [detection_offset_mm(OFFSETS_MM[::2], [row["felt"][k] for row in offs]) for k in (0, 1)]
    return {"rows": rows, "detection_mm": det}


def _footprint_curve(name: str) -> tuple[list[float], list[float]] | None:
    """P(felt | offset) of a calibration at 12 mm from benchmarks/footprint.py's results."""
    path = (
        ROOT
        / "benchmarks"
        / "results"
        / ("footprint.json" if name == "paper" else f"footprint_{name}.json")
    )
    if not path.exists():
        return None
    lone = json.loads(path.read_text())["depths"]["12"]["lone"]["footprint"]
    return lone["offsets_mm"], [f / n for f, n in zip(lone["felt"], lone["presses"], strict=True)]


def figure(results: dict, path: Path) -> None:
    """Peak against offset for both calibrations and the reference; P(felt | offset) beside."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), layout="constrained")
    FigureCanvasAgg(fig)
    peaks, felt = fig.subplots(1, 2)
    cals = results["calibrations"]
    offs = [r for r in cals["paper"]["rows"] if r["press"].startswith("offset")]
    offs = [r for r in offs if r["depth_mm"] == 12.0]
    d = np.array([float(r["press"].split()[1]) for r in offs])
    curves = {f"layered, {name}": (d, cal["rows"], 0) for name, cal in cals.items()}
    curves["reference press, testbed constants"] = (d, cals["paper"]["rows"], 1)
    for k, (label, (x, rows, side)) in enumerate(curves.items()):
        rows = [r for r in rows if r["press"].startswith("offset") and r["depth_mm"] == 12.0]
        y = np.array([r["peak_mm"][side] for r in rows])
        on = np.array([r["felt"][side] for r in rows])
        peaks.plot(x, y, color=f"C{k}", label=label)
        peaks.scatter(x[on], y[on], marker="s", s=18, color=f"C{k}")
    lit = [r for r in cals["paper"]["literature"]["rows"] if r["press"].startswith("offset")]
    x = np.array([float(r["press"].split()[1]) for r in lit])
    y = np.array([r["peak_mm"][1] for r in lit])
    on = np.array([r["felt"][1] for r in lit])
    peaks.plot(x, y, color="C3", ls="--", label="reference press, literature materials")
    peaks.scatter(x[on], y[on], marker="s", s=18, color="C3")
    peaks.axhline(1.55, color="0.5", lw=0.6, ls=":", label="eps 1.55 mm")
    peaks.set(xlabel="bead offset from the axis, mm", ylabel="peak deformation, mm (squares: felt)")
    peaks.set_title("Noise-free presses, 12 mm", fontsize=9)
    peaks.legend(fontsize=7)
    for k, name in enumerate(cals):
        curve = _footprint_curve(name)
        if curve is not None:
            felt.plot(*curve, color=f"C{k}", label=f"layered, {name} (noise, 96 presses each)")
    for k, (label, rows) in enumerate(
        (("reference press, testbed constants", cals["paper"]["rows"]),), start=len(cals)
    ):
        rows = [r for r in rows if r["press"].startswith("offset") and r["depth_mm"] == 12.0]
        felt.step(d, [float(r["felt"][1]) for r in rows], where="mid", color=f"C{k}", label=label)
    felt.step(x, on.astype(float), where="mid", color="C3", ls="--", label="reference, literature")
    felt.axhline(0.95, color="0.5", lw=0.6, ls=":")
    felt.set(xlabel="bead offset from the axis, mm", ylabel="P(felt)", ylim=(-0.03, 1.03))
    felt.set_title("Detection: measured footprints and the reference's (noise-free)", fontsize=9)
    felt.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _pct(value: float) -> str:
    return f"{100 * value:+.1f} %"


def markdown(results: dict) -> list[str]:
    """The section's tables: both calibrations against the reference, the fits, the depths."""
    cals = results["calibrations"]
    names = list(cals)
    shown = (
        "offset 0 mm",
        "offset 4 mm",
        "offset 6 mm",
        "offset 7 mm",
        "offset 8 mm",
        "offset 9 mm",
        "offset 10 mm",
        "between two",
        "between four",
        "bare foam",
    )
    head = "| press (12 mm) | peak, mm: reference press / " + " / ".join(names)
    head += " | profile RMS, mm: " + " / ".join(names) + " | felt: reference / "
    head += " / ".join(names) + " |"
    lines = [head, "|---|---|---|---|"]
    by_name = {
        n: {r["press"]: r for r in c["rows"] if r["depth_mm"] == 12.0} for n, c in cals.items()
    }
    for press in shown:
        rows = [by_name[n][press] for n in names]
        peaks = " / ".join(f"{r['peak_mm'][0]:.2f}" for r in rows)
        rms = " / ".join(f"{r['profile_rms_mm']:.2f}" for r in rows)
        felt = " / ".join("yes" if r["felt"][0] else "no" for r in rows)
        ref = rows[0]
        lines.append(
            f"| {press} | {ref['peak_mm'][1]:.2f} / {peaks} | {rms} | "
            f"{'yes' if ref['felt'][1] else 'no'} / {felt} |"
        )
    lines += ["", "| against the targets | " + " | ".join(names) + " |", "|---|---|---|"]
    t = {n: cals[n]["targets"] for n in names}
    lines += [
        "| detection distance (0.5 mm steps; reference 8 mm), mm | "
        + " | ".join(
            f"{t[n]['detection_mm'][0]:g} ({t[n]['detection_error_mm']:+g})" for n in names
        )
        + " |",
        "| worst peak error (target 15 %) | "
        + " | ".join(
            f"{_pct(t[n]['worst_peak_error'])} ({t[n]['worst_peak_press']})" for n in names
        )
        + " |",
        "| worst profile RMS (target 0.3 mm), mm | "
        + " | ".join(
            f"{t[n]['worst_profile_rms_mm']:.2f} ({t[n]['worst_profile_press']})" for n in names
        )
        + " |",
        "| mean profile RMS, mm | "
        + " | ".join(f"{t[n]['mean_profile_rms_mm']:.2f}" for n in names)
        + " |",
        "| felt/not felt as the reference | "
        + " | ".join(f"{t[n]['verdicts_agree']}/{t[n]['presses']}" for n in names)
        + " |",
        "| targets met (detection, peak, profile) | "
        + " | ".join(", ".join("yes" if v else "no" for v in t[n]["met"].values()) for n in names)
        + " |",
    ]
    lines += [
        "",
        "| constants freed (from the paper calibration) | fitted values | detection, "
        "mm | worst peak | worst RMS, mm |",
        "|---|---|---|---|---|",
    ]
    for entry in results["fits"]:
        tt = entry["targets"]
        start = (
            ""
            if entry["start"] == {n: getattr(SensorParams(), n) for n in entry["free"]}
            else (" (another start)")
        )
        values = ", ".join(f"{n} {v:.3g}" for n, v in entry["values"].items())
        lines.append(
            f"| {', '.join(entry['free'])}{start} | {values} | {tt['detection_mm'][0]:g} | "
            f"{_pct(tt['worst_peak_error'])} | {tt['worst_profile_rms_mm']:.2f} |"
        )
    lines += [
        "",
        "Not fitted, other press depths (peak, mm: reference press / "
        + " / ".join(names)
        + "; felt the same as the reference):",
        "",
        "| depth, mm | on the axis | 4 mm off | 8 mm off | bare foam |",
        "|---|---|---|---|---|",
    ]
    for depth in DEPTHS_MM:
        cells = []
        for press in ("offset 0 mm", "offset 4 mm", "offset 8 mm", "bare foam"):
            rows = [
                next(r for r in cals[n]["rows"] if r["press"] == press and r["depth_mm"] == depth)
                for n in names
            ]
            same = "/".join("=" if r["felt"][0] == r["felt"][1] else "x" for r in rows)
            cells.append(
                f"{rows[0]['peak_mm'][1]:.2f} / "
                + " / ".join(f"{r['peak_mm'][0]:.2f}" for r in rows)
                + f" ({same})"
            )
        lines.append(f"| {depth:g} | " + " | ".join(cells) + " |")
    lit = {n: cals[n]["literature"]["detection_mm"] for n in names}
    lines += [
        "",
        "Against the literature-materials reference (fidelity.json, 1 mm steps): detection "
        + ", ".join(f"{n} {lit[n][0]:g} mm" for n in names)
        + f" against {lit[names[0]][1]:g} mm (felt at every offset measured).",
    ]
    return lines


def publish_results(results: dict, markdown_path: Path) -> None:
    """The figure, and the generated tables in ``markdown_path``."""
    figure(results, FIGURE)
    lines = [
        f"Written by `benchmarks/recalibrate.py` at commit `{commit()}`; figure "
        f"`benchmarks/figures/{FIGURE.name}`.",
        "",
        *markdown(results),
        "",
        f"![fidelity_calibrations](benchmarks/figures/{FIGURE.name})",
    ]
    write_generated(markdown_path, "\n".join(lines), "benchmarks/recalibrate.py")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pitch", type=float, default=0.44, help="reference grid pitch, mm")
    parser.add_argument("--resolve", action="store_true", help="solve the reference again")
    parser.add_argument("--reference-only", action="store_true", help="only fill the cache")
    parser.add_argument("--replot", action="store_true", help="figure and tables from --out")
    parser.add_argument("--markdown", type=Path, default=ROOT / "BENCHMARKS.md")
    args = parser.parse_args()
    if args.replot:
        publish_results(json.loads(OUT.read_text()), args.markdown)
        return
    if args.resolve or not CACHE.exists():
        CACHE.write_text(json.dumps(solve_reference(args.pitch)) + "\n")
    cache = json.loads(CACHE.read_text())
    if args.reference_only:
        return
    started = time.perf_counter()
    plate = PlateGeometry()
    paper = replace(SensorParams(calibration="paper"), noise_mm=0.0)
    reference = reference_images(cache, paper)
    points = all_presses(plate)
    fitted_n = len(fit_presses(plate))
    layered = Layered(paper, points)
    to_fit = Layered(paper, points[:fitted_n])
    results: dict = {"reference": {k: v for k, v in cache.items() if k != "deformation_mm"}}
    # The calibration's free constants, then the foam's freed one after the other on top.
    freed = (*FREE_CONSTANTS, *EXTRA_CONSTANTS)
    fits = [fit(to_fit, reference[:fitted_n], freed[:k], paper) for k in range(1, len(freed) + 1)]
    # The calibration's fit again from other starts: is its minimum the only one?
    for factor in (0.5, 2.0):
        start = with_constants(paper, {n: getattr(paper, n) * factor for n in FREE_CONSTANTS})
        fits.append(fit(to_fit, reference[:fitted_n], FREE_CONSTANTS, start))
    results["fits"] = fits
    for entry in fits:
        sensor = with_constants(paper, entry["values"])
        entry["targets"] = targets(compare(points, layered.images(sensor), reference, sensor))
    results["calibrations"] = {}
    for name, calibrated in CALIBRATIONS.items():
        sensor = replace(SensorParams(calibration=name), noise_mm=0.0)
        rows = compare(points, layered.images(sensor), reference, sensor)
        results["calibrations"][name] = {
            "constants": calibrated.constants(),
            "rows": rows,
            "targets": targets(rows),
            "literature": literature_check(sensor),
        }
    results["elapsed_s"] = time.perf_counter() - started
    OUT.write_text(json.dumps(results, indent=1, default=float) + "\n")
    publish_results(results, args.markdown)
    for entry in fits:
        t = entry["targets"]
        print(
            f"free {','.join(entry['free'])}: det {t['detection_mm']}, peak "
            f"{t['worst_peak_error']:.1%}, rms {t['worst_profile_rms_mm']:.2f}; "
            + ", ".join(f"{n} {v:.4g}" for n, v in entry["values"].items())
        )
    for name, entry in results["calibrations"].items():
        t = entry["targets"]
        print(f"{name}: {json.dumps(t)}")
        print(f"  literature detection {entry['literature']['detection_mm']}")


if __name__ == "__main__":
    main()
