"""CncRig against the emulator: the press cycle, and every way it can go wrong.

Also tests `hardware.preflight` (no test file of its own).
"""

from __future__ import annotations

import dataclasses
import json
import signal
import threading
import time
from typing import Any

import numpy as np
import pytest

from palpate.explore.errors import ConfigurationError, RigError, WorkspaceError
from palpate.explore.rig import Rig, SensorFootprint, Touch
from palpate.hardware import CncRig
from palpate.hardware.camera import Frame
from palpate.hardware.emulator.board import RIG_DEFAULT_SETTINGS, Faults
from palpate.hardware.errors import GrblAlarm, GrblTimeout, PositionLost
from palpate.hardware.motion import Move as MotionMove
from palpate.hardware.motion import Profile, axis_limited
from palpate.hardware.rig import workspace_position
from palpate.hardware.synthetic import SyntheticFrameSource, SyntheticSensor, depth_from_frames
from tests.hardware.helpers import Beads, board, connect

EMULATOR_HOMED = "the emulator starts homed (homed=1)"


def make_rig(
    calibration,
    url="fake://?speed=0&homed=1",
    *,
    truth=None,
    camera=None,
    home=False,
    trust_position=EMULATOR_HOMED,
    **controller_options,
) -> CncRig:
    beyond_travel = controller_options.pop("beyond_travel", False)
    grbl = connect(url, **controller_options)
    if camera is None:
        sensor = SyntheticSensor(mm_per_px=calibration.camera.mm_per_px)
        camera = SyntheticFrameSource(
            lambda: workspace_position(grbl, calibration), truth=truth, sensor=sensor
        )
    try:
        return CncRig(
            grbl,
            camera,
            depth_from_frames,
            calibration,
            truth=truth,
            home=home,
            trust_position=None if home else trust_position,
            owns_controller=True,
            beyond_travel=beyond_travel,
        )
    except BaseException:
        grbl.close()
        raise


def inject(rig: CncRig, offset: int, **faults: Any) -> None:
    """Arm a fault for the line ``offset`` lines from now (1 = the next line sent)."""
    fake = board(rig._grbl)
    now = len(fake.lines)
    fake.faults = Faults(**{k: now + offset if k.endswith("_at") else v for k, v in faults.items()})


def gcode_after(rig: CncRig, start: int) -> list[str]:
    return [line for line in board(rig._grbl).lines[start:] if not line.startswith("$")]


def test_press_cycle_on_the_wire(calibration):
    with make_rig(calibration, truth=Beads([(100.0, 40.0)])) as rig:
        assert isinstance(rig, Rig)
        assert rig.position == pytest.approx((349.0, 199.0, 74.0))  # homed, above safe z
        start = len(board(rig._grbl).lines)
        touch = rig.press(100.0, 40.0)
        assert gcode_after(rig, start) == [
            "G53 G1 X-250.000 Y-160.000 Z-1.000 F2400.0",  # travel level at the homed height
            "G53 G1 X-250.000 Y-160.000 Z-50.000 F2400.0",  # down to safe z
            "G53 G1 X-250.000 Y-160.000 Z-74.300 F120.0",  # the press, at the press feed
            "G4 P0.01",  # sync: at depth
            "G53 G1 X-250.000 Y-160.000 Z-50.000 F480.0",  # retract
            "G4 P0.01",
        ]
        assert isinstance(touch, Touch)
        assert (touch.x, touch.y, touch.press_depth_mm) == (100.0, 40.0, 12.0)
        assert touch.mm_per_px == calibration.camera.mm_per_px and touch.shape == (640, 640)
        assert touch.meta["machine_mm"] == [-250.0, -160.0, -74.3]
        assert touch.meta["workspace_mm"] == pytest.approx([100.0, 40.0, 0.7])
        assert touch.meta["frame_timestamp_s"] >= touch.meta["at_depth_s"]
        assert np.abs(touch.depth - touch.reference)[touch.valid].max() > 2.0  # the bead
        json.dumps(touch.meta)
        start = len(board(rig._grbl).lines)
        rig.press(150.0, 40.0)  # from safe z: travel, press, retract
        assert gcode_after(rig, start)[0] == "G53 G1 X-200.000 Y-160.000 Z-50.000 F2400.0"
        assert rig.presses == 2


