"""pyserial URL handler ``fake://``: opening it powers on a `FakeGrbl` behind a serial port.

Registered by importing `hardware`; the URL's query string configures the board (`board_options`).
"""

from __future__ import annotations

import dataclasses
import time
import urllib.parse
from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from palpate.hardware.emulator.board import FakeGrbl, Faults, LinkDown

__all__ = ["Serial", "board_options", "without_faults"]

_INT_OPTIONS = ("alarm_at", "alarm_code", "stall_at", "disconnect_at", "reset_at", "seed")


def board_options(url: str) -> dict[str, Any]:
    """Return the `FakeGrbl` keyword arguments a ``fake://`` URL asks for.

    ``serial.serial_for_url("fake://?speed=0&alarm_at=12")`` opens a fresh board at power-up
    every time. Options (query string, all optional):

    - ``speed``: factor on the time motion, dwells and homing take (1 = real time, 0.1 = ten
      times faster, 0 = instantaneous); default 1.
    - ``homed``: 1 to start Idle at the home position instead of GRBL's power-up alarm lock.
    - ``power_up``: ``locked`` (default), ``unlocked`` (``$X`` sent after power-up) or
      ``homing_late`` (``$22=1`` written after power-up): Idle, never homed (`FakeGrbl`).
    - ``alarm_at``, ``alarm_code``: raise ``ALARM:alarm_code`` (default 1) while line N runs.
    - ``stall_at``: line N is never answered (realtime bytes still work; a reset ends it).
    - ``garbage_at``: comma-separated lines before whose answer a line of noise is sent.
    - ``disconnect_at``: the link drops when line N arrives.
    - ``reset_at``: a reset byte reaches the board halfway along line N's move (``ALARM:3``).
    - ``bad_status_at``: comma-separated status reports (1-based) garbled by line noise.
    - ``status_delay_at``, ``status_delay_s``: these status reports (1-based) reach the host
      ``status_delay_s`` late (default 1.3 s, real time), as from a loaded host.
    - ``seed``: seed of the noise bytes.
    - ``set``: a setting override ``NUMBER:VALUE``, repeatable (``set=20:0&set=130:500``).
    - ``rx_buffer``, ``planner_blocks``, ``version``, ``boot_s``: the board's build.
    - ``firmware``: ``grbl`` (default) or ``grblhal`` (its banner, ``$I`` and alarms).
    - ``banner``: 0 for a board that does not reset (nor print its banner) as the port opens.

    Lines are numbered from 1 in the order the board parses them, empty lines included.

    Raises:
        SerialException: When the URL is not ``fake://`` or an option is unknown or malformed.
    """
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "fake":
        raise SerialException(f"expected a fake://[?option=value...] URL, got {url!r}")
    options: dict[str, Any] = {}
    faults: dict[str, Any] = {}
    try:
        for key, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items():
            _apply_option(key, values, options, faults)
    except ValueError as error:
        raise SerialException(f"bad fake:// option in {url!r}: {error}") from None
    options["faults"] = Faults(**faults)
    return options


def without_faults(url: str) -> str:
    """``url`` with the fault-injection options left out (any other URL unchanged).

    A command that continues a run on the emulator must not inject the same fault again.
    """
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "fake":
        return url
    faults = {f.name for f in dataclasses.fields(Faults)}
    query = urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
    kept = [(key, value) for key, value in query if key not in faults]
    query_text = urllib.parse.urlencode(kept, safe=",:")
    return url.partition("?")[0] + (f"?{query_text}" if query_text else "")


def _apply_option(key: str, values: list[str], options: dict, faults: dict) -> None:
    value = values[-1]
    if key == "speed":
        options["time_scale"] = float(value)
    elif key == "homed":
        options["homed"] = value not in ("0", "false", "no", "")
    elif key == "power_up":
        options["power_up"] = value
    elif key in _INT_OPTIONS:
        faults[key] = int(value)
    elif key == "status_delay_s":
        faults[key] = float(value)
    elif key in ("garbage_at", "bad_status_at", "status_delay_at"):
        faults[key] = tuple(int(v) for v in ",".join(values).split(",") if v)
    elif key == "set":
        settings = options.setdefault("settings", {})
        for item in values:
            number, _, setting = item.partition(":")
            settings[int(number)] = float(setting)
    elif key == "rx_buffer":
        options["rx_buffer_size"] = int(value)
    elif key == "planner_blocks":
        options["planner_blocks"] = int(value)
    elif key == "version":
        options["version"] = value
    elif key == "boot_s":
        options["boot_s"] = float(value)
    elif key == "firmware":
        options["firmware"] = value
    elif key == "banner":
        options["banner_on_open"] = value not in ("0", "false", "no", "")
    else:
        raise ValueError(f"unknown option {key!r}")


class Serial(SerialBase):
    """A serial port whose other end is an emulated GRBL board (`board`)."""

    is_open: bool  # SerialBase's; pyserial ships no types

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.board: FakeGrbl | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        """Power on a fresh board as described by the URL."""
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self.board = FakeGrbl(**board_options(self.portstr))
        self.is_open = True

    def close(self) -> None:
        """Power the board off."""
        if self.board is not None:
            self.board.close()
        self.is_open = False

    def _board(self) -> FakeGrbl:
        if not self.is_open or self.board is None:
            raise PortNotOpenError()
        return self.board

    def _reconfigure_port(self, *args: Any, **kwargs: Any) -> None:
        """Baud rate and framing mean nothing to the emulator."""

    @property
    def in_waiting(self) -> int:
        """Bytes received and not read yet."""
        try:
            return self._board().in_waiting
        except LinkDown as error:
            raise SerialException(str(error)) from None

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most the port timeout for all of them."""
        try:
            return self._board().read(size, self._timeout)
        except LinkDown as error:
            raise SerialException(
                f"device reports readiness to read but returned no data ({error})"
            ) from None

    def write(self, data: bytes) -> int:
        """Send bytes to the board."""
        try:
            return self._board().write(bytes(data))
        except LinkDown as error:
            raise SerialException(f"write failed: {error}") from None

    def flush(self) -> None:
        """Bytes reach the emulator at once; nothing to wait for."""

    def reset_input_buffer(self) -> None:
        """Drop bytes received and not read."""
        self._board().discard_output()

    def reset_output_buffer(self) -> None:
        """Nothing is ever buffered on the way out."""

    def cancel_read(self) -> None:
        """Unblocking a read is done by closing the board; a short wait suffices here."""
        time.sleep(0)

    def _update_dtr_state(self) -> None:
        """DTR does not reset the emulated board (a real Arduino resets when DTR rises)."""

    def _update_rts_state(self) -> None:
        """RTS is not wired on the emulated board."""

    def _update_break_state(self) -> None:
        """Break conditions are not modelled."""

    @property
    def cts(self) -> bool:
        """Clear To Send is always asserted."""
        return True

    @property
    def dsr(self) -> bool:
        """Data Set Ready is always asserted."""
        return True

    @property
    def ri(self) -> bool:
        """Ring Indicator is never asserted."""
        return False

    @property
    def cd(self) -> bool:
        """Carrier Detect is always asserted."""
        return True
