"""`Wire`: the host end of an emulated serial line, line by line (emulator and driver tests).

A test holds one with ``with Wire(...) as w:``, which powers the board off however the test ends
(as ``with connect(...) as controller:`` does for a driver on ``fake://``, and a rig's own
``with``).
"""

from __future__ import annotations

import time

from palpate.hardware.emulator.board import FakeGrbl


class Wire:
    """The host end of an emulated serial line, line by line; ``with`` closes the board."""

    def __init__(self, **options) -> None:
        self.board = FakeGrbl(**options)
        self._buffer = b""

    def __enter__(self) -> Wire:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def send(self, text: str | bytes) -> None:
        self.board.write(text.encode() if isinstance(text, str) else text)

    def line(self, timeout: float = 2.0) -> str:
        deadline = time.monotonic() + timeout
        while b"\n" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no line; got {self._buffer!r}")
            self._buffer += self.board.read(1, remaining)
        raw, _, self._buffer = self._buffer.partition(b"\n")
        return raw.rstrip(b"\r").decode("ascii", errors="replace")

    def until(self, wanted: str, timeout: float = 2.0) -> list[str]:
        """Lines up to and including the first that starts with ``wanted``."""
        seen = []
        while True:
            seen.append(self.line(timeout))
            if seen[-1].startswith(wanted):
                return seen

    def ask(self, text: str, timeout: float = 2.0) -> list[str]:
        """Send one line; return what GRBL printed up to its ok/error (inclusive)."""
        self.send(text + "\n")
        seen = []
        while True:
            seen.append(self.line(timeout))
            if seen[-1] == "ok" or seen[-1].startswith(("error:", "ALARM:")):
                return seen

    def status(self) -> str:
        self.send(b"?")
        return self.until("<")[-1]

    def quiet(self, wait: float = 0.1) -> bytes:
        """Whatever arrives within ``wait`` s."""
        time.sleep(wait)
        return self._buffer + self.board.read(self.board.in_waiting, 0)

    def close(self) -> None:
        self.board.close()