def test_press_outside_the_workspace_moves_nothing(calibration):
    with make_rig(calibration) as rig:
        before = len(board(rig._grbl).lines)
        for x, y in [(-0.5, 10.0), (10.0, 91.0), (np.nan, 1.0), (1.0, np.inf)]:
            with pytest.raises(WorkspaceError):
                rig.press(x, y)
        assert len(board(rig._grbl).lines) == before


def test_alarm_in_the_middle_of_a_press_stops_and_asks_for_homing(calibration):
    with make_rig(calibration) as rig:
        rig.press(100.0, 40.0)
        inject(rig, 2, alarm_at=0, alarm_code=1)  # travel (1), press (2): halfway down
        with pytest.raises(PositionLost, match="ALARM:1") as error:
            rig.press(120.0, 40.0)
        assert "home the machine" in str(error.value) and "--resume" in str(error.value)
        assert isinstance(error.value.__cause__, GrblAlarm)
        assert rig.position is None
        sent = len(board(rig._grbl).lines)
        with pytest.raises(PositionLost):
            rig.press(130.0, 40.0)
        assert len(board(rig._grbl).lines) == sent  # nothing more is sent to the machine
        assert rig._grbl.status().state == "Alarm"


def test_soft_limit_alarm_keeps_position_unlocks_and_retracts(calibration):
    with make_rig(
        calibration, "fake://?speed=0&homed=1&set=20:0"
    ) as rig:  # soft limits off at start
        rig.press(100.0, 40.0)
        fake = board(rig._grbl)
        fake.settings[20], fake.settings[130] = 1, 200.0  # behind the rig's back
        with pytest.raises(GrblAlarm) as error:
            rig.press(0.0, 40.0)  # machine X -350 is now beyond travel
        assert error.value.code == 2 and not error.value.position_lost
        assert rig.position == pytest.approx((100.0, 40.0, 25.0))  # kept, at safe z
        assert rig._grbl.status().state == "Idle"  # unlocked after the reset
        fake.settings[130] = 400.0
        assert rig.press(0.0, 40.0).x == 0.0  # and usable again


def test_a_command_that_never_gets_an_answer(calibration):
    with make_rig(calibration, command_timeout_s=0.3) as rig:
        rig.press(100.0, 40.0)
        inject(rig, 2, stall_at=0)  # the press line is never answered
        with pytest.raises(GrblTimeout):
            rig.press(120.0, 40.0)
        # Held, reset (its stray ok discarded) and still at safe z: the position is known.
        assert rig.position == pytest.approx((120.0, 40.0, 25.0))
        assert rig._grbl.ignored_lines == 0
        assert rig.press(120.0, 40.0).x == 120.0


def test_disconnect_mid_press_loses_the_position(calibration):
    with make_rig(calibration) as rig:
        rig.press(100.0, 40.0)
        inject(rig, 2, disconnect_at=0)
        with pytest.raises(PositionLost, match="link to GRBL was lost"):
            rig.press(120.0, 40.0)
        with pytest.raises(PositionLost):
            rig.press(120.0, 40.0)


class _InterruptOnSync:
    """A wire log that raises Ctrl-C in the main thread when the press's sync is sent."""

    def __init__(self) -> None:
        self.armed = False
        self.text: list[str] = []

    def write(self, text: str) -> None:
        self.text.append(text)
        if self.armed and "> G4" in text and threading.current_thread() is threading.main_thread():
            self.armed = False
            raise KeyboardInterrupt

    def flush(self) -> None:
        pass


