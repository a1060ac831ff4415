"""The controller against the emulator: routing, typed errors, timeouts, resets, links.

Also tests `hardware.codes`, `hardware.grbl.moves`, `hardware.grbl.replies`, `hardware.grbl.router`,
`hardware.grbl.waits` (no test file of their own).
"""

from __future__ import annotations

import io
import os
import select
import socket
import threading
import time

import pytest
import serial

from palpate.hardware.emulator.board import FakeGrbl
from palpate.hardware.errors import (
    BoardReset,
    GrblAlarm,
    GrblError,
    GrblProtocolError,
    GrblStateError,
    GrblTimeout,
    LinkLost,
)
from palpate.hardware.grbl.controller import GrblController
from tests.hardware.helpers import board, connect


def test_connect_reads_banner_build_info_and_settings(grbl):
    assert grbl.info.version == "1.1h"
    assert grbl.info.build.version == "1.1h.20190825"
    assert grbl.info.build.rx_buffer_size == 128
    assert grbl.settings[130] == 400.0 and grbl.settings[22] == 1.0
    assert grbl.status().state == "Idle"


def test_errors_carry_grbl_code_meaning_and_line(grbl):
    with pytest.raises(GrblError) as error:
        grbl.command("G1 X-5")
    assert error.value.code == 22
    assert error.value.meaning == "Feed rate has not yet been set or is undefined."
    assert error.value.line == "G1 X-5" and "error:22" in str(error.value)


def test_alarm_fails_every_waiting_command_at_once():
    with connect("fake://?speed=0.2&homed=1&alarm_at=3&alarm_code=1") as controller:  # after $I, $$
        pending = [controller.send("G53 G1 X-301 F3000")]  # the alarm fires halfway along it
        pending.append(controller.send("G4 P0.01"))  # waits for the move ...
        pending += [controller.send(line) for line in ("G21", "G90", "G94")]  # ... these wait
        pending[0].result(1.0)
        errors = []
        for item in pending[1:]:
            with pytest.raises(GrblAlarm) as alarm:
                item.result(5.0)
            errors.append(alarm.value)
        assert {e.code for e in errors} == {1}
        assert errors[0].position_lost
        assert controller.critical_alarm == 1
        with pytest.raises(GrblAlarm):  # locked: nothing is sent until a reset
            controller.send("G21")
        report = controller.soft_reset()
        assert controller.critical_alarm is None and report.banner == "1.1h"
        assert controller.status().state == "Alarm"


def test_an_alarm_after_its_line_was_answered_names_the_next_refusal():
    """ALARM:4 after line 3's ``ok``: the next line's error:9 (locked out) is that alarm."""
    controller = connect("fake://?speed=0&homed=1&alarm_at=3&alarm_code=4")  # after $I, $$
    try:
        controller.command("G21")
        with pytest.raises(GrblAlarm) as alarm:
            controller.command("G4 P0.01")
        assert alarm.value.code == 4 and "then refused 'G4 P0.01'" in str(alarm.value)
        controller.soft_reset()
        controller.command("$X")
        with pytest.raises(GrblError) as error:  # a later error is itself again
            controller.command("G1 X-5")
        assert error.value.code == 22
    finally:
        controller.close()


def test_status_caches_wco_and_computes_wpos(grbl):
    grbl.command("G10 L20 P1 X0 Y0 Z0")
    grbl.move_to(-100, -50, -10, machine=True)
    grbl.command("G92 X5")
    reports = [grbl.status() for _ in range(12)]
    assert all(r.wco is not None for r in reports[1:])
    assert sum("WCO:" in r.raw for r in reports) < len(reports)  # not in every report
    # G10 L20 at the home position put G54 at (-1, -1, -1); G92 X5 adds -104 on X.
    assert reports[-1].wco == pytest.approx((-105.0, -1.0, -1.0))
    assert reports[-1].wpos == pytest.approx((5.0, -49.0, -9.0))
    grbl.soft_reset()  # clears G92, so the cached WCO must not outlive it
    assert grbl.status().wpos == pytest.approx((-99.0, -49.0, -9.0))


def test_a_command_that_never_gets_an_answer_times_out_and_a_reset_recovers():
    with connect("fake://?speed=0&homed=1&stall_at=4") as controller:  # connect sent lines 1, 2
        controller.command("G21")
        start = time.monotonic()
        with pytest.raises(GrblTimeout):
            controller.command("G90", timeout_s=0.3)
        assert 0.25 < time.monotonic() - start < 2.0
        assert controller.status().state == "Idle"  # realtime still answered
        report = controller.soft_reset()  # the stuck line's stray ok is discarded
        assert report.alarm is None
        assert controller.command("G21").line == "G21"  # answers line up again
        assert controller.ignored_lines == 0


def test_garbage_and_unknown_lines_are_ignored_and_counted():
    with connect("fake://?speed=0&homed=1&garbage_at=3,4&seed=7") as controller:
        controller.command("G21")
        controller.command("G90")
        assert controller.command("G94").line == "G94"
        assert controller.ignored_lines == 2


