"""The emulator behaves like GRBL 1.1 on the wire (ARCHITECTURE.md, Hardware bridge).

Also tests `hardware.emulator.blocks`, `hardware.emulator.faults`, `hardware.emulator.firmware`,
`hardware.emulator.interpreter`, `hardware.emulator.motion`, `hardware.emulator.report`,
`hardware.emulator.settings`, `hardware.emulator.wire` (no test file of their own).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from palpate.hardware.emulator.board import Faults, LinkDown
from palpate.hardware.emulator.interpreter import GcodeInterpreter
from palpate.hardware.emulator.motion import Motion
from palpate.hardware.emulator.report import StatusReport
from palpate.hardware.emulator.settings import RIG_DEFAULT_SETTINGS, Eeprom
from palpate.hardware.gcode import GcodeError
from palpate.hardware.motion import Move
from tests.hardware.wire import Wire


@pytest.fixture
def wire():
    w = Wire(time_scale=0.0)
    w.until("Grbl")
    yield w
    w.close()


@pytest.fixture
def homed():
    w = Wire(time_scale=0.0, homed=True)
    w.until("Grbl")
    yield w
    w.close()


def test_power_up_banner_then_alarm_lock_when_homing_is_enabled(wire):
    assert wire.line() == "[MSG:'$H'|'$X' to unlock]"
    assert wire.status().startswith("<Alarm|MPos:0.000,0.000,0.000|")
    assert wire.ask("G0 X-1") == ["error:9"]
    assert wire.ask("$X") == ["[MSG:Caution: Unlocked]", "ok"]
    assert wire.ask("G0 X-1") == ["ok"]


def test_one_answer_per_line_including_empty_and_comment_lines(homed):
    homed.send("G21\n\n(just a comment)\nG90 G94\n$$\nG7\n")
    lines = homed.quiet(0.2).decode().split("\r\n")
    assert lines.count("ok") == 5 and lines.count("error:20") == 1


def test_build_info_and_settings(homed):
    assert homed.ask("$I") == ["[VER:1.1h.20190825:]", "[OPT:V,15,128]", "ok"]
    settings = homed.ask("$$")
    assert settings[-1] == "ok"
    assert "$130=400.000" in settings and "$20=1" in settings and "$30=1000" in settings


@pytest.mark.parametrize(
    ("line", "code"),
    [
        ("$130=-5", 4),
        ("$0=2", 6),
        ("$999=1", 3),
        ("$Q", 2),
        ("$SLEEP", 3),
        ("$RST=x", 3),
        ("$H1", 3),
        ("G1 X-5", 22),  # no feed rate yet
        ("G2 X-5 Y-5 R3 F100", 20),  # arcs are outside the emulated subset
        ("G0 X-5 P3", 36),
        ("G92", 26),
        ("G80 X1", 31),
        ("G53 G80 X1", 30),  # GRBL checks G53 before the motion mode
        ("G10 L20 X0", 28),
        ("G10 L3 P1 X0", 20),
        ("G4", 28),
        ("G1" + " X-1" * 30, 11),
    ],
)
def test_error_codes(homed, line, code):
    assert homed.ask(line)[-1] == f"error:{code}"


def test_soft_limits_need_homing(homed):
    assert homed.ask("$22=0") == ["ok"]
    assert "$20=0" in homed.ask("$$")  # disabling homing forces soft limits off
    assert homed.ask("$20=1") == ["error:10"]


def test_soft_limit_alarm_locks_until_reset_and_keeps_position(homed):
    homed.ask("G53 G0 X-10 Y-10 Z-10")
    homed.send("G53 G0 X5\n")  # beyond travel: machine space is [-400, 0] in X
    assert homed.until("ALARM") == ["ALARM:2"]
    assert homed.line() == "[MSG:Reset to continue]"
    homed.send("G0 X-20\n$X\n?")
    assert homed.quiet() == b""  # nothing but a reset is serviced
    homed.send(b"\x18")
    # The line caught by the soft limit is answered as GRBL restarts; then the banner.
    assert homed.until("Grbl") == ["ok", "", "Grbl 1.1h ['$' for help]"]
    assert homed.line() == "[MSG:'$H'|'$X' to unlock]"
    assert "MPos:-10.000,-10.000,-10.000" in homed.status()
    assert homed.ask("$X")[-1] == "ok"


def test_dwell_waits_for_motion_to_finish():
    with Wire(time_scale=0.05, homed=True) as w:
        w.until("Grbl")
        # 100 mm at 50 mm/s takes about 2.1 s on the machine, 0.1 s here.
        w.send("G53 G1 X-101 F3000\nG4 P0.01\n")
        start = time.monotonic()
        assert w.line() == "ok"  # the move is planned at once
        assert w.status().startswith("<Run")
        assert w.line() == "ok"  # the dwell answers only once the move is done
        elapsed = time.monotonic() - start
        assert elapsed >= 0.09
        assert "<Idle|MPos:-101.000,-1.000,-1.000" in w.status()


def test_feed_hold_decelerates_then_resumes():
    with Wire(time_scale=0.1, homed=True) as w:
        w.until("Grbl")
        w.ask("G53 G1 X-201 F3000")
        time.sleep(0.1)
        w.send(b"!")
        states = [w.status().split("|")[0] for _ in range(3)]
        assert states[0] in ("<Hold:1", "<Hold:0")
        assert w.board.wait_until(lambda b: b._hold_complete, 10.0)
        held = w.status()
        assert held.startswith("<Hold:0")
        time.sleep(0.05)
        assert w.status().split("|")[1] == held.split("|")[1]  # not moving while held
        w.send(b"~")
        assert w.board.wait_until(lambda b: b.state == "Idle", 10.0)
        assert np.allclose(w.board.position, [-201, -1, -1])


def test_reset_while_moving_is_alarm_3_and_loses_steps():
    with Wire(time_scale=0.1, homed=True) as w:
        w.until("Grbl")
        w.ask("G53 G1 X-201 F3000")
        time.sleep(0.2)
        w.send(b"\x18")
        assert w.until("Grbl") == ["ALARM:3", "", "Grbl 1.1h ['$' for help]"]
        assert w.line() == "[MSG:'$H'|'$X' to unlock]"
        # The axes coasted on past the counted steps: MPos no longer says where they are.
        assert np.linalg.norm(w.board.true_position - w.board.position) > 0.5


def test_reset_after_a_completed_hold_keeps_position():
    with Wire(time_scale=0.1, homed=True) as w:
        w.until("Grbl")
        w.ask("G53 G1 X-201 F3000")
        time.sleep(0.1)
        w.send(b"!")
        assert w.board.wait_until(lambda b: b._hold_complete, 10.0)
        w.send(b"\x18")
        assert w.until("Grbl")[0] == ""  # no alarm: the axes were at rest
        assert w.status().startswith("<Idle")
        assert np.allclose(w.board.true_position, w.board.position)


def test_stray_ok_of_an_interrupted_dwell_comes_before_the_banner():
    with Wire(time_scale=0.1, homed=True) as w:
        w.until("Grbl")
        w.send("G53 G1 X-201 F3000\nG4 P0.01\n")
        assert w.line() == "ok"
        time.sleep(0.05)
        w.send(b"\x18")
        assert w.until("Grbl") == ["ALARM:3", "ok", "", "Grbl 1.1h ['$' for help]"]


def test_homing_takes_time_and_sends_no_status_until_done():
    with Wire(time_scale=0.02) as w:
        w.until("Grbl")
        w.line()
        w.send("$H\n")
        time.sleep(0.02)
        w.send(b"?")
        assert w.quiet(0.05) == b""  # no status report while homing
        lines = w.until("ok", timeout=5.0)
        assert lines[-1] == "ok"
        # The deferred status request is answered once homing is done.
        assert w.line().startswith("<Idle|MPos:-1.000,-1.000,-1.000")


def test_jog_locks_out_gcode_and_can_be_cancelled():
    with Wire(time_scale=0.2, homed=True) as w:
        w.until("Grbl")
        assert w.ask("$J=G91 X-100 F3000") == ["ok"]
        assert w.status().startswith("<Jog")
        assert w.ask("G0 X-5") == ["error:9"]
        assert w.ask("$J=G91 X-1000 F3000") == ["error:15"]  # beyond travel: refused, no alarm
        w.send(b"\x85")
        assert w.board.wait_until(lambda b: b.state == "Idle", 10.0)
        stopped = w.board.position[0]
        assert -101 < stopped < -1
        assert w.ask("$J=G21 G91 X-1 F600") == ["ok"]  # G21/G91 allowed in a jog
        assert w.ask("$J=G1 X-1 F600")[-1] == "error:16"
        assert w.ask("$J=X-1")[-1] == "error:22"


def test_restore_defaults_answers_then_resets(homed):
    homed.ask("$130=300")
    assert homed.ask("$RST=$") == ["[MSG:Restoring defaults]", "ok"]
    assert homed.until("Grbl")[-1] == "Grbl 1.1h ['$' for help]"
    assert "$130=400.000" in homed.ask("$$")


def test_work_offsets_wco_and_reset(homed):
    homed.ask("G53 G0 X-100 Y-50 Z-10")
    homed.ask("G10 L20 P1 X0 Y0 Z0")  # G54 here (stored, survives resets)
    homed.ask("G92 X10")  # and a temporary offset (cleared by a reset)
    reports = [homed.status() for _ in range(12)]
    wco = [r for r in reports if "WCO:" in r]
    assert wco and "WCO:-110.000,-50.000,-10.000" in wco[0]
    homed.send(b"\x18")
    homed.until("Grbl")
    after = homed.status()
    assert "WCO:-100.000,-50.000,-10.000" in after  # G92 gone, G54 kept


def test_inches_and_wpos_reports(homed):
    homed.ask("$13=1")
    homed.ask("$10=0")
    homed.ask("G53 G0 X-25.4")
    report = homed.status()
    assert report.startswith("<Idle|WPos:-1.0000,-0.0394,-0.0394")


def test_g20_inch_moves_and_g91_relative(homed):
    homed.ask("G20 G91 G0 X-1")
    assert np.allclose(homed.board.position, [-26.4, -1, -1])
    homed.ask("G21 G90 G53 G0 X-10")
    assert np.allclose(homed.board.position, [-10, -1, -1])


def test_check_mode_parses_without_moving_and_resets_when_left(homed):
    assert homed.ask("$C") == ["[MSG:Enabled]", "ok"]
    homed.ask("G53 G0 X-50")
    assert np.allclose(homed.board.position, [-1, -1, -1])
    assert homed.ask("$C") == ["[MSG:Disabled]", "ok"]
    assert homed.until("Grbl")[-1].startswith("Grbl")


def test_receive_buffer_drops_bytes_past_its_size():
    with Wire(time_scale=0.0, homed=True) as w:
        w.until("Grbl")
        w.board.close()  # stop the firmware so nothing drains the buffer
        board = w.board
        board._closed = False
        board.write(b"G4P0\n" * 40)
        assert len(board._rx) == 127 and board.dropped_bytes == 200 - 127
        board._closed = True


def test_planner_full_delays_the_ok():
    with Wire(time_scale=0.05, homed=True) as w:
        w.until("Grbl")
        w.ask("G1 X-2 F600")
        # 18 moves of 10 mm (1 s each on the machine, 50 ms here) in 126 bytes of buffer.
        w.send("".join("G1X-12\n" if i % 2 == 0 else "G1X-2\n" for i in range(18)))
        time.sleep(0.02)
        assert w.quiet(0.0).count(b"ok") == 15  # 15 planner blocks; the rest wait for room
        assert w.board.wait_until(lambda b: len(b.lines) == 19 and b.state == "Idle", 10.0)
        assert w.board.dropped_bytes == 0


def test_fault_alarm_halfway_through_a_move():
    with Wire(time_scale=0.0, homed=True, faults=Faults(alarm_at=2, alarm_code=1)) as w:
        w.until("Grbl")
        assert w.ask("G53 G0 X-1") == ["ok"]  # line 1
        w.send("G53 G1 X-101 F3000\n")  # line 2: halfway, a hard limit
        assert w.until("ALARM") == ["ok", "ALARM:1"]
        assert w.line() == "[MSG:Reset to continue]"
        assert np.allclose(w.board.position, [-51, -1, -1])


def test_fault_stall_is_unanswered_but_realtime_works(homed):
    with Wire(time_scale=0.0, homed=True, faults=Faults(stall_at=2)) as w:
        w.until("Grbl")
        w.ask("G21")
        w.send("G90\nG91\n")
        assert w.status().startswith("<Idle")  # realtime still answered ...
        assert b"ok" not in w.quiet()  # ... but the lines are not
        w.send(b"\x18")
        assert w.until("Grbl")[0] == "ok"  # the stuck line is answered by the reset


def test_fault_garbage_and_disconnect():
    with Wire(
        time_scale=0.0, homed=True, faults=Faults(garbage_at=(1,), disconnect_at=3, seed=4)
    ) as w:
        w.until("Grbl")
        w.send("G21\n")
        first = w.line()
        assert first != "ok" and "\ufffd" in first  # a line of bytes >= 0x80
        assert w.line() == "ok"
        assert w.ask("G21") == ["ok"]
        w.send("G90\n")
        assert w.board.wait_until(lambda b: b.disconnected, 10.0)
        with pytest.raises(LinkDown):
            w.board.write(b"?")
        with pytest.raises(LinkDown):
            w.board.read(1, 0.01)


def test_hard_limit_switch_when_enabled(homed):
    homed.ask("$20=0")
    homed.ask("$21=1")
    homed.send("G53 G0 X5\n")  # past the X switch at 0
    assert homed.until("ALARM")[-1] == "ALARM:1"
    assert homed.board.position[0] == pytest.approx(0.0)


def test_reset_during_homing_is_alarm_6():
    with Wire(time_scale=0.05) as w:
        w.until("Grbl")
        w.line()
        w.send("$H\n")
        time.sleep(0.05)
        w.send(b"\x18")
        assert w.until("Grbl") == ["ALARM:6", "ok", "", "Grbl 1.1h ['$' for help]"]
        assert w.line() == "[MSG:'$H'|'$X' to unlock]"


# ---------------------------------------------------------------------- the emulator's parts


def test_interpreter_plans_moves_and_a_jog_leaves_the_modes_alone():
    gcode = GcodeInterpreter(Eeprom(RIG_DEFAULT_SETTINGS))
    effects = gcode.execute("G91G1X-10F600", 1)
    assert [move.target.tolist() for move in effects.moves] == [[-10, 0, 0]]
    assert effects.moves[0].rate == pytest.approx(10.0)  # 600 mm/min
    assert gcode.modal.distance == 91 and gcode.modal.position.tolist() == [-10, 0, 0]
    jog = gcode.execute("G90X-20F6000", 2, jog=True)
    assert jog.moves[0].jog and jog.moves[0].rate == pytest.approx(50.0)  # $110 = 3000 mm/min
    assert gcode.modal.distance == 91 and gcode.modal.position.tolist() == [-20, 0, 0]


def test_interpreter_errors_leave_the_modal_state_unchanged():
    gcode = GcodeInterpreter(Eeprom(RIG_DEFAULT_SETTINGS))
    before = gcode.modes_report()
    with pytest.raises(GcodeError) as error:
        gcode.execute("G91G0X-1P3", 1)
    assert error.value.code == 36 and gcode.modes_report() == before
    with pytest.raises(GcodeError) as error:
        gcode.execute("X5F100", 2, jog=True)
    assert error.value.code == 15  # a jog past the soft limits is refused
    beyond = gcode.execute("G0X5", 3)
    assert beyond.beyond_travel and not beyond.moves


def test_interpreter_leaves_what_needs_the_machine_to_the_machine():
    eeprom = Eeprom(RIG_DEFAULT_SETTINGS)
    gcode = GcodeInterpreter(eeprom)
    assert gcode.execute("G4P0.5M2", 1).dwell_s == 0.5
    name, values = gcode.execute("G10L2P2X-5", 2).store
    assert name == "G55" and values.tolist() == [-5, 0, 0] and not eeprom.coords["G55"].any()
    moved = gcode.execute("G0X-1M2", 3)
    assert len(moved.moves) == 1 and moved.flow == 2
    assert gcode.execute("G28M30", 4).flow is None  # G28 ends the block
    assert gcode.execute("G55", 5).offsets_changed


def test_eeprom_settings_rules_and_restore():
    eeprom = Eeprom(RIG_DEFAULT_SETTINGS)
    assert eeprom.write_setting(22, 0) == 0 and eeprom.settings[20] == 0
    assert eeprom.write_setting(20, 1) == 10
    assert eeprom.write_setting(10, 2.7) == 0 and eeprom.settings[10] == 2
    eeprom.coords["G54"][:] = [-1, -2, -3]
    eeprom.restore("$")
    assert eeprom.settings == RIG_DEFAULT_SETTINGS and eeprom.coords["G54"].tolist() == [-1, -2, -3]
    eeprom.restore("#")
    assert not eeprom.coords["G54"].any()


def test_status_report_sends_wco_and_ov_only_now_and_then():
    report = StatusReport()

    def render() -> str:
        return report.render(
            state="Idle",
            mpos=np.zeros(3),
            wco=np.array([1.0, 2.0, 3.0]),
            buffers=(15, 128),
            speed=0.0,
            mask=2,
            inches=False,
        )

    assert render() == "<Idle|WPos:-1.000,-2.000,-3.000|Bf:15,128|FS:0,0|WCO:1.000,2.000,3.000>"
    assert render().endswith("|FS:0,0|Ov:100,100,100>")
    assert not any("WCO" in line or "Ov" in line for line in [render() for _ in range(8)])
    assert "WCO" in render()  # every 10th report while idle
    report.refresh_wco()
    assert "WCO" in render()


def test_motion_hold_stops_at_its_acceleration_and_keeps_the_rest():
    motion = Motion(1.0, np.zeros(3))
    motion.planner.append(Move([0, 0, 0], [-100, 0, 0], 50.0, 200.0))
    motion.start_next(0.0)
    assert motion.advance(1.0, True, lambda _move: None) is None
    assert motion.speed(1.0) == pytest.approx(50.0)
    motion.decelerate(1.0)
    stop = motion.advance(2.0, True, lambda _move: None)
    assert stop is not None and stop.fault_at is None
    motion.finish_hold(stop.move)
    assert motion.pos.tolist() == pytest.approx([-50, 0, 0])  # 6.25 mm to stop from 50 mm/s
    assert motion.planner[0].start.tolist() == pytest.approx([-50, 0, 0])


def test_motion_sudden_halt_loses_steps():
    motion = Motion(1.0, np.zeros(3))
    motion.planner.append(Move([0, 0, 0], [-100, 0, 0], 50.0, 200.0))
    motion.start_next(0.0)
    motion.hard_stop(1.0)
    assert motion.pos.tolist() == pytest.approx([-43.75, 0, 0])
    assert motion.slip.tolist() == pytest.approx([-6.25, 0, 0])  # it coasts its stopping distance
