"""What GRBL 1.1h (and grblHAL) do on the wire, read from their source, in emulator and controller.

Each test names the firmware behaviour it pins: report.c's alarm delay, protocol.c's reset
handling, nuts_bolts.c's dwell steps, the planner's feed override, grblHAL's banner and alarms.
"""

from __future__ import annotations

import io
import logging
import re
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from palpate.hardware.emulator.board import ALARM_DELAY_S, Faults
from palpate.hardware.errors import (
    BoardReset,
    EnvelopeError,
    GrblAlarm,
    GrblProtocolError,
    GrblStateError,
    GrblTimeout,
    MotionHeld,
)
from palpate.hardware.grbl.lines import banner_firmware, banner_version, classify, parse_status
from palpate.hardware.grbl.waits import wait_idle
from palpate.hardware.motion import Profile
from tests.hardware.helpers import board, connect
from tests.hardware.wire import Wire


def _after_connect(controller, offset: int = 1) -> int:
    """The emulator's number of the line ``offset`` lines after the ones sent so far."""
    return len(board(controller).lines) + offset


# ---------------------------------------------------------------------- the alarm's report delay


def test_a_reset_sent_during_the_alarm_report_delay_is_dropped():
    # report_alarm_message waits 500 ms; after ALARM:1/2, protocol.c then clears the reset flag
    # (system_clear_exec_state_flag(EXEC_RESET)) and only a reset after that is taken.
    with Wire(
        time_scale=2.0, homed=True
    ) as w:  # a 1 s delay, so the early reset surely comes in it
        w.until("Grbl")
        w.send("G53 G0 X5\n")  # beyond travel: ALARM:2
        assert w.until("ALARM") == ["ALARM:2"]
        w.send(b"\x18")  # too early
        assert w.line(timeout=5.0) == "[MSG:Reset to continue]"
        assert w.quiet(0.1) == b""  # no banner: the reset was dropped
        assert w.board.state == "Alarm" and w.board._critical
        w.send(b"\x18")  # now it is taken
        assert w.until("Grbl", timeout=5.0)[-1] == "Grbl 1.1h ['$' for help]"


def test_soft_reset_waits_for_reset_to_continue_after_a_locking_alarm():
    log = io.StringIO()
    with connect("fake://?speed=1&homed=1", wire_log=log) as controller:
        with pytest.raises(GrblAlarm):
            controller.command("G53 G0 X5")  # beyond travel: ALARM:2, 0.5 s before the message
        assert controller.critical_alarm == 2
        report = controller.soft_reset(timeout_s=3.0)  # sent at once, it would be dropped
        assert report.banner == "1.1h" and controller.critical_alarm is None
        wire = log.getvalue()
        assert wire.index("< [MSG:Reset to continue]") < wire.index("> b'\\x18'")


def test_every_alarm_holds_the_board_for_the_report_delay():
    with Wire(time_scale=0.2, homed=True) as w:
        w.until("Grbl")
        w.ask("G53 G1 X-201 F3000")
        time.sleep(0.05)
        w.send(b"\x18")  # reset while moving: ALARM:3, then the delay, then the restart
        assert w.line() == "ALARM:3"
        assert w.board._delay is not None  # nothing else runs meanwhile
        assert w.until("Grbl") == ["", "Grbl 1.1h ['$' for help]"]
        assert ALARM_DELAY_S == 0.5


# ---------------------------------------------------------------------- ok, then the alarm


def test_an_alarm_raised_in_a_dwells_last_step_comes_after_its_ok():
    # delay_sec checks realtime events before each 50 ms step, not after the last one: an alarm
    # raised then is reported after the line's ok.
    with Wire(time_scale=0.0, homed=True, faults=Faults(alarm_at=2, alarm_code=1)) as w:
        w.until("Grbl")
        w.send("G53 G1 X-21 F3000\nG4 P0.01\n")
        assert w.until("ALARM") == ["ok", "ok", "ALARM:1"]
        assert w.line() == "[MSG:Reset to continue]"


def test_sync_is_not_done_when_an_alarm_follows_its_ok():
    with connect() as controller:
        controller.move_to(-21.0, feed_mm_s=50.0)
        board(controller).faults = Faults(alarm_at=_after_connect(controller), alarm_code=1)
        with pytest.raises(GrblAlarm) as error:
            controller.sync(timeout_s=2.0)  # its ok comes first, then ALARM:1
        assert error.value.code == 1 and controller.critical_alarm == 1