def test_ctrl_c_during_motion_holds_resets_and_keeps_position(calibration):
    log = _InterruptOnSync()
    with make_rig(calibration, "fake://?speed=0.05&homed=1", wire_log=log) as rig:
        log.armed = True
        with pytest.raises(KeyboardInterrupt):
            rig.press(100.0, 40.0)  # interrupted while travelling
        fake = board(rig._grbl)
        assert np.allclose(
            fake.true_position, fake.position
        )  # held before the reset: no lost steps
        assert rig.position is not None and rig.position[2] >= calibration.press.safe_z_mm
        assert rig.position[0] > 101.0  # stopped on the way, short of the press point
        assert any("> b'!'" in line for line in log.text) and any(
            "> b'\\x18'" in line for line in log.text
        )
        assert rig.press(100.0, 40.0).x == 100.0


class _InterruptingCamera:
    """Frames of nothing; raises Ctrl-C on the given capture."""

    def __init__(self, at: int) -> None:
        self.at, self.count = at, 0
        self.mask = np.ones((64, 64), bool)
        self.closed = False

    def capture(self, *, after_s: float, timeout_s: float) -> Frame:
        self.count += 1
        if self.count == self.at:
            raise KeyboardInterrupt
        return Frame(np.zeros((64, 64), np.uint8), after_s, self.count - 1, "test")

    def close(self) -> None:
        self.closed = True

    def describe(self) -> dict:
        return {"kind": "test"}


def test_ctrl_c_at_depth_retracts_the_sensor(calibration):
    camera = _InterruptingCamera(at=3)  # 1: the reference, 2: first press, 3: second press
    with make_rig(calibration, camera=camera) as rig:
        rig.press(100.0, 40.0)
        with pytest.raises(KeyboardInterrupt):
            rig.press(120.0, 40.0)
        assert board(rig._grbl).position[2] == pytest.approx(-50.0)  # back at safe z
        assert rig.position == pytest.approx((120.0, 40.0, 25.0))
    assert camera.closed


def test_power_up_alarm_needs_homing(calibration):
    with pytest.raises(PositionLost, match="Alarm"):
        make_rig(calibration, "fake://?speed=0")
    with make_rig(calibration, "fake://?speed=0", home=True) as rig:
        assert rig.describe()["homed_at_start"] is True
        assert rig.press(10.0, 10.0).x == 10.0


def test_envelope_beyond_grbl_travel_is_a_calibration_error(calibration):
    shifted = dataclasses.replace(
        calibration,
        machine=dataclasses.replace(calibration.machine, origin_mm=(-150.0, -200.0, -75.0)),
    )
    with pytest.raises(ConfigurationError, match="unreachable") as error:
        make_rig(shifted)
    assert error.value.key == "machine.origin_mm"


def test_describe_artifacts_and_ground_truth(calibration):
    truth = Beads([(100.0, 40.0)])
    with make_rig(calibration, truth=truth) as rig:
        description = rig.describe()
        json.dumps(description)
        assert description["port"].startswith("fake://")
        assert description["firmware"]["build"] == "1.1h.20190825"
        assert description["settings"]["$130"] == 400.0
        assert description["calibration"]["sha256"] == calibration.sha256
        assert description["depth_model"] == "palpate.hardware.synthetic:depth_from_frames"
        reference = rig.artifacts()["reference_frame"]
        assert np.array_equal(reference, rig.camera.reference_image)  # captured out of contact
        grid = rig.workspace.grid(5.0)
        assert rig.ground_truth(grid).beads.any()
    with make_rig(calibration) as bare:
        assert bare.ground_truth(grid) is None
        assert bare.footprint() is None  # not calibrated: the policies take their default
    curve = SensorFootprint((0.0, 5.0), (4, 1), (4, 4), calibration.press.press_depth_mm)
    with make_rig(dataclasses.replace(calibration, footprint=curve)) as measured:
        assert measured.footprint() == curve


