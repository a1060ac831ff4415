"""What the GRBL controller hands back: replies to lines, reset reports, the board found at connect.

`Pending` is a line sent and not yet answered; the reader thread resolves it, its sender waits.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from palpate.hardware.errors import GrblTimeout
from palpate.hardware.grbl.lines import BuildInfo
from palpate.hardware.interrupts import wait_event

__all__ = ["FirmwareInfo", "Pending", "Reply", "ResetReport"]


@dataclass(frozen=True)
class Reply:
    """GRBL's answer to one line.

    Attributes:
        line: The line as sent.
        lines: What GRBL printed for it before its ``ok`` (``$$`` settings, ``[VER:...]`` ...).
        elapsed_s: Time from sending to the ``ok``, s.
    """

    line: str
    lines: tuple[str, ...]
    elapsed_s: float


@dataclass(frozen=True)
class ResetReport:
    """What happened during a soft reset.

    Attributes:
        alarm: The alarm GRBL raised as it reset (3: reset while moving, 6: while homing), or
            ``None`` when the machine was at rest.
        banner: The version in the banner that ended the reset.
        elapsed_s: Time from the reset byte to the banner, s.
    """

    alarm: int | None
    banner: str
    elapsed_s: float


@dataclass(frozen=True)
class FirmwareInfo:
    """The board as found at connect.

    Attributes:
        version: Firmware version, e.g. ``"1.1h"``: from the banner, or from ``$I`` when the
            port opened without a reset (no banner).
        build: ``$I`` build information.
        settings: ``$$`` settings by number.
        firmware: ``"Grbl"`` or ``"grblHAL"``.
    """

    version: str
    build: BuildInfo
    settings: dict[int, float]
    firmware: str = "Grbl"


class Pending:
    """A line sent to GRBL and not yet answered."""

    def __init__(self, line: str, sent_s: float, *, expects_reset: bool = False) -> None:
        self.line = line
        self.size = len(line) + 1
        self.sent_s = sent_s
        self.expects_reset = expects_reset
        self.lines: list[str] = []
        self._done = threading.Event()
        self._error: BaseException | None = None
        self._elapsed_s = 0.0

    @property
    def done(self) -> bool:
        """Whether GRBL answered (or the command failed)."""
        return self._done.is_set()

    def resolve(self, now_s: float, error: BaseException | None = None) -> None:
        """Record the answer (or the failure) and wake the waiter."""
        if not self._done.is_set():
            self._error, self._elapsed_s = error, now_s - self.sent_s
            self._done.set()

    def result(self, timeout_s: float) -> Reply:
        """Wait up to ``timeout_s`` for the answer.

        Raises:
            GrblTimeout: When GRBL did not answer in time.
            GrblError, GrblAlarm, BoardReset, LinkLost: When the command failed.
        """
        if not wait_event(self._done, timeout_s):
            raise GrblTimeout(f"GRBL did not answer {self.line!r} within {timeout_s:g} s")
        if self._error is not None:
            raise self._error
        return Reply(self.line, tuple(self.lines), self._elapsed_s)