def test_line_noise_goes_to_an_ascii_wire_log_as_the_bytes_that_came(tmp_path):
    path = tmp_path / "wire.log"
    url = "fake://?speed=0&homed=1&garbage_at=3&seed=7"
    # The strictest log a user could give: ASCII only.
    with open(path, "w", encoding="ascii") as log, connect(url, wire_log=log) as controller:
        assert controller.command("G21").line == "G21"
        assert controller.command("G90").line == "G90"  # the reader is still there
    text = path.read_text(encoding="ascii")
    assert "\\x" in text and "< ok" in text


def test_a_failing_reader_thread_fails_the_callers_with_a_typed_error():
    class BrokenLog(io.StringIO):
        """Accepts what is sent, fails on the first line received after the handshake."""

        armed = False

        def write(self, text):
            if self.armed and " < " in text:
                raise UnicodeEncodeError("ascii", text, 0, 1, "no")
            return super().write(text)

    log = BrokenLog()
    with connect("fake://?speed=0&homed=1", wire_log=log) as controller:
        log.armed = True
        with pytest.raises(LinkLost, match=r"reader thread failed.*UnicodeEncodeError"):
            controller.command("G21", timeout_s=30.0)
        with pytest.raises(LinkLost):
            controller.command("G90")


def test_stray_ok_after_a_reset_is_discarded():
    with connect("fake://?speed=0.2&homed=1") as controller:
        controller.move_to(-301, feed_mm_s=50)
        waiting = controller.send("G4 P0.01")  # GRBL answers it only when the move ends
        time.sleep(0.05)
        report = controller.soft_reset()
        assert report.alarm == 3  # reset while moving
        with pytest.raises(BoardReset):
            waiting.result(1.0)
        assert controller.ignored_lines == 0  # the stray ok was expected, not counted
        controller.unlock()
        assert controller.command("G21").lines == ()


def test_a_board_that_resets_by_itself_drops_waiting_commands():
    with connect("fake://?speed=0.2&homed=1") as controller:
        controller.move_to(-301, feed_mm_s=50)
        waiting = controller.send("G4 P0.01")
        controller.realtime(b"\x18")  # as if the reset button were pressed
        with pytest.raises((BoardReset, GrblAlarm)):
            waiting.result(2.0)
        deadline = time.monotonic() + 2.0
        while controller.unexpected_resets == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert controller.unexpected_resets == 1


def test_error_9_during_a_jog_and_jog_cancel():
    with connect("fake://?speed=0.2&homed=1") as controller:
        controller.jog(x=-100, feed_mm_s=50, incremental=True)
        with pytest.raises(GrblError) as error:
            controller.move_to(-5, feed_mm_s=10)
        assert error.value.code == 9
        controller.jog_cancel()
        assert controller.wait_idle(2.0).state == "Idle"
        controller.move_to(-5, feed_mm_s=10)


def test_restore_defaults_waits_for_the_restart_and_rereads_settings(grbl):
    grbl.command("$130=250")
    assert grbl.read_settings()[130] == 250
    report = grbl.restore_defaults("$")
    assert report.banner == "1.1h" and grbl.settings[130] == 400.0
    assert grbl.unexpected_resets == 0


def test_character_counting_never_overflows_a_small_buffer():
    with connect("fake://?speed=0&homed=1&rx_buffer=32") as controller:
        assert controller.info.build.rx_buffer_size == 32
        pending = [controller.send(f"G53 G1 X-{1 + i % 7}.5 F3000") for i in range(60)]
        for item in pending:
            item.result(2.0)
        assert board(controller).dropped_bytes == 0
        assert len(board(controller).lines) == 62


def test_wait_idle_hold_and_resume():
    with connect("fake://?speed=0.1&homed=1") as controller:
        controller.move_to(-301, feed_mm_s=50)
        time.sleep(0.05)
        held = controller.hold_and_wait(2.0)
        assert held.name == "Hold:0"
        with pytest.raises(GrblStateError):
            controller.wait_idle(1.0)
        controller.cycle_start()
        assert controller.wait_idle(5.0).mpos == pytest.approx((-301.0, -1.0, -1.0))


def test_homing_from_power_up(tmp_path):
    log = io.StringIO()
    with connect("fake://?speed=0.01", wire_log=log) as controller:
        assert controller.status().state == "Alarm"
        controller.home(timeout_s=10.0)
        assert controller.status().mpos == (-1.0, -1.0, -1.0)
        assert "> $H" in log.getvalue() and "< ok" in log.getvalue()


def test_lines_are_checked_before_sending(grbl):
    for bad in ["G0 X1\nG0 X2", "G0 X1 ?", "G0 X\u00e9", "G1 " + "X-1 " * 30]:
        with pytest.raises(GrblProtocolError):
            grbl.send(bad)
    with pytest.raises(GrblProtocolError):
        grbl.move_to(feed_mm_s=10)
    with pytest.raises(GrblProtocolError):
        grbl.move_to(-1, feed_mm_s=0)


