"""`CncRig`: the live GRBL rig behind the `explore.Rig` contract.

Presses go through the safety envelope; on Ctrl-C or any error the machine is stopped safely.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from palpate.explore.errors import ConfigurationError, PalpateError, RigError
from palpate.explore.rig import (
    Grid,
    GroundTruth,
    GroundTruthSource,
    ObjectRegion,
    Resumption,
    RigBase,
    SensorFootprint,
    Touch,
)
from palpate.hardware.calibration import Calibration
from palpate.hardware.camera import DirectoryFrameSource, Frame, FrameSource
from palpate.hardware.codes import POSITION_LOSING_ALARMS, alarm_meaning
from palpate.hardware.depth import DepthModel, ReplayDepthModel, compute_depth, describe_model
from palpate.hardware.envelope import MachineTravel, MotionGuard
from palpate.hardware.errors import (
    REHOME_ADVICE,
    BoardReset,
    GrblAlarm,
    GrblStateError,
    GrblTimeout,
    PositionLost,
    PositionUntrusted,
)
from palpate.hardware.frames import Point
from palpate.hardware.grbl.controller import GrblController
from palpate.hardware.interrupts import deferred_interrupts
from palpate.hardware.motion import Profile, axis_limited
from palpate.hardware.preflight import (
    axis_limits,
    check_homing,
    check_startup_lines,
    check_travel,
)

__all__ = ["CncRig", "Move", "workspace_position"]

log = logging.getLogger(__name__)

_PARSER_MODES = "G21 G90 G94"  # millimetres, absolute, feed per minute


@dataclass(frozen=True)
class Move:
    """One checked straight move.

    Attributes:
        label: What the move is for (rise, travel, lower, press, retract).
        start: Where it starts, workspace mm.
        target: Where it ends, workspace mm.
        machine: The machine coordinates sent to GRBL, mm.
        feed_mm_s: Feed, mm/s.
    """

    label: str
    start: Point
    target: Point
    machine: Point
    feed_mm_s: float

    @property
    def duration_s(self) -> float:
        """Time the move takes at its feed (without acceleration), s."""
        return math.dist(self.start, self.target) / self.feed_mm_s


def workspace_position(controller: GrblController, calibration: Calibration) -> Point:
    """The dome tip's workspace position (mm) from a fresh status report."""
    status = controller.status()
    if status.mpos is None:
        raise RigError("GRBL's status report has no machine position")
    return calibration.machine.to_workspace(status.mpos)