def test_close_releases_everything_and_is_idempotent(calibration):
    rig = make_rig(calibration)
    rig.press(100.0, 40.0)
    rig.close()
    rig.close()
    assert rig._grbl.link_lost is False and rig._grbl._port is None


def _wait(predicate, timeout: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def test_a_hard_limit_alarm_between_presses_loses_the_position(calibration):
    with make_rig(calibration) as rig:
        rig.press(100.0, 40.0)
        inject(rig, 1, alarm_at=0, alarm_code=1)
        board(rig._grbl).write(b"\n")  # a limit switch trips while the rig waits between presses
        assert _wait(lambda: rig._grbl.alarm_count == 1)
        sent = len(board(rig._grbl).lines)
        with pytest.raises(PositionLost, match="ALARM:1"):
            rig.press(120.0, 40.0)
        assert len(board(rig._grbl).lines) == sent  # nothing was sent, nothing unlocked
        assert rig.position is None and rig.lost is not None
        assert board(rig._grbl).state == "Alarm"


def test_a_reset_between_presses_is_not_pressed_through(calibration):
    with make_rig(calibration, "fake://?speed=0&homed=1&set=20:0") as rig:  # no soft limits to help
        rig.press(100.0, 40.0)
        fake = board(rig._grbl)
        rig._grbl.command("$N0=G20")  # a startup line: inches after every reset
        fake.write(b"\x18")  # the reset button, behind the rig's back
        assert _wait(lambda: rig._grbl.unexpected_resets == 1)
        targets = len(fake.targets)
        with pytest.raises(PositionLost, match="reset"):
            rig.press(120.0, 40.0)
        assert len(fake.targets) == targets  # nothing moved (it would have moved in inches)
        for machine in fake.targets:
            assert calibration.envelope.contains(calibration.machine.to_workspace(tuple(machine)))


def test_homing_that_runs_out_of_time_is_stopped(calibration):
    short = dataclasses.replace(
        calibration, timeouts=dataclasses.replace(calibration.timeouts, homing_s=0.1)
    )
    with connect("fake://?speed=0.02") as grbl:  # homing from power-up takes about a second
        with pytest.raises(GrblTimeout):
            CncRig(grbl, _InterruptingCamera(at=0), depth_from_frames, short, home=True)
        assert board(grbl).state == "Alarm"  # reset: homing stopped (ALARM:6), nothing moves
        assert grbl.last_alarm == 6


def test_ctrl_c_during_homing_stops_the_machine(calibration):
    grbl = connect("fake://?speed=0.05")  # homing from power-up takes about 3 s

    def interrupt_once_homing() -> None:
        # Generous: the preflight before $H can take seconds on a loaded machine.
        if board(grbl).wait_until(lambda fake: fake.state == "Home", 30.0):
            # To the main thread itself, so that its wait for the homing to end is interrupted.
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)

    user = threading.Thread(target=interrupt_once_homing)
    # Ctrl-C raises here even when pytest inherited SIGINT ignored (a shell's background job:
    # Python then keeps SIG_IGN and no KeyboardInterrupt would come).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        user.start()
        with pytest.raises(KeyboardInterrupt):
            CncRig(grbl, _InterruptingCamera(at=0), depth_from_frames, calibration, home=True)
        assert board(grbl).state == "Alarm" and grbl.last_alarm == 6  # homing was stopped
    finally:
        user.join()
        signal.signal(signal.SIGINT, previous)
        grbl.close()


def test_a_machine_without_homing_is_refused(calibration):
    # $22=0: no power-up lock, and MPos counts from wherever the machine was at power-up.
    with pytest.raises(RigError, match=r"\$22=0"):
        make_rig(calibration, "fake://?speed=0&set=22:0&set=20:0")


