"""The GRBL controller's reader side: what each line GRBL prints means, and who waits for it.

`LineRouter` holds what the reader thread learns (answers, banner, status, alarms) under one lock.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections import deque
from collections.abc import Callable

from palpate.explore.errors import RigError
from palpate.hardware.codes import RESETTING_ALARMS, critical_alarms
from palpate.hardware.errors import (
    BoardReset,
    GrblAlarm,
    GrblError,
    GrblProtocolError,
    LinkLost,
)
from palpate.hardware.grbl.lines import (
    Status,
    answer_code,
    banner_firmware,
    banner_version,
    classify,
    parse_status,
)
from palpate.hardware.grbl.replies import Pending
from palpate.hardware.interrupts import sliced

__all__ = ["LineRouter"]

log = logging.getLogger("palpate.hardware.grbl.controller")
_LOCKED_OUT = 9  # error:9, G-code locked out during an alarm (or a jog)


class LineRouter:
    """Routes each line GRBL prints and keeps what it says, for the threads that wait on it.

    Status reports go to `status` waiters, ``ok`` and ``error:N`` to the oldest command waiting,
    ``ALARM:N`` to every waiting command at once, the banner means "the board has reset" (what
    came before it is discarded), ``[MSG:...]`` goes to the log. Every attribute is read and
    written under `lock`; `changed` is notified after every line.

    Args:
        url: The port, for messages.
        clock: Monotonic clock, s.
    """

    def __init__(self, url: str, clock: Callable[[], float]) -> None:
        self.url = url
        self._clock = clock
        self.lock = threading.Lock()
        self.changed = threading.Condition(self.lock)
        self.pending: deque[Pending] = deque()
        self.inflight = 0
        self.link_error: BaseException | None = None
        self.awaiting_banner = False
        self.reset_coming = False
        self.banner_seq = 0
        self.banner = ""
        self.reset_alarm: int | None = None
        self.status: Status | None = None
        self.status_seq = 0
        self.wco: tuple[float, float, float] | None = None
        self.overrides: tuple[int, int, int] | None = None
        self.inches = False
        self.firmware = "Grbl"
        self.critical_alarm: int | None = None
        self.reset_invited = False
        self.last_alarm: int | None = None
        # An alarm no waiting command received (its line had been answered): the error:9 that
        # the next line then gets (G-code locked out) is reported as this alarm.
        self.unheard_alarm: int | None = None
        self.alarm_count = 0
        self.unexpected_resets = 0
        self.ignored_lines = 0
        self.last_ignored = ""  # the latest line not understood (a garbled report, noise)

    # ------------------------------------------------------------------ waiting

    def wait(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (lock held) until ``done()`` or ``timeout_s`` passes; return ``done()``.

        Raises:
            LinkLost: The link failed meanwhile.
        """
        deadline = self._clock() + timeout_s
        while not done():
            self.check_link()
            remaining = deadline - self._clock()
            if remaining <= 0:
                return False
            self.changed.wait(sliced(remaining))
        return True

    def await_reset_invitation(self, limit_s: float) -> bool:
        """Wait (at most ``limit_s``) until a locked GRBL takes a reset; return whether it does.

        After ALARM:1/2 GRBL drops a reset that comes before ``[MSG:Reset to continue]``, which
        it prints about 500 ms after the alarm (report.c, protocol.c). Unlocked: at once.
        """
        with self.lock:
            return self.wait(lambda: self.critical_alarm is None or self.reset_invited, limit_s)

    def check_link(self) -> None:
        """Raise `LinkLost` if the link failed (lock held)."""
        if self.link_error is not None:
            raise LinkLost(f"the link to {self.url} is lost: {self.link_error}")

    def fail_pending(self, error: BaseException) -> None:
        """Fail every command still waiting with ``error`` (lock held)."""
        now = self._clock()
        while self.pending:
            self.pending.popleft().resolve(now, error)
        self.inflight = 0

    def lost(self, error: BaseException) -> None:
        """The link failed: every waiting command and every later one gets `LinkLost`."""
        with self.lock:
            if self.link_error is None:
                self.link_error = error
                # Waiting callers get LinkLost; say it louder only if nobody is waiting.
                level = logging.INFO if self.pending else logging.WARNING
                log.log(level, "link to %s lost: %s", self.url, error)
            self.fail_pending(LinkLost(f"the link to {self.url} is lost: {error}"))
            self.changed.notify_all()

    # ------------------------------------------------------------------ routing

    def route(self, line: str) -> None:
        """Act on one line GRBL printed (reader thread)."""
        kind = classify(line)
        now = self._clock()
        with self.lock:
            handler = getattr(self, f"_on_{kind}")
            handler(line, now)
            self.changed.notify_all()

    def _ignored(self, line: str) -> None:
        self.ignored_lines += 1
        self.last_ignored = line

    def _on_empty(self, line: str, now: float) -> None:
        """GRBL prints an empty line before its banner."""

    def _on_ok(self, line: str, now: float) -> None:
        self._answer(line, now, None)

    def _on_error(self, line: str, now: float) -> None:
        self._answer(line, now, answer_code(line))

    def _answer(self, line: str, now: float, code: int | None) -> None:
        if self.awaiting_banner or self.reset_coming:
            log.debug("discarded %r received before GRBL's banner", line)
            return
        if not self.pending:
            log.warning("ignored %r from GRBL: no command was waiting for an answer", line)
            self._ignored(line)
            return
        pending = self.pending.popleft()
        self.inflight -= pending.size
        if pending.expects_reset and code is None:
            self.awaiting_banner = True
        if code is None and pending.line.startswith(("$X", "$H")):
            self.unheard_alarm = None  # unlocked: a later error:9 is a jog's
        pending.resolve(now, None if code is None else self._refusal(code, pending.line))

    def _refusal(self, code: int, line: str) -> RigError:
        """The error a command answered ``error:code`` fails with."""
        if code == _LOCKED_OUT and self.unheard_alarm is not None:
            alarm, self.unheard_alarm = self.unheard_alarm, None
            return GrblAlarm(alarm, f"GRBL then refused {line!r}")
        return GrblError(code, line)

    def _on_alarm(self, line: str, now: float) -> None:
        code = answer_code(line)
        self.last_alarm = code
        self.alarm_count += 1
        if code in critical_alarms(self.firmware):
            self.critical_alarm, self.reset_invited = code, False
        if self.awaiting_banner:
            self.reset_alarm = code
        elif code in RESETTING_ALARMS:
            self.reset_coming = True  # somebody else reset it: its stray "ok" and banner follow
        level = logging.INFO if self.pending or self.awaiting_banner else logging.WARNING
        log.log(level, "GRBL ALARM:%d", code)
        self.unheard_alarm = None if self.pending else code
        self.fail_pending(GrblAlarm(code))

    def _on_status(self, line: str, now: float) -> None:
        try:
            report = parse_status(line, wco=self.wco, inches=self.inches, received_s=now)
        except GrblProtocolError as error:
            log.warning("%s", error)
            self._ignored(line)
            return
        self.wco = report.wco
        if report.overrides is None and self.overrides is not None:
            # GRBL sends Ov only every 10-20 reports; it stays in effect meanwhile.
            report = dataclasses.replace(report, overrides=self.overrides)
        self.overrides = report.overrides
        self.status = report
        self.status_seq += 1

    def _on_banner(self, line: str, now: float) -> None:
        if not self.awaiting_banner:
            self.unexpected_resets += 1
            level = logging.INFO if self.pending else logging.WARNING
            log.log(level, "GRBL reset by itself (banner %r); waiting commands fail", line)
            self.fail_pending(BoardReset("GRBL reset before it answered"))
        self.awaiting_banner = self.reset_coming = False
        self.critical_alarm = self.unheard_alarm = None
        self.wco = self.overrides = None
        self.banner = banner_version(line)
        self.firmware = banner_firmware(line)
        self.banner_seq += 1

    def _on_message(self, line: str, now: float) -> None:
        log.info("GRBL %s", line)
        if "reset to continue" in line.lower() and self.last_alarm is not None:
            # GRBL takes a reset only from here on (it drops one sent before: protocol.c).
            self.reset_invited = True
            if self.critical_alarm is None:
                self.critical_alarm = self.last_alarm
        if self.pending:
            self.pending[0].lines.append(line)

    def _on_feedback(self, line: str, now: float) -> None:
        if self.pending:
            self.pending[0].lines.append(line)

    _on_setting = _on_feedback

    def _on_startup(self, line: str, now: float) -> None:
        log.info("GRBL ran a startup line: %s", line)

    def _on_unknown(self, line: str, now: float) -> None:
        log.warning("ignored unrecognised line from GRBL: %r", line)
        self._ignored(line)