def test_link_lost_mid_command_fails_waiting_and_later_commands():
    with connect("fake://?speed=0&homed=1&disconnect_at=4") as controller:
        controller.command("G21")
        with pytest.raises(LinkLost):
            controller.command("G90", timeout_s=2.0)
        assert controller.link_lost
        with pytest.raises(LinkLost):
            controller.command("G21")
        with pytest.raises(LinkLost):
            controller.status()


def test_nothing_there_is_a_timeout():
    class Silent:
        def __init__(self, *args, **kwargs):
            self.timeout = kwargs.get("timeout", 0.05)

        in_waiting = 0

        def read(self, size):
            time.sleep(self.timeout)
            return b""

        def write(self, data):
            return len(data)

        def close(self):
            pass

    # Not `with`: entering a controller connects it, and connecting is what this test watches.
    controller = GrblController("silent://", banner_timeout_s=0.1, serial_factory=Silent)
    try:
        with pytest.raises(GrblTimeout, match="no GRBL answered"):
            controller.connect()
    finally:
        controller.close()


def test_unopenable_port_is_link_lost():
    with pytest.raises(LinkLost, match="cannot open"):
        GrblController("/dev/does-not-exist-palpate").connect()


def test_connect_without_a_banner_checks_grbl_is_there():
    """A board that does not reset when the port opens sends no banner: `?` proves it is GRBL."""

    def already_running(url, **kwargs):
        port = serial.serial_for_url("fake://?speed=0&homed=1", **kwargs)
        deadline = time.monotonic() + 1.0
        while b"Grbl" not in port.read(64) and time.monotonic() < deadline:
            pass
        return port

    controller = GrblController("board://", banner_timeout_s=0.1, serial_factory=already_running)
    try:
        info = controller.connect()  # not `with`, which would connect before the test does
        assert info.version == "1.1h" and info.build.version.startswith("1.1h")  # from $I
    finally:
        controller.close()


class _TcpBridge:
    """A tiny TCP server in front of one emulated board, for socket:// URLs."""

    def __init__(self) -> None:
        self.board = FakeGrbl(time_scale=0.0, homed=True)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.server.settimeout(2.0)
        try:
            conn, _ = self.server.accept()
        except OSError:
            return
        conn.settimeout(0.01)
        with conn:
            while not self._stop.is_set():
                data = self.board.read(4096, 0.005)
                if data:
                    conn.sendall(data)
                try:
                    received = conn.recv(4096)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not received:
                    return
                self.board.write(received)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2.0)
        self.server.close()
        self.board.close()


def test_socket_url():
    bridge = _TcpBridge()
    try:
        controller = GrblController(f"socket://127.0.0.1:{bridge.port}", banner_timeout_s=0.3)
        controller.connect()
        controller.move_to(-10, -20, -5, feed_mm_s=20)
        controller.sync()
        assert controller.status().mpos == (-10.0, -20.0, -5.0)
        controller.close()
    finally:
        bridge.close()


class _PtyBridge:
    """An emulated board behind a real pseudo-terminal, so it has a device path."""

    def __init__(self) -> None:
        self.board = FakeGrbl(time_scale=0.0, homed=True)
        self.master, slave = os.openpty()
        self.path = os.ttyname(slave)
        os.close(slave)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self) -> None:
        while not self._stop.is_set():
            data = self.board.read(4096, 0.005)
            if data:
                os.write(self.master, data)
            ready, _, _ = select.select([self.master], [], [], 0.005)
            if ready:
                try:
                    self.board.write(os.read(self.master, 4096))
                except OSError:
                    continue

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2.0)
        os.close(self.master)
        self.board.close()


@pytest.mark.parametrize("scheme", ["", "spy://"])
def test_device_path_and_spy_url(scheme, tmp_path):
    bridge = _PtyBridge()
    url = f"{scheme}{bridge.path}"
    if scheme:
        url += f"?file={tmp_path / 'spy.txt'}"
    try:
        controller = GrblController(url, banner_timeout_s=0.3)
        controller.connect()
        assert controller.command("G21").line == "G21"
        controller.close()
        if scheme:
            assert "G21" in (tmp_path / "spy.txt").read_text()
    finally:
        bridge.close()


def test_a_failed_connect_closes_the_port_and_stops_the_reader():
    controller = GrblController("fake://?speed=0&homed=1&version=1.0c", banner_timeout_s=1.0)
    with pytest.raises(GrblProtocolError, match=r"needs 1\.1"), controller:
        pass
    assert controller._port is None
    assert controller._reader is not None and not controller._reader.is_alive()


def test_startup_lines_are_part_of_the_reply(grbl):
    grbl.command("$N0=G21")
    assert grbl.command("$N").lines == ("$N0=G21", "$N1=")
    assert grbl.ignored_lines == 0
