"""``palpate rig check | setup | calibrate | raster``: the rig's tools beside its episodes.

``check`` reads the board, ``setup`` writes the ``$`` settings the calibration needs, ``calibrate``
measures the sensor's pose from one bead, ``raster`` records the presses a replay answers from.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from palpate.cli.options import Progress, configuration_path
from palpate.explore.errors import ConfigurationError
from palpate.explore.rig import GroundTruthSource, SensorFootprint

if TYPE_CHECKING:
    from palpate.explore.method.footprint import Footprint
    from palpate.explore.offline.sensor_calibration import SensorFit
    from palpate.hardware.calibration import Calibration
    from palpate.hardware.rig import CncRig

__all__ = ["add_connection_options", "add_rig_tools", "confirm", "live_rig", "note_session"]


def add_connection_options(parser: argparse.ArgumentParser, *, required: bool) -> None:
    """The options every command that drives the machine shares."""
    parser.add_argument(
        "--port",
        metavar="URL",
        required=required,
        help="GRBL's port: /dev/ttyUSB0, socket://HOST:PORT, spy://DEVICE, fake://?speed=0",
    )
    parser.add_argument(
        "--camera",
        metavar="SOURCE",
        required=required,
        help="sensor camera: 0 or /dev/videoN (OpenCV), dir:PATH, ros:TOPIC, or synthetic",
    )
    parser.add_argument(
        "--config", metavar="FILE", help="rig calibration file (default: bundled rig/default.toml)"
    )
    parser.add_argument(
        "--home", action="store_true", help="home first (after power-up or a lost position)"
    )
    parser.add_argument(
        "--trust-position",
        metavar="REASON",
        help="without --home, move on GRBL's present position, for the reason given (recorded "
        "with the run; e.g. 'homed with the pendant before this run')",
    )
    parser.add_argument("--wire-log", metavar="FILE", help="log every line to and from GRBL")
    parser.add_argument(
        "--beyond-travel",
        action="store_true",
        help="with GRBL's soft limits off, allow an envelope past $130-$132 (the machine "
        "really reaches further than its settings say)",
    )


def add_rig_tools(actions: argparse._SubParsersAction) -> None:
    """Add ``check``, ``setup``, ``calibrate`` and ``raster`` under ``rig``."""
    check = actions.add_parser(
        "check",
        help="connect; report firmware, settings, state and position (nothing moves)",
        description="Connect to GRBL and print its firmware, settings, state and position; "
        "with --config also the position in the workspace and whether it is in the envelope.",
    )
    check.add_argument("--port", metavar="URL", required=True, help="GRBL's port")
    check.add_argument("--config", metavar="FILE", help="rig calibration file")
    check.set_defaults(handler=_check)

    setup = actions.add_parser(
        "setup",
        help="show the $ settings the calibration needs and write them after a confirmation",
        description="Read GRBL's $ settings, show where they differ from what the calibration "
        "needs (homing, soft limits, travel covering the envelope, rates no slower than the "
        "feeds) and write them once you confirm. Nothing moves.",
    )
    setup.add_argument("--port", metavar="URL", required=True, help="GRBL's port")
    setup.add_argument("--config", metavar="FILE", help="rig calibration file")
    setup.add_argument("--yes", action="store_true", help="write without asking")
    setup.set_defaults(handler=_setup)

    calibrate = actions.add_parser(
        "calibrate",
        help="measure the sensor's offset, scale and rotation from presses around one bead",
        description="With one bead in a known hole (under the foam), press a pattern around it "
        "twice, find its bump in every frame and fit the sensor's offset from the spindle axis, "
        "its scale and its rotation; show the fit with its residuals and 95 % intervals and "
        "write it into the calibration file (as a diff you accept, or a new file with --out).",
    )
    add_connection_options(calibrate, required=True)
    calibrate.add_argument(
        "--hole", required=True, metavar="ROW,COL", help="the hole the bead is in (e.g. 4,15)"
    )
    calibrate.add_argument("--side", type=int, default=7, help="pattern side, presses (7)")
    calibrate.add_argument("--step", type=float, default=1.5, help="pattern step, mm (1.5)")
    calibrate.add_argument(
        "--max-rms", type=float, default=0.6, metavar="MM", help="refuse a worse fit (0.6 mm)"
    )
    calibrate.add_argument("--out", metavar="FILE", help="write a new calibration file")
    calibrate.add_argument("--yes", action="store_true", help="apply the diff without asking")
    calibrate.set_defaults(handler=_calibrate)

    raster = actions.add_parser(
        "raster",
        help="record a dense raster of presses, for palpate rig --replay (resumable)",
        description="Press the plate on a regular raster and record every touch with its "
        "depth image in a run directory; `palpate rig --replay DIR` then answers presses from "
        "it. A stopped recording continues with --resume DIR.",
    )
    add_connection_options(raster, required=False)
    raster.add_argument("--step", type=float, default=5.0, metavar="MM", help="spacing (5 mm)")
    raster.add_argument("--margin", type=float, default=0.0, metavar="MM", help="inset (0)")
    raster.add_argument("--area", metavar="X0,X1,Y0,Y1", help="part of the workspace, mm")
    raster.add_argument("--plate", metavar="NAME|FILE", help="the plate file of the beads placed")
    raster.add_argument("--out", metavar="DIR", help="run directory (default runs/raster-TIME)")
    raster.add_argument("--resume", metavar="DIR", help="continue the raster recorded in DIR")
    raster.set_defaults(handler=_raster)


@contextlib.contextmanager
def live_rig(args: argparse.Namespace, truth: GroundTruthSource | None) -> Iterator[CncRig]:
    """The live rig the connection options describe, closed (and retracted) on exit."""
    from palpate.hardware.session import open_rig
    from palpate.sim.geometry import PlateGeometry

    calibration = _calibration(args)
    wire_log = (
        open(args.wire_log, "a", encoding="utf-8", errors="backslashreplace")  # noqa: SIM115
        if args.wire_log
        else None
    )
    try:
        with open_rig(
            args.port,
            args.camera,
            calibration,
            truth=truth,
            region=PlateGeometry().object_region(),  # the rig holds the paper's plate
            home=args.home,
            trust_position=args.trust_position,
            wire_log=wire_log,
            beyond_travel=args.beyond_travel,
        ) as rig:
            yield rig
    finally:
        if wire_log is not None:
            wire_log.close()


def note_session(run_dir: Path, rig: CncRig, *, resumed: bool) -> None:
    """Record why a resumed session trusted the machine position, in ``rig_sessions.json``.

    The first session's reason is in ``run.json`` (``rig.position_trust``); every resume is a
    new process that stated its own (``--home`` or ``--trust-position``), appended here.
    """
    from palpate.explore.runs.journal import RunDirectory

    if not resumed:
        return
    run = RunDirectory(run_dir)
    path = run.path / "rig_sessions.json"
    sessions = run.read_json("rig_sessions") if path.exists() else []
    sessions.append(
        {
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "presses_recorded": run.readable_touches(),
            "position_trust": rig.position_trust,
        }
    )
    run.write_json("rig_sessions", sessions)


def _calibration(args: argparse.Namespace) -> Calibration:
    from palpate.hardware.calibration import default_calibration_path, load_calibration

    return load_calibration(args.config or default_calibration_path())


def confirm(question: str, yes: bool) -> bool:
    """Ask ``question`` on the terminal (stdin); ``--yes`` answers for the user."""
    if yes:
        return True
    print(f"{question} [y/N] ", end="", flush=True)
    answer = sys.stdin.readline().strip().lower()
    return answer in ("y", "yes")


# ---------------------------------------------------------------------- check and setup


def _check(args: argparse.Namespace) -> int:
    from palpate.hardware.check import check_report
    from palpate.hardware.grbl.controller import GrblController

    calibration = _calibration(args) if args.config else None
    with GrblController(args.port) as grbl:
        print("\n".join(check_report(grbl, args.port, calibration)))
    return 0


def _setup(args: argparse.Namespace) -> int:
    from palpate.hardware.grbl.controller import GrblController
    from palpate.hardware.grbl.setup import required_changes, write_changes

    calibration = _calibration(args)
    with GrblController(args.port) as grbl:
        assert grbl.info is not None
        changes = required_changes(calibration, grbl.info.settings, grbl.info.build.options)
        if not changes:
            print(f"GRBL on {args.port} has every $ setting {calibration.source} needs")
            return 0
        print(f"GRBL settings {calibration.source} needs, on {args.port}:")
        for change in changes:
            now = "-" if change.current is None else f"{change.current:g}"
            value = f"{change.required:g}"
            print(f"  ${change.number:<4} {now:>8} -> {value:<8} {change.name}: {change.why}")
        if not confirm(f"write these {len(changes)} settings to GRBL?", args.yes):
            print("nothing written")
            return 0
        after = write_changes(grbl, changes)
        written = [f"${c.number}={after.get(c.number, c.required):g}" for c in changes]
        print(f"written: {', '.join(written)}")
    return 0


# ---------------------------------------------------------------------- calibrate


def _hole(text: str) -> tuple[int, int]:
    try:
        row, col = (int(v) for v in text.split(","))
    except ValueError:
        raise ConfigurationError(f"--hole takes ROW,COL (e.g. 4,15), got {text!r}") from None
    return row, col


def _calibrate(args: argparse.Namespace) -> int:
    from palpate.explore.offline.sensor_calibration import FitLimits, calibrate_sensor
    from palpate.sim.plate import BeadConfiguration

    row, col = _hole(args.hole)
    bead = BeadConfiguration.from_holes([(row, col)])
    ((bx, by),) = bead.centres_mm()
    if args.out and Path(args.out).exists():
        raise ConfigurationError(f"{args.out} exists; give a new file or leave --out out")
    limits = FitLimits(max_rms_mm=args.max_rms)
    progress = Progress(2 * args.side**2, "calibrate")
    try:
        with live_rig(args, bead) as rig:
            print(
                f"pressing 2 x {args.side}x{args.side} points around hole ({row}, {col}) "
                f"at ({bx:g}, {by:g}) mm"
            )
            fit = calibrate_sensor(
                rig,
                (float(bx), float(by)),
                side=args.side,
                step_mm=args.step,
                limits=limits,
                on_press=lambda done, total: progress.bar.update(1),
            )
            calibration = rig.calibration
    finally:
        progress.close()
    print("\n".join(fit_report(fit)))
    return _write_fit(args, calibration, fit)


def fit_report(fit: SensorFit) -> list[str]:
    """The fit as ``rig calibrate`` prints it: each parameter with its 95 % half-width."""
    ci = fit.ci95
    used = len(fit.sightings)
    return [
        f"sensor pose from {used} sightings of the bead ({fit.dropped} farther than the fit "
        f"reach left out); residuals rms {fit.rms_mm:.3f} mm, max {fit.max_residual_mm:.3f} mm",
        f"  offset x   {fit.offset_x_mm:+8.3f} mm      +/- {ci['offset_x_mm']:.3f} (95 %)",
        f"  offset y   {fit.offset_y_mm:+8.3f} mm      +/- {ci['offset_y_mm']:.3f}",
        f"  scale      {fit.mm_per_px:8.5f} mm/px  +/- {ci['mm_per_px']:.5f} "
        f"({100 * fit.scale_change:+.1f} % on {fit.nominal_mm_per_px:g})",
        f"  rotation   {fit.rotation_deg:+8.2f} deg     +/- {ci['rotation_deg']:.2f}",
        *([] if fit.footprint is None else footprint_report(fit.footprint)),
    ]


def footprint_report(footprint: Footprint) -> list[str]:
    """The detection curve ``rig calibrate`` measured: felt / pressed by offset from the axis."""
    cells = [
        f"{d:4.1f} mm {f:3d}/{n:<3d}"
        for d, f, n in zip(footprint.offsets_mm, footprint.felt, footprint.presses, strict=True)
    ]
    rows = ["  " + "   ".join(cells[k : k + 4]) for k in range(0, len(cells), 4)]
    reach = footprint.offsets_mm[-1]
    clear = footprint.clear_radius_mm(0.05)
    clear_text = (
        f">= {clear:.1f} mm (felt at every offset out to the pattern's {reach:.1f} mm)"
        if clear >= reach
        else f"{clear:.1f} mm, P(felt) = 0.5 {_half(footprint)}"
    )
    return [
        f"detection by the bead's offset from the sensor axis, press depth "
        f"{footprint.press_depth_mm:g} mm (felt/pressed):",
        *rows,
        f"  clear radius at 95 % detection {clear_text} ({sum(footprint.presses)} presses)",
    ]


def _half(footprint: Footprint) -> str:
    if min(footprint.p_felt) >= 0.5:
        return f"beyond the pattern's {footprint.offsets_mm[-1]:.1f} mm"
    return f"at {footprint.radius_at(0.5):.1f} mm"


def _write_fit(args: argparse.Namespace, calibration: Calibration, fit: SensorFit) -> int:
    from palpate.hardware.calibration import (
        calibration_diff,
        default_calibration_path,
        edit_calibration,
        sensor_changes,
        with_footprint,
    )

    source = Path(calibration.source or default_calibration_path())
    text = source.read_text(encoding="utf-8")
    changes = sensor_changes(
        calibration, (fit.offset_x_mm, fit.offset_y_mm), fit.mm_per_px, fit.rotation_deg
    )
    target = Path(args.out) if args.out else source
    new = edit_calibration(text, changes, target)
    if fit.footprint is not None:  # the policies read P(felt | d) from it (`Rig.footprint`)
        curve = fit.footprint
        measured = SensorFootprint(
            curve.offsets_mm, curve.felt, curve.presses, curve.press_depth_mm, "rig calibrate"
        )
        when = f"{time.strftime('%Y-%m-%d')}, {sum(curve.presses)} presses around one bead"
        new = with_footprint(new, measured, when, target)
    if args.out:
        target.write_text(new, encoding="utf-8")
        print(f"wrote {target}")
        return 0
    print(calibration_diff(text, new, source), end="")
    if not confirm(f"apply these changes to {source}?", args.yes):
        print("nothing written")
        return 0
    source.write_text(new, encoding="utf-8")
    print(f"wrote {source}")
    return 0


# ---------------------------------------------------------------------- raster


def _area(text: str | None):
    from palpate.explore.rig import Workspace

    if text is None:
        return None
    try:
        x0, x1, y0, y1 = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigurationError(f"--area takes X0,X1,Y0,Y1 in mm, got {text!r}") from None
    return Workspace(x0, x1, y0, y1)


def _raster(args: argparse.Namespace) -> int:
    from palpate.explore.offline.raster import record_raster

    if not args.port or not args.camera:
        raise ConfigurationError("palpate rig raster needs --port URL and --camera SOURCE")
    run_dir = Path(args.resume or args.out or f"runs/raster-{time.strftime('%Y%m%d-%H%M%S')}")
    truth = plate = None
    if args.plate:
        from palpate.sim.plate import BeadConfiguration

        truth = BeadConfiguration.read(configuration_path(args.plate))
        plate = truth.to_text()
    progress = Progress(0, "raster")

    def on_press(done: int, total: int) -> None:
        progress.bar.total = total
        progress.bar.n = done
        progress.bar.refresh()

    try:
        with live_rig(args, truth) as rig:
            note_session(run_dir, rig, resumed=bool(args.resume))
            result = record_raster(
                rig,
                run_dir,
                step_mm=args.step,
                margin_mm=args.margin,
                area=_area(args.area),
                resume=bool(args.resume),
                plate=plate,
                on_press=on_press,
            )
    finally:
        progress.close()
    resumed = f" ({result.resumed_from} were recorded before)" if result.resumed_from else ""
    print(f"raster: {result.presses} presses at {args.step:g} mm -> {run_dir}{resumed}")
    print(f"replay it with: palpate rig --replay {run_dir}")
    return 0