def test_motion_waits_allow_for_the_machine_rate_limits(calibration):
    """GRBL caps every feed at $110-$112; a slow Z makes moves take longer than the feeds say."""
    rig = make_rig(calibration, "fake://?speed=0&homed=1&set=112:120")  # Z: 2 mm/s at most
    waits: list[float] = []
    sync = rig._grbl.sync
    rig._grbl.sync = lambda timeout_s=None, **kw: waits.append(timeout_s) or sync(timeout_s, **kw)
    try:
        rig.press(100.0, 40.0)
    finally:
        rig.close()
    settings = RIG_DEFAULT_SETTINGS | {112: 120.0}
    rates = np.array([settings[110 + a] for a in range(3)]) / 60.0
    accels = np.array([settings[120 + a] for a in range(3)])

    def duration(start, target, feed_mm_s) -> float:
        move = MotionMove(start, target, 0.0, 0.0)
        rate = min(feed_mm_s, axis_limited(move.direction, rates))
        return Profile(move.length, 0.0, rate, axis_limited(move.direction, accels)).duration

    home, over, safe, deep = (-1, -1, -1), (-250, -160, -1), (-250, -160, -50), (-250, -160, -74.3)
    approach = duration(home, over, 40) + duration(over, safe, 40) + duration(safe, deep, 2)
    assert waits[0] >= approach  # about 44 s on this machine, not the 21 s the feeds suggest
    assert waits[1] >= duration(deep, safe, 8)


def test_a_reset_at_depth_is_not_retracted_through(calibration):
    """A reset while the sensor dwells at depth (nothing moving: no ALARM:3, only the banner)."""
    dwelling = dataclasses.replace(
        calibration, press=dataclasses.replace(calibration.press, dwell_s=0.01)
    )
    rig = make_rig(dwelling, "fake://?speed=0&homed=1&set=20:0")
    fake = board(rig._grbl)

    def reset_button(_seconds: float) -> None:
        fake.write(b"\x18")
        assert _wait(lambda: rig._grbl.unexpected_resets == 1)

    try:
        rig._grbl.command("$N0=G20")  # after a reset GRBL reads inches
        rig._sleep = reset_button
        targets = len(fake.targets)
        with pytest.raises(PositionLost, match="reset"):
            rig.press(100.0, 40.0)
        assert len(fake.targets) == targets + 3  # travel, lower, press: no retract in inches
        for machine in fake.targets:
            assert calibration.envelope.contains(calibration.machine.to_workspace(tuple(machine)))
    finally:
        rig.close()


@pytest.mark.parametrize("stored", ["G53 G0 X-10", "X-5 Y-5", "G28"])
def test_startup_lines_that_move_are_refused(calibration, stored):
    """GRBL runs its startup lines after every homing and every reset, the rig's own included."""
    with connect() as grbl:
        grbl.command(f"$N1={stored}")
        targets = len(board(grbl).targets)
        with pytest.raises(RigError, match=r"startup line \$N1="):
            CncRig(grbl, _InterruptingCamera(at=0), depth_from_frames, calibration, home=True)
        assert len(board(grbl).targets) == targets  # refused before homing ran it


def test_startup_lines_that_only_set_modes_are_fine(calibration):
    with connect() as grbl:
        grbl.command("$N0=G20 G91 G0")
        grbl.command("$N1=G92 X0")
        with CncRig(
            grbl, _InterruptingCamera(at=0), depth_from_frames, calibration, home=True
        ) as rig:
            rig.press(100.0, 40.0)  # in mm and absolute although the startup lines set G20 G91
            assert rig.position == pytest.approx((100.0, 40.0, 25.0))
            machine = calibration.machine.to_machine((100.0, 40.0, 25.0))
            assert board(grbl).targets[-1] == pytest.approx(machine)


def test_a_build_without_the_power_up_homing_lock_must_home(calibration):
    """'L' in $I: GRBL powers up Idle with MPos 0 wherever the machine is; Idle proves nothing."""
    with connect() as grbl:
        build = dataclasses.replace(grbl.info.build, options="VL")
        grbl.info = dataclasses.replace(grbl.info, build=build)
        sent = len(board(grbl).lines)
        with pytest.raises(PositionLost, match="homing lock"):
            CncRig(grbl, _InterruptingCamera(at=0), depth_from_frames, calibration)
        assert len(board(grbl).lines) == sent  # not a line sent, let alone a move
        rig = CncRig(grbl, _InterruptingCamera(at=0), depth_from_frames, calibration, home=True)
        rig.close()


