import time

import pytest
import serial

import palpate.hardware  # noqa: F401 - registers fake://
from palpate.hardware.emulator.board import Faults
from palpate.hardware.emulator.protocol_fake import board_options


def test_options_are_parsed():
    options = board_options(
        "fake://?speed=0.5&homed=1&alarm_at=12&alarm_code=2&stall_at=3&garbage_at=4,9"
        "&disconnect_at=20&seed=3&set=20:0&set=130:500&rx_buffer=64&version=1.1f"
    )
    assert options["time_scale"] == 0.5 and options["homed"] is True
    assert options["faults"] == Faults(12, 2, 3, (4, 9), 20, 3)
    assert options["settings"] == {20: 0.0, 130: 500.0}
    assert options["rx_buffer_size"] == 64 and options["version"] == "1.1f"
    assert board_options("fake://")["faults"] == Faults()


@pytest.mark.parametrize("url", ["fake://?colour=red", "fake://?speed=fast", "loop://"])
def test_bad_urls_are_serial_exceptions(url):
    with pytest.raises(serial.SerialException):
        board_options(url)


def test_serial_for_url_opens_a_fresh_board_each_time():
    with serial.serial_for_url("fake://?speed=0&set=130:500", timeout=0.5) as first:
        assert b"Grbl 1.1h" in first.read(60)
        first.write(b"$X\n$130=300\n")
        time.sleep(0.05)
        first.reset_input_buffer()
        assert first.in_waiting == 0
        assert first.board.settings[130] == 300
    with serial.serial_for_url("fake://?speed=0&set=130:500", timeout=0.5) as second:
        assert second.board.settings[130] == 500  # a new board: power-up state


def test_read_honours_the_port_timeout():
    with serial.serial_for_url("fake://?speed=0", timeout=0.1) as port:
        port.read(200)  # the banner and the lock message
        start = time.monotonic()
        assert port.read(10) == b""
        assert 0.08 < time.monotonic() - start < 1.0


def test_a_cut_link_raises_serial_exceptions():
    with serial.serial_for_url("fake://?speed=0&disconnect_at=1", timeout=0.1) as port:
        port.write(b"G21\n")
        assert port.board.wait_until(lambda b: b.disconnected, 10.0)
        with pytest.raises(serial.SerialException):
            port.read(1)
        with pytest.raises(serial.SerialException):
            port.write(b"?")