class CncRig(RigBase):
    """The CNC rig: a GRBL machine, a sensor camera and a depth model.

    A press travels at safe z, descends to the press depth at the press feed, syncs, dwells,
    captures and retracts; every target passes the `MotionGuard` before it is sent. On Ctrl-C
    or any error the machine is stopped (feed hold, then soft reset) and retracted if its
    position is still known; otherwise the rig refuses to move until the machine is homed.

    Its `workspace` is the calibrated press area. With ``truth`` (e.g. the plate file of the
    beads that were placed) ``ground_truth(grid)`` rasters it; without, it knows none.

    Args:
        controller: A connected GRBL controller.
        camera: The sensor's frame source.
        depth_model: ``(frame, reference_frame) -> depth mm``.
        calibration: The rig calibration.
        truth: Where the objects really are, for metrics.
        region: Where objects can be (the plate's hole field), for the method's candidates.
        home: Run the homing cycle first (required when GRBL is in Alarm after power-up or a
            position-losing alarm).
        trust_position: Without ``home``, why GRBL's position is right (e.g. "homed with the
            pendant at 09:10"), recorded in `describe`. GRBL reports Idle with a position
            counted from wherever it powered up when homing was switched on while it ran or
            its lock was cleared with ``$X``, so the rig moves only after homing or with a
            stated reason.
        owns_controller: Close the controller in `close`.
        beyond_travel: With GRBL's soft limits off, allow an envelope that reaches past its
            ``$130-$132`` travel (the machine really reaches further than its settings say).
        clock: Monotonic clock, s.
        sleep: Sleeps for the dwell, s.
    """

    def __init__(
        self,
        controller: GrblController,
        camera: FrameSource,
        depth_model: DepthModel,
        calibration: Calibration,
        *,
        truth: GroundTruthSource | None = None,
        region: ObjectRegion | None = None,
        home: bool = False,
        trust_position: str | None = None,
        owns_controller: bool = False,
        beyond_travel: bool = False,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self._grbl = controller
        self.camera = camera
        self.depth_model = depth_model
        self.calibration = calibration
        self.workspace = calibration.workspace
        self._owns_controller = owns_controller
        self._clock, self._sleep = clock, sleep
        self._closed = False
        self._lost: str | None = None
        self._position: Point | None = None
        self._presses = 0
        self._homed = home
        self._trusted_because = _trust_reason(trust_position)
        self._truth, self._region = truth, region
        # GRBL's alarm count when the position was last verified, and its count of resets it
        # did by itself when the rig took the machine over (any later one loses the position).
        self._alarms_seen = self._resets_seen = 0
        info = controller.info
        if info is None:
            raise RigError("the GRBL controller is not connected")
        check_homing(info.settings)
        self._max_rates, self._accels = axis_limits(info.settings)
        travel = MachineTravel.from_settings(info.settings, info.build.options)
        self._guard = MotionGuard(
            calibration.envelope, calibration.machine, calibration.press.safe_z_mm, travel
        )
        check_travel(calibration, travel, beyond_travel)
        controller.guard = self._guard.machine_problem
        self._prepare(home)
        try:
            reference = self.camera.capture(
                after_s=self._clock(), timeout_s=self.calibration.camera.capture_timeout_s
            )
        except GrblAlarm as error:  # a camera that reads the position (synthetic) met an alarm
            with deferred_interrupts():
                self._halt(homing=False)
            if not error.position_lost:
                raise
            self._lost = str(error)
            raise PositionLost(str(error)) from error
        self._use_reference(reference.image)

    # ------------------------------------------------------------------ setup

    def _prepare(self, home: bool) -> None:
        self._alarms_seen = self._grbl.alarm_count
        self._resets_seen = self._grbl.unexpected_resets
        status = self._grbl.status()
        if status.state == "Alarm" and not home:
            raise PositionLost("GRBL is in Alarm (after power-up or a position-losing alarm)")
        if status.state not in ("Idle", "Alarm"):
            raise GrblStateError(f"GRBL is {status.name}; stop the machine before starting palpate")
        if not home and self._trusted_because is None:
            raise PositionUntrusted(self._untrusted_reason())
        check_startup_lines(self._grbl)
        homing = home
        try:
            if home:
                log.info("homing the machine")
                self._grbl.home(self.calibration.timeouts.homing_s)
                homing = False
            self._grbl.command(_PARSER_MODES)
            self._position = workspace_position(self._grbl, self.calibration)
            self._rise_to_safe_z()
        except BaseException as error:
            # Ctrl-C, a timeout or an error while homing or rising: nothing may keep moving.
            with deferred_interrupts():
                self._halt(homing=homing)
            if isinstance(error, GrblAlarm) and error.position_lost:
                # A failed homing cycle (ALARM:6-9) or a limit hit on the way up.
                self._lost = str(error)
                raise PositionLost(str(error)) from error
            raise
        self._check_board()
        self._verified()

    def _untrusted_reason(self) -> str:
        """Why an Idle GRBL's position means nothing yet (its build may have no homing lock)."""
        info = self._grbl.info
        if info is not None and "L" in info.build.options:
            why = "this GRBL build has no power-up homing lock ('L' in $I)"
        else:
            why = (
                "GRBL reports Idle also when homing was switched on while it ran or $X "
                "cleared its lock"
            )
        return (
            f"palpate has no reason to trust GRBL's position ({why}; it then counts from where "
            "it powered up): home it with --home, or give --trust-position REASON if you know "
            "it is right"
        )

    def _halt(self, *, homing: bool) -> None:
        """Stop whatever the machine is doing (GRBL ignores a feed hold while homing)."""
        g, timeout = self._grbl, self.calibration.timeouts.command_s
        self._position = None
        try:
            if g.link_lost:
                return
            if not homing and g.critical_alarm is None:
                with contextlib.suppress(GrblTimeout):
                    g.hold_and_wait(timeout)
            g.soft_reset(timeout)
        except PalpateError as error:
            log.error("could not stop the machine: %s", error)

    def _verified(self) -> None:
        """Note that the position is trusted now: an alarm after this loses it."""
        self._alarms_seen = self._grbl.alarm_count

    def _check_board(self) -> None:
        """Lose the position if GRBL raised an alarm or reset since the position was verified.

        Outside the rig's own stops nothing explains either: a hard limit tripped, or the board
        was reset or power-cycled (new parser modes, startup lines run, maybe MPos from zero).
        """
        g = self._grbl
        alarm = _alarm_text(g.last_alarm) if g.alarm_count > self._alarms_seen else None
        if g.unexpected_resets > self._resets_seen:
            reason = "GRBL reset by itself" + ("" if alarm is None else f" with {alarm}")
        elif alarm is not None:
            reason = f"GRBL raised {alarm} unexpectedly"
        else:
            return
        self._lost, self._position = reason, None
        raise PositionLost(reason)

    def _use_reference(self, frame: np.ndarray) -> None:
        """Take ``frame`` as the undeformed sensor, every press's reference."""
        self._reference_frame = np.asarray(frame)
        self._reference_depth = compute_depth(
            self.depth_model,
            self._reference_frame,
            self._reference_frame,
            self.camera.mask.shape,
            self.calibration.depth.timeout_s,
        )

    def resume(self, resumption: Resumption) -> None:
        """Continue a recorded run: its reference frame, its press numbering, its recordings.

        Recorded frames (``dir:``) and replayed depth images are in press order after the
        reference frame, so they continue at the next press.
        """
        self._presses = resumption.presses
        recorded = resumption.artifacts.get("reference_frame")
        if recorded is not None:
            self._use_reference(recorded)
        if isinstance(self.camera, DirectoryFrameSource):
            self.camera.seek(resumption.presses + 1)
        if isinstance(self.depth_model, ReplayDepthModel):
            self.depth_model.seek(resumption.presses)

    def ground_truth(self, grid: Grid) -> GroundTruth | None:
        """The placed beads on ``grid`` when the rig was given them, else None."""
        return None if self._truth is None else self._truth.ground_truth(grid)

    def object_region(self) -> ObjectRegion | None:
        """Where objects can be, when the rig was told (the plate's hole field)."""
        return self._region

    def footprint(self) -> SensorFootprint | None:
        """The detection curve `rig calibrate` wrote into the calibration, if it has."""
        return self.calibration.footprint

    # ------------------------------------------------------------------ the press

    def press(self, x: float, y: float) -> Touch:
        """Press the sensor at (x, y) mm and return what it saw.

        Raises:
            WorkspaceError: (x, y) is outside the press area; nothing moved.
            EnvelopeError: A move of the press would leave the envelope; nothing moved.
            PositionLost: The machine position is no longer trusted; home it and resume.
            RigError: Anything else that went wrong (the machine was stopped and retracted).
        """
        self._check_usable()
        self.workspace.check(x, y)
        self._check_board()
        approach, descent, retract = self._plan(float(x), float(y))
        alarms, resets = self._grbl.alarm_count, self._grbl.unexpected_resets
        timings: dict[str, float] = {}
        start = self._clock()
        try:
            at_depth, machine_at_depth = self._descend([*approach, descent], timings)
            frame = self._capture(at_depth, timings)
            self._execute([retract], timings, "retract")
        except BaseException as error:
            self._recover(error, alarms, resets)
            raise
        self._check_board()  # an alarm or reset that failed no command still loses the position
        self._verified()
        depth_start = self._clock()
        depth = compute_depth(
            self.depth_model,
            frame.image,
            self._reference_frame,
            self.camera.mask.shape,
            self.calibration.depth.timeout_s,
        )
        timings["depth_model"] = self._clock() - depth_start
        timings["total"] = self._clock() - start
        self._presses += 1
        return self._touch(x, y, depth, frame, at_depth, machine_at_depth, timings)

    def _plan(self, x: float, y: float) -> tuple[list[Move], Move, Move]:
        """Every move of the press at (x, y), checked against the envelope before any is sent."""
        press, feeds = self.calibration.press, self.calibration.feeds
        assert self._position is not None
        here = self._position
        safe, travel_z = press.safe_z_mm, max(here[2], press.safe_z_mm)
        steps: list[tuple[str, Point, float]] = []
        if here[2] < safe:
            steps.append(("rise", (here[0], here[1], safe), feeds.retract_mm_s))
        steps.append(("travel", (x, y, travel_z), feeds.travel_mm_s))
        if travel_z > safe:
            steps.append(("lower", (x, y, safe), feeds.travel_mm_s))
        steps.append(("press", (x, y, press.press_z_mm), feeds.press_mm_s))
        steps.append(("retract", (x, y, safe), feeds.retract_mm_s))
        moves, start = [], here
        for label, target, feed in steps:
            moves.append(
                Move(label, start, target, self._guard.machine_target(start, target), feed)
            )
            start = target
        return moves[:-2], moves[-2], moves[-1]

    def _descend(self, moves: list[Move], timings: dict[str, float]) -> tuple[float, Point]:
        self._execute(moves, timings, "approach")
        at_depth = self._clock()
        status = self._grbl.status()
        if status.mpos is None:
            raise RigError("GRBL's status report has no machine position")
        return at_depth, status.mpos

    def _execute(self, moves: list[Move], timings: dict[str, float], name: str) -> None:
        """Send checked moves, then wait until GRBL reports them done."""
        start = self._clock()
        for move in moves:
            if move.start == move.target:
                continue
            self._check_no_reset()
            self._position = None  # in motion: unknown until the sync says otherwise
            self._grbl.move_to(*move.machine, feed_mm_s=move.feed_mm_s)
        expected = sum(self._duration(m) for m in moves)
        timeouts = self.calibration.timeouts
        self._grbl.sync(1.5 * expected + timeouts.motion_margin_s, hold_limit_s=timeouts.hold_s)
        self._position = moves[-1].target
        timings[name] = self._clock() - start

    def _check_no_reset(self) -> None:
        """Raise `BoardReset` if GRBL reset by itself since the position was verified.

        A reset with nothing moving shows only as a banner (no alarm, no error): GRBL then has
        fresh parser modes and has run its startup lines, so no move meant for before may follow.
        """
        if self._grbl.unexpected_resets > self._resets_seen:
            raise BoardReset("GRBL reset by itself; no further move is sent")

    def _duration(self, move: Move) -> float:
        """Time ``move`` takes on this machine, s: GRBL caps its feed at $110-$112 and ramps."""
        length = math.dist(move.start, move.target)
        if length == 0:
            return 0.0
        direction = (np.asarray(move.target) - np.asarray(move.start)) / length
        rate = min(move.feed_mm_s, axis_limited(direction, self._max_rates))
        return Profile(length, 0.0, rate, axis_limited(direction, self._accels)).duration

    def _capture(self, at_depth: float, timings: dict[str, float]) -> Frame:
        dwell = self.calibration.press.dwell_s
        start = self._clock()
        if dwell > 0:
            self._sleep(dwell)
        timings["dwell"] = self._clock() - start
        start = self._clock()
        frame = self.camera.capture(
            after_s=at_depth + dwell, timeout_s=self.calibration.camera.capture_timeout_s
        )
        timings["capture"] = self._clock() - start
        return frame

    def _touch(
        self,
        x: float,
        y: float,
        depth: np.ndarray,
        frame: Frame,
        at_depth: float,
        machine: Point,
        timings: Mapping[str, float],
    ) -> Touch:
        camera = self.calibration.camera
        meta = {
            "press_index": self._presses - 1,
            "machine_mm": list(machine),
            "workspace_mm": list(self.calibration.machine.to_workspace(machine)),
            "at_depth_s": at_depth,
            "frame_timestamp_s": frame.timestamp_s,
            "frame_index": frame.index,
            "frame_source": frame.source,
            "timings_s": dict(timings),
        }
        return Touch(
            x=x,
            y=y,
            depth=depth,
            reference=self._reference_depth,
            mm_per_px=camera.mm_per_px,
            valid=self.camera.mask,
            press_depth_mm=self.calibration.press.press_depth_mm,
            rotation_deg=camera.rotation_deg,
            meta=meta,
        )

    # ------------------------------------------------------------------ failures

    def _check_usable(self) -> None:
        if self._closed:
            raise RigError("the rig is closed")
        if self._lost is not None:
            raise PositionLost(self._lost)

    def _recover(self, error: BaseException, alarms: int, resets: int) -> None:
        """Stop the machine after ``error``; raise `PositionLost` (from it) if position is lost."""
        log.info("stopping the machine after %s: %s", type(error).__name__, error)
        with deferred_interrupts():
            lost = self._stop(alarms, resets)
        if lost is None:
            return
        self._lost, self._position = lost, None
        if not isinstance(error, KeyboardInterrupt):
            raise PositionLost(lost) from error
        # An interrupt propagates as itself, so say here that the machine needs homing.
        log.error("machine position lost: %s; %s", lost, REHOME_ADVICE)

    def _stop(self, alarms: int, resets: int) -> str | None:
        """Feed hold, soft reset, and retract when the position is still known.

        Returns:
            Why the position is lost, or ``None`` when the machine is stopped and retracted.
        """
        g = self._grbl
        timeout = self.calibration.timeouts.command_s
        try:
            if g.link_lost:
                return "the link to GRBL was lost"
            if g.unexpected_resets > resets:
                # A reset byte from elsewhere (another program, line noise) mid-move: ALARM:3.
                alarm = _alarm_text(g.last_alarm) if g.alarm_count > alarms else None
                return "GRBL was reset during the press" + (f": {alarm}" if alarm else "")
            lost_alarm = (
                g.last_alarm
                if g.alarm_count > alarms and g.last_alarm in POSITION_LOSING_ALARMS
                else None
            )
            if g.critical_alarm is None and not g.resetting:
                with contextlib.suppress(GrblTimeout):
                    g.hold_and_wait(timeout)
            report = g.soft_reset(timeout)
            if report.alarm in POSITION_LOSING_ALARMS:
                lost_alarm = report.alarm
            if lost_alarm is not None:
                return f"GRBL {_alarm_text(lost_alarm)}"
            status = g.status()
            if status.state == "Alarm":
                g.unlock()  # an alarm that keeps position (ALARM:2 soft limit) may be unlocked
            g.command(_PARSER_MODES)
            self._position = workspace_position(g, self.calibration)
            self._rise_to_safe_z()
            self._verified()
            return None
        except PalpateError as cleanup_error:
            return f"the machine could not be stopped safely ({cleanup_error})"

    def _rise_to_safe_z(self) -> None:
        """Straight up to safe z at the retract feed, if below it."""
        assert self._position is not None
        x, y, z = self._position
        safe = self.calibration.press.safe_z_mm
        if z >= safe:
            return
        target = (x, y, safe)
        machine = self._guard.machine_target(self._position, target)
        self._execute(
            [Move("rise", self._position, target, machine, self.calibration.feeds.retract_mm_s)],
            {},
            "rise",
        )

    # ------------------------------------------------------------------ extras and closing

    @property
    def lost(self) -> str | None:
        """Why the machine position is no longer trusted, or ``None`` while it is."""
        return self._lost

    @property
    def position(self) -> Point | None:
        """The dome tip's last known workspace position, mm (``None`` if unknown)."""
        return self._position

    @property
    def position_trust(self) -> dict[str, Any]:
        """Why this session trusted the machine position when it started (for the run record).

        ``{"homed": True, "reason": "homed by palpate (--home)"}``, or ``homed`` False and the
        reason the operator gave.
        """
        reason = "homed by palpate (--home)" if self._homed else self._trusted_because
        return {"homed": self._homed, "reason": reason}

    @property
    def presses(self) -> int:
        """Presses completed."""
        return self._presses

    def describe(self) -> dict[str, Any]:
        """A JSON-able description for ``run.json``: port, firmware, settings, calibration."""
        info = self._grbl.info
        assert info is not None
        c = self.calibration
        identity = {  # what a resumed run must share: what the recorded presses mean
            "rig": "CncRig",
            "machine": {
                "origin_mm": list(c.machine.origin_mm),
                "axis_signs": list(c.machine.axis_signs),
            },
            "foam_surface_z_mm": c.press.foam_surface_z_mm,
            "press_depth_mm": c.press.press_depth_mm,
            "mm_per_px": c.camera.mm_per_px,
            "rotation_deg": c.camera.rotation_deg,
            "output_px": c.camera.output_px,
        }
        return {
            "rig": "CncRig",
            "identity": identity,
            "port": self._grbl.url,
            "firmware": {
                "version": info.version,
                "build": info.build.version,
                "options": info.build.options,
                "planner_blocks": info.build.planner_blocks,
                "rx_buffer_size": info.build.rx_buffer_size,
            },
            "settings": {f"${k}": v for k, v in sorted(info.settings.items())},
            "homed_at_start": self._homed,
            "position_trust": self.position_trust,
            "calibration": self.calibration.describe(),
            "camera": self.camera.describe(),
            "depth_model": describe_model(self.depth_model),
        }

    def press_timing(self) -> dict[str, Any]:
        """What a press cycle's time depends on, from the calibration and GRBL's settings.

        The feeds (mm/min), the stroke between safe z and press depth (mm), the dwell (s), the
        slower of X and Y and Z's acceleration (mm/s^2, ``$120-$122``) and maximum rate (mm/min,
        ``$110-$112``), the two moves per press the rig waits for (``G4 P0.01``, 50 ms each), and
        where the rig is now, the first press's start (its workspace x, y and height above safe
        z, mm).
        """
        c = self.calibration
        here = self._position or (0.0, 0.0, c.press.safe_z_mm)
        return {
            "travel_feed_mm_min": c.feeds.travel_mm_s * 60.0,
            "press_feed_mm_min": c.feeds.press_mm_s * 60.0,
            "retract_feed_mm_min": c.feeds.retract_mm_s * 60.0,
            "stroke_mm": c.press.safe_z_mm - c.press.press_z_mm,
            "dwell_s": c.press.dwell_s,
            "xy_accel_mm_s2": float(min(self._accels[0], self._accels[1])),
            "z_accel_mm_s2": float(self._accels[2]),
            "xy_rate_mm_min": float(min(self._max_rates[0], self._max_rates[1]) * 60.0),
            "z_rate_mm_min": float(self._max_rates[2] * 60.0),
            "syncs_per_press": 2,
            "sync_s": 0.05,
            "start_xy_mm": (float(here[0]), float(here[1])),
            "start_drop_mm": max(float(here[2]) - c.press.safe_z_mm, 0.0),
        }

    def artifacts(self) -> dict[str, np.ndarray]:
        """Arrays stored once with the run: the raw reference frame."""
        return {"reference_frame": self._reference_frame}

    def close(self) -> None:
        """Leave the sensor at safe z (when the position is known), release camera and port."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._lost is None and self._position is not None and not self._grbl.link_lost:
                self._rise_to_safe_z()
        except RigError as error:
            log.error("could not retract while closing: %s", error)
        finally:
            self.camera.close()
            if self._owns_controller:
                self._grbl.close()


def _trust_reason(reason: str | None) -> str | None:
    """The stated reason to trust the position, stripped; an empty one states nothing."""
    if reason is None:
        return None
    if not reason.strip():
        raise ConfigurationError(
            "--trust-position needs a reason (e.g. --trust-position 'homed with the pendant')"
        )
    return reason.strip()


def _alarm_text(code: int | None) -> str:
    """``ALARM:3 (Reset while in motion. ...)``: an alarm with its meaning."""
    return "an alarm" if code is None else f"ALARM:{code} ({alarm_meaning(code)})"