def test_g4_dwells_in_steps_of_50_ms():
    with Wire(time_scale=0.0, homed=True) as w:
        w.until("Grbl")
        w.ask("G4 P0.01")
        assert w.board.machine_time_s == pytest.approx(0.05)  # not 10 ms
        w.ask("G4 P0.12")
        assert w.board.machine_time_s == pytest.approx(0.05 + 0.15)
        w.ask("G4 P0")
        assert w.board.machine_time_s == pytest.approx(0.2)


# ---------------------------------------------------------------------- status reports


def test_a_garbled_status_report_is_asked_for_again():
    with connect("fake://?speed=0&homed=1&bad_status_at=1") as controller:
        status = controller.status(timeout_s=2.0)
        assert status.state == "Idle" and status.mpos == (-1.0, -1.0, -1.0)
        assert controller.ignored_lines == 1  # the garbled one


def test_status_gives_up_when_every_report_is_garbled_and_says_what_came():
    with connect("fake://?speed=0&homed=1&bad_status_at=1,2,3") as controller:
        with pytest.raises(
            GrblTimeout, match=r"3 garbled in a row, the last '<Idle\|MPos"
        ) as error:
            controller.status(timeout_s=1.0)
        assert "\\ufffd" in str(error.value) and "within 1 s" not in str(error.value)  # escaped
        assert controller.ignored_lines == 3


def test_status_on_a_board_locked_by_a_limit_alarm_names_the_alarm():
    """GRBL answers nothing but a reset after ALARM:1: waiting for its report only times out."""
    with connect() as controller:
        controller.move_to(-21.0, feed_mm_s=50.0)
        board(controller).faults = Faults(alarm_at=_after_connect(controller), alarm_code=1)
        with pytest.raises(GrblAlarm):
            controller.sync(timeout_s=2.0)
        with pytest.raises(GrblAlarm, match=r"ALARM:1 \(GRBL is locked until a soft reset"):
            controller.status()


def test_a_late_status_report_is_asked_for_again():
    """A loaded host reads GRBL's reply 1.3 s late: palpate asks again and takes the report."""
    with connect("fake://?speed=0&homed=1&status_delay_at=1&status_delay_s=1.3") as controller:
        status = controller.status()
        assert status.state == "Idle" and status.mpos == (-1.0, -1.0, -1.0)
        assert board(controller)._status_count == 2  # the late one and the one asked again for


def test_status_asks_again_only_within_its_total_wait():
    url = "fake://?speed=0&homed=1&status_delay_at=1&status_delay_s=30"
    with connect(url, status_ask_s=0.1) as controller:
        with pytest.raises(GrblTimeout, match=r"within 0.35 s \((\d) requests\)") as error:
            controller.status(timeout_s=0.35)
        asks = int(re.search(r"\((\d) requests", str(error.value)).group(1))
        assert asks >= 2  # asked again, and stopped asking once the total wait was over
        # Every ? was answered at once; the host read none of them in time.
        assert board(controller).wait_until(lambda b: b._status_count == asks, 2.0)


# ---------------------------------------------------------------------- holds and overrides