def test_a_reset_from_elsewhere_mid_descent_is_named_as_alarm_3(calibration):
    with make_rig(calibration) as rig:
        rig.press(100.0, 40.0)
        inject(rig, 1, reset_at=0)  # from safe z: the press (1) is the first line, halfway down
        with pytest.raises(PositionLost, match=r"ALARM:3 \(Reset while in motion") as error:
            rig.press(120.0, 40.0)
        assert "home the machine" in str(error.value)


def test_soft_limits_off_and_an_envelope_beyond_the_travel_is_refused(calibration):
    # A stock GRBL has 200 mm of X travel; the calibration reaches machine X -352.
    url = "fake://?speed=0&homed=1&set=20:0&set=130:200"
    with pytest.raises(ConfigurationError, match=r"\$20=0.*--beyond-travel") as error:
        make_rig(calibration, url)
    assert error.value.key == "machine.origin_mm"
    with make_rig(
        calibration, url, beyond_travel=True
    ) as rig:  # the user says the machine reaches it
        rig.press(100.0, 40.0)


def test_soft_limits_off_with_an_envelope_inside_the_travel_runs(calibration):
    with make_rig(calibration, "fake://?speed=0&homed=1&set=20:0") as rig:  # $130 = 400 mm
        rig.press(100.0, 40.0)
        assert rig.position == pytest.approx((100.0, 40.0, 25.0))


def test_a_depth_model_that_hangs_fails_the_press_within_its_limit(calibration):
    release = threading.Event()

    def hung(frame, reference):
        if frame is not reference:
            release.wait(10.0)
        return depth_from_frames(frame, reference)

    limited = dataclasses.replace(
        calibration, depth=dataclasses.replace(calibration.depth, timeout_s=0.2)
    )
    grbl = connect()
    camera = SyntheticFrameSource(lambda: workspace_position(grbl, limited))
    rig = CncRig(grbl, camera, hung, limited, trust_position=EMULATOR_HOMED, owns_controller=True)
    try:
        with pytest.raises(RigError, match=r"took longer than its 0.2 s limit"):
            rig.press(100.0, 40.0)
        assert rig.position == pytest.approx((100.0, 40.0, 25.0))  # retracted before the model ran
    finally:
        release.set()
        rig.close()


def test_the_rig_time_model_matches_the_emulators_machine_time(calibration):
    from palpate.explore.method.metrics import RigTimeModel

    with make_rig(calibration) as rig:
        timing = rig.press_timing()
        assert timing["stroke_mm"] == pytest.approx(24.3) and timing["z_accel_mm_s2"] == 50.0
        model = RigTimeModel(**timing | {"dwell_s": 0.0}, capture_s=0.0)
        rig.press(50.0, 40.0)
        before = board(rig._grbl).machine_time_s
        points = [(90.0, 40.0), (90.0, 60.0), (150.0, 60.0), (150.0, 20.0)]
        legs = np.hypot(*np.diff(np.array([(50.0, 40.0), *points]), axis=0).T)
        for x, y in points:
            rig.press(x, y)
        spent = board(rig._grbl).machine_time_s - before
        estimate = sum(model.press_time_s(leg) for leg in legs)
        assert estimate == pytest.approx(spent, rel=1e-6)
        # The old model (distance over the sim's default feeds) says far less: 1.2 vs 2.2 min.
        assert sum(RigTimeModel(dwell_s=0, capture_s=0).press_time_s(leg) for leg in legs) < (
            0.6 * spent
        )