def _wait_for_log(caplog, text: str, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(text in record.getMessage() for record in caplog.records):
            return True
        time.sleep(0.01)
    return False


def test_sync_waits_through_an_operators_feed_hold_and_says_so(caplog):
    with connect("fake://?speed=0.2&homed=1") as controller:
        controller.move_to(-101.0, feed_mm_s=50.0)  # 2.1 s on the machine, 0.4 s here
        controller.feed_hold()
        result: list = []

        def wait() -> None:
            try:
                result.append(controller.sync(timeout_s=0.1, hold_limit_s=30.0))
            except Exception as error:
                result.append(error)

        with caplog.at_level(logging.WARNING, logger="palpate.hardware.grbl.controller"):
            waiter = threading.Thread(target=wait)
            waiter.start()
            assert _wait_for_log(caplog, "feed hold (Hold:")
            controller.cycle_start()
            waiter.join(10.0)
        assert result and result[0].line == "G4 P0.01"
        assert controller.status().mpos == pytest.approx((-101.0, -1.0, -1.0))


def test_a_hold_longer_than_the_limit_stops_the_wait_and_names_the_hold():
    with connect("fake://?speed=0.2&homed=1") as controller:
        controller.move_to(-101.0, feed_mm_s=50.0)
        controller.feed_hold()
        with pytest.raises(MotionHeld, match=r"feed hold \(Hold:0\) for more than 0.5 s"):
            controller.sync(timeout_s=0.1, hold_limit_s=0.5)


def test_sync_waits_for_a_slow_feed_override(caplog):
    with connect("fake://?speed=0.1&homed=1") as controller:
        for _ in range(9):
            controller.realtime(b"\x92")  # -10 % each: 10 %
        controller.move_to(-101.0, feed_mm_s=50.0)  # 21 s at 10 %, 2 s here
        with caplog.at_level(logging.WARNING, logger="palpate.hardware.grbl.controller"):
            reply = controller.sync(timeout_s=0.3, hold_limit_s=60.0)
        assert reply.line == "G4 P0.01"
        assert any("10 % feed override" in r.getMessage() for r in caplog.records)


def test_feed_override_scales_programmed_feeds_up_to_the_axis_limit():
    with Wire(time_scale=0.0, homed=True) as w:
        w.until("Grbl")
        w.send(bytes([0x92] * 5))  # 50 %
        w.ask("G53 G1 X-101 F3000")  # 50 mm/s programmed: 25 mm/s, 100 mm in 4.125 s
        assert w.board.machine_time_s == pytest.approx(Profile(100, 0, 25, 200).duration)
        assert "Ov:50,100,100" in "".join(w.status() for _ in range(12))
        w.send(bytes([0x90, 0x91, 0x91]))  # back to 100 %, then 120 %: 60 mm/s, under the 50 mm/s
        before = w.board.machine_time_s
        w.ask("G53 G1 X-1 F3000")  # X's $110 = 3000 mm/min: the axis caps it at 50 mm/s
        assert w.board.machine_time_s - before == pytest.approx(Profile(100, 0, 50, 200).duration)


def test_a_new_override_changes_the_speed_of_the_move_under_way():
    with Wire(time_scale=0.05, homed=True) as w:
        w.until("Grbl")
        w.ask("G53 G1 X-201 F3000")
        time.sleep(0.05)
        w.send(bytes([0x92] * 5))  # 50 % while moving
        assert w.board.wait_until(lambda b: b.state == "Idle", 10.0)
        assert np.allclose(w.board.position, [-201, -1, -1])
        # Slower than the 4.25 s the whole move takes at 100 %, faster than all of it at 50 %.
        assert Profile(200, 0, 50, 200).duration < w.board.machine_time_s
        assert w.board.machine_time_s < Profile(200, 0, 25, 200).duration


@pytest.mark.parametrize(("v0", "v_max"), [(10.0, 30.0), (30.0, 10.0), (0.0, 20.0), (20.0, 20.0)])
def test_a_profile_from_a_running_start_matches_its_closed_form(v0, v_max):
    a, length = 100.0, 50.0
    p = Profile(length, v0, v_max, a)
    # Closed form: change speed to v_max, cruise, decelerate to rest.
    change = abs(v_max - v0) / a
    d_change = (v0 + v_max) / 2 * change
    stop = v_max / a
    cruise = (length - d_change - v_max**2 / (2 * a)) / v_max
    assert p.duration == pytest.approx(change + cruise + stop)
    assert p.distance(p.duration) == pytest.approx(length)
    assert p.speed(0.0) == pytest.approx(v0)
    assert p.speed(change + cruise / 2) == pytest.approx(v_max)
    ts = np.linspace(0, p.duration, 400)
    distances = np.array([p.distance(t) for t in ts])
    assert np.all(np.diff(distances) >= -1e-12)
    # Speed is the derivative of distance (an independent check of every phase).
    numeric = np.gradient(distances, ts)
    speeds = np.array([p.speed(t) for t in ts])
    assert np.abs(numeric[2:-2] - speeds[2:-2]).max() < 0.5


# ---------------------------------------------------------------------- firmware identity


def test_without_a_banner_the_version_comes_from_build_info():
    with connect("fake://?speed=0&homed=1&banner=0") as controller:
        assert controller.info.version == "1.1h" and controller.info.firmware == "Grbl"


def test_a_firmware_that_is_not_1_1_is_refused_without_a_banner_too():
    with pytest.raises(GrblProtocolError, match=r"GRBL 1.0c .*palpate needs 1.1"):
        connect("fake://?speed=0&homed=1&banner=0&version=1.0c")


def test_grblhal_banner_build_info_and_resets_are_recognised():
    with connect("fake://?speed=0.2&homed=1&firmware=grblhal&version=1.1f") as controller:
        assert controller.info.firmware == "grblHAL" and controller.info.version == "1.1f"
        assert controller.info.build.rx_buffer_size == 128
        assert controller.soft_reset().banner == "1.1f"
        controller.move_to(-201.0, feed_mm_s=50.0)
        waiting = controller.send("G4 P0.01")
        board(controller).write(b"\x18")  # a reset from elsewhere: ALARM:3, then the banner
        with pytest.raises((GrblAlarm, BoardReset)):
            waiting.result(5.0)
        assert board(controller).wait_until(lambda b: b.state == "Alarm", 10.0)
        assert controller.resetting or controller.unexpected_resets == 1


def test_grblhal_estop_locks_until_a_reset():
    with connect("fake://?speed=0.2&homed=1&firmware=grblhal") as controller:
        board(controller).faults = Faults(alarm_at=_after_connect(controller), alarm_code=10)
        controller.command("G21")  # the E-stop is pressed as the line runs: ok, then ALARM:10
        assert board(controller).wait_until(lambda b: b._critical, 10.0)
        with pytest.raises(GrblAlarm) as error:
            controller.status(timeout_s=2.0, alarms_seen=0)
        assert error.value.code == 10 and "EStop" in error.value.meaning
        assert error.value.position_lost and controller.critical_alarm == 10
        with pytest.raises(GrblAlarm):
            controller.send("G21")
        controller.soft_reset(timeout_s=3.0)
        assert controller.critical_alarm is None


def test_grblhal_lines_states_and_alarm_meanings():
    line = "GrblHAL 1.1f ['$' or '$HELP' for help]"
    assert classify(line) == "banner"
    assert (banner_version(line), banner_firmware(line)) == ("1.1f", "grblHAL")
    assert banner_firmware("Grbl 1.1h ['$' for help]") == "Grbl"
    tool = parse_status("<Tool|MPos:1.000,2.000,3.000|FS:0,0>")
    assert tool.state == "Tool" and tool.mpos == (1.0, 2.0, 3.0)
    assert parse_status("<Alarm:11|MPos:0.000,0.000,0.000>").name == "Alarm:11"
    assert GrblAlarm(11).position_lost and "Homing required" in GrblAlarm(11).meaning
    assert not GrblAlarm(14).position_lost  # spindle at speed: the position is kept

    class Board:
        clock = staticmethod(time.monotonic)
        status_timeout_s = 5.0

        def status(self, timeout_s: float = 1.0):
            return tool

    with pytest.raises(GrblStateError, match="Tool"):
        wait_idle(Board(), 1.0)  # a tool change waits for the operator, not for time


# ---------------------------------------------------------------------- the guard


def test_jogs_and_work_frame_moves_pass_the_guard_before_anything_is_sent():
    beyond = SimpleNamespace(calls=[])

    def guard(target):
        beyond.calls.append(target)
        return "X beyond -300" if target[0] < -300 else None

    with connect(guard=guard) as controller:
        controller.command("G10 L20 P1 X0 Y0 Z0")  # work zero at the home position (-1, -1, -1)
        sent = len(board(controller).lines)
        with pytest.raises(EnvelopeError, match="X beyond -300"):
            controller.jog(x=-320.0, feed_mm_s=50.0, incremental=True)
        with pytest.raises(EnvelopeError):
            controller.move_to(x=-300.5, feed_mm_s=50.0, machine=False)  # -301.5 in the machine
        with pytest.raises(EnvelopeError):
            controller.jog(x=-350.0, feed_mm_s=50.0, machine=True)
        assert len(board(controller).lines) == sent  # nothing reached the board
        controller.move_to(x=-250.0, feed_mm_s=50.0, machine=False)
        controller.jog(x=-45.0, feed_mm_s=50.0, incremental=True)  # from the queued end: -296
        assert beyond.calls[-1] == pytest.approx((-296.0, -1.0, -1.0))
        controller.wait_idle(5.0)
        with pytest.raises(EnvelopeError):
            controller.jog(x=-5.0, feed_mm_s=50.0, incremental=True)  # -301: refused


def test_the_override_in_effect_is_known_between_the_reports_that_carry_it():
    with connect() as controller:
        for _ in range(5):
            controller.realtime(b"\x92")  # -10 % each: 50 %
        reports = [controller.status() for _ in range(25)]
        assert sum("Ov:" in r.raw for r in reports) < 25  # GRBL sends it now and then ...
        assert all(r.overrides == (50, 100, 100) for r in reports[-10:])  # ... it holds between
        controller.soft_reset()
        assert controller.status().overrides in (None, (100, 100, 100))  # a reset clears it