def test_the_rig_s_envelope_guards_the_controller_s_own_jogs_and_moves(calibration):
    from palpate.hardware.errors import EnvelopeError

    with make_rig(calibration) as rig:
        rig.press(100.0, 40.0)  # at safe z over (100, 40)
        sent = len(board(rig._grbl).lines)
        with pytest.raises(EnvelopeError, match="below the floor"):
            rig._grbl.jog(z=-30.0, feed_mm_s=5.0, incremental=True)  # into the plate
        with pytest.raises(EnvelopeError, match="x = 310"):
            rig._grbl.move_to(x=-40.0, feed_mm_s=20.0)  # machine X -40: workspace x 310
        with pytest.raises(EnvelopeError):
            rig._grbl.move_to(x=400.0, feed_mm_s=20.0, machine=False)  # work frame: same place
        assert len(board(rig._grbl).lines) == sent
        rig._grbl.jog(x=5.0, feed_mm_s=5.0, incremental=True)  # inside: sent
        assert len(board(rig._grbl).lines) == sent + 1


@pytest.mark.parametrize("power_up", ["unlocked", "homing_late"])
def test_an_idle_board_never_homed_is_not_pressed_without_a_reason(calibration, power_up):
    """GRBL locks only at power-up: after `$X`, or `$22=1` written later, it is Idle unhomed."""
    url = f"fake://?speed=0&power_up={power_up}"
    with connect(url) as grbl:
        assert grbl.status().state == "Idle"
        sent = len(board(grbl).lines)
        with pytest.raises(PositionLost, match=r"no reason to trust .* --home"):
            CncRig(grbl, _InterruptingCamera(at=0), depth_from_frames, calibration)
        assert len(board(grbl).lines) == sent and not board(grbl).targets  # nothing moved
    with make_rig(calibration, url, home=True) as homed:
        assert homed.position_trust == {"homed": True, "reason": "homed by palpate (--home)"}
        touch = homed.press(100.0, 40.0)
        # Pressed where it was told: the homing cycle set the frame the calibration speaks.
        assert touch.meta["workspace_mm"][:2] == pytest.approx([100.0, 40.0], abs=1e-6)


def test_a_stated_reason_to_trust_the_position_is_recorded(calibration):
    with make_rig(calibration, trust_position="  homed with the pendant at 09:10 ") as rig:
        trust = rig.describe()["position_trust"]
        assert trust == {"homed": False, "reason": "homed with the pendant at 09:10"}
    with pytest.raises(ConfigurationError, match="needs a reason"):
        make_rig(calibration, trust_position=" ")


def test_a_failed_homing_cycle_loses_the_position(calibration):
    """ALARM:9 (homing fail) from $H: the rig says the machine must be homed, not only stopped."""
    url = "fake://?speed=0&set=20:0&set=130:100"  # the X switch is beyond 1.5 x $130's reach
    with pytest.raises(PositionLost, match="ALARM:9"):
        make_rig(calibration, url, home=True, beyond_travel=True)


def test_the_rig_time_model_counts_the_first_press_from_the_park_position(calibration):
    from palpate.explore.method.metrics import RigTimeModel

    with make_rig(calibration, "fake://?speed=0", home=True) as rig:  # parked where homing left it
        timing = rig.press_timing()
        start = rig.position
        assert timing["start_xy_mm"] == pytest.approx(start[:2])
        assert timing["start_drop_mm"] == pytest.approx(start[2] - calibration.press.safe_z_mm)
        model = RigTimeModel(**timing | {"dwell_s": 0.0}, capture_s=0.0)
        before = board(rig._grbl).machine_time_s
        rig.press(50.0, 40.0)
        spent = board(rig._grbl).machine_time_s - before
        # The travel is diagonal: GRBL's X and Y limits add up along it, the model takes the
        # slower axis's, so it errs a little on the long side.
        assert model.first_press_s(50.0, 40.0) == pytest.approx(spent, rel=0.05)
        assert model.press_time_s(0.0) < 0.7 * spent  # counting the way from the park as 0
