"""`GrblController`: talk to a GRBL 1.1 board over any pyserial URL, with every wait bounded.

Lines are streamed by character counting; a reader thread hands what GRBL prints to `LineRouter`.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, Self, TextIO

import serial

from palpate.hardware.errors import (
    BoardReset,
    EnvelopeError,
    GrblAlarm,
    GrblProtocolError,
    GrblTimeout,
    LinkLost,
)
from palpate.hardware.grbl.lines import Status, identify, parse_build_info, parse_setting
from palpate.hardware.grbl.moves import Axes, Guard, QueueEnd, end_point, jog_line, move_line
from palpate.hardware.grbl.replies import FirmwareInfo, Pending, Reply, ResetReport
from palpate.hardware.grbl.router import LineRouter
from palpate.hardware.grbl.waits import HOLD_LIMIT_S, await_motion, hold_and_wait, wait_idle

__all__ = ["FirmwareInfo", "GrblController", "Pending", "Reply", "ResetReport"]

Point = tuple[float, float, float]

log = logging.getLogger(__name__)

RESET, STATUS, HOLD, RESUME, JOG_CANCEL = b"\x18", b"?", b"!", b"~", b"\x85"
_MAX_LINE = 79  # GRBL's 80-character line buffer, minus its terminator
_READ_TIMEOUT_S = 0.05
_GARBLED_TRIES = 3  # this many garbled reports in a row mean the link is bad, not unlucky
STATUS_ASK_S = 1.0  # GRBL answers '?' within ms; a reply this late is asked for again
# After ALARM:1/2 GRBL waits 500 ms (report.c) before it takes a reset; this bounds the wait.
RESET_INVITATION_S = 2.0


class GrblController:
    """A GRBL 1.1 board on a pyserial URL (device path, ``socket://``, ``spy://``, ``fake://``).

    A reader thread routes each line GRBL prints (`LineRouter`): status reports to `status`
    callers, ``ok`` and ``error:N`` to the oldest command waiting, ``ALARM:N`` to every waiting
    command at once, the banner as "the board has reset". Lines are streamed by character
    counting against the receive buffer ``$I`` reports.

    Use it as a context manager (connects on entry, closes on exit), or call `connect` and
    `close`. Positions are in mm and feeds in mm/s (converted to GRBL's mm/min on the wire).

    Args:
        url: Anything ``serial.serial_for_url`` opens.
        baudrate: Serial speed (GRBL 1.1 uses 115200).
        command_timeout_s: Default wait for an ``ok``, s.
        status_timeout_s: Default total wait for a status report, s: the ``?`` is sent again
            every ``status_ask_s`` meanwhile (a reply held up by a loaded host, a lost ``?``).
        status_ask_s: Wait for each ``?``'s report before asking again, s.
        banner_timeout_s: How long `connect` waits for the banner that follows opening the port
            (an Arduino resets when the port opens), s.
        wire_log: Where to write every line sent and received, with timestamps.
        serial_factory: Opens the port (``serial.serial_for_url`` or a test double).
        clock: Monotonic clock, s.
        guard: Says why a machine-frame target (mm) is not allowed, or returns ``None``;
            every `move_to` and `jog` target passes it before anything is sent.
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 115200,
        command_timeout_s: float = 5.0,
        status_timeout_s: float = 5.0,
        status_ask_s: float = STATUS_ASK_S,
        banner_timeout_s: float = 3.0,
        wire_log: TextIO | None = None,
        serial_factory: Callable[..., Any] = serial.serial_for_url,
        clock: Callable[[], float] = time.monotonic,
        guard: Guard | None = None,
    ) -> None:
        self.url = url
        self.guard = guard
        self._queue_end = QueueEnd()
        self.baudrate = baudrate
        self.command_timeout_s = command_timeout_s
        self.status_timeout_s, self.status_ask_s = status_timeout_s, status_ask_s
        self.banner_timeout_s = banner_timeout_s
        self._wire_log = wire_log
        self._serial_factory = serial_factory
        self._clock = clock
        self._port: Any = None
        self._reader: threading.Thread | None = None
        self._router = LineRouter(url, clock)
        self._send_lock = threading.Lock()
        self._port_lock = threading.Lock()
        self._log_lock = threading.Lock()
        self._rx_budget = 127
        self._closing = False
        self.info: FirmwareInfo | None = None
        self._t0 = clock()

    # ------------------------------------------------------------------ lifecycle

    def connect(self) -> FirmwareInfo:
        """Open the port, wait for the banner, and read ``$I`` and ``$$``.

        When no banner comes (a board that does not reset on open, a network link), a status
        request checks that GRBL is there; if it does not answer, a soft reset is tried.

        Raises:
            LinkLost: When the port cannot be opened.
            GrblTimeout: When nothing answers like GRBL.
            GrblProtocolError: When the firmware is not GRBL 1.1.
        """
        try:
            self._port = self._serial_factory(
                self.url, baudrate=self.baudrate, timeout=_READ_TIMEOUT_S, write_timeout=2.0
            )
        except (serial.SerialException, OSError, ValueError) as error:
            raise LinkLost(f"cannot open {self.url}: {_why_not_open(self.url, error)}") from error
        self._t0 = self._clock()
        with self._router.lock:
            self._router.awaiting_banner = True
        self._reader = threading.Thread(target=self._read_loop, name="grbl-reader", daemon=True)
        self._reader.start()
        try:
            if not self._wait_banner(0, self.banner_timeout_s):
                self._wake_up()
            reply = self.command("$I")
            build = parse_build_info(reply.lines)
            version, firmware = identify(
                self.url, self._router.banner, self._router.firmware, build, reply.lines
            )
            self._rx_budget = build.rx_buffer_size - 1
            self.info = FirmwareInfo(version, build, self.read_settings(), firmware)
        except BaseException:
            self.close()  # a half-made connection keeps neither the port nor the reader thread
            raise
        return self.info

    def _wake_up(self) -> None:
        with self._router.lock:
            self._router.awaiting_banner = False
        try:
            self.status(timeout_s=0.5)
            return
        except GrblTimeout:
            log.info("%s: no banner and no status report; trying a soft reset", self.url)
        try:
            self.soft_reset(timeout_s=self.banner_timeout_s)
        except GrblTimeout:
            raise GrblTimeout(f"no GRBL answered on {self.url}") from None

    def close(self) -> None:
        """Stop the reader thread and close the port (GRBL keeps its state)."""
        self._closing = True
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError) as error:
                log.debug("closing %s: %s", self.url, error)
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)
        with self._router.lock:
            self._router.fail_pending(LinkLost(f"{self.url} was closed"))
            self._router.changed.notify_all()

    def __enter__(self) -> Self:
        if self._port is None:
            self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ state

    @property
    def clock(self) -> Callable[[], float]:
        """The monotonic clock the controller times its waits with, s."""
        return self._clock

    @property
    def link_lost(self) -> bool:
        """Whether the serial link failed."""
        return self._router.link_error is not None

    @property
    def resetting(self) -> bool:
        """Whether GRBL is resetting (a reset was sent, or an alarm said one is under way)."""
        return self._router.awaiting_banner or self._router.reset_coming

    @property
    def critical_alarm(self) -> int | None:
        """The alarm (1 or 2) that locks GRBL until a soft reset, if one is active."""
        return self._router.critical_alarm

    @property
    def last_alarm(self) -> int | None:
        """The code of the latest ``ALARM:N`` GRBL printed."""
        return self._router.last_alarm

    @property
    def alarm_count(self) -> int:
        """How many ``ALARM:N`` lines GRBL printed since the connection was made."""
        return self._router.alarm_count

    @property
    def unexpected_resets(self) -> int:
        """How many times GRBL reset without being asked to."""
        return self._router.unexpected_resets

    @property
    def ignored_lines(self) -> int:
        """Lines from GRBL that were not understood or not expected."""
        return self._router.ignored_lines

    @property
    def last_status(self) -> Status | None:
        """The latest status report received."""
        return self._router.status

    @property
    def settings(self) -> dict[int, float]:
        """The ``$$`` settings read at connect (or by the last `read_settings`)."""
        return dict(self.info.settings) if self.info else {}

    # ------------------------------------------------------------------ sending

    def send(
        self, line: str, *, timeout_s: float | None = None, expects_reset: bool = False
    ) -> Pending:
        """Queue one line, waiting (at most ``timeout_s``) for room in GRBL's receive buffer.

        Args:
            line: One line of G-code or a ``$`` command, without newline.
            timeout_s: Longest wait for buffer room, s (default: the command timeout).
            expects_reset: The line makes GRBL reset after its ``ok`` (``$RST=``, ``$C`` off).

        Raises:
            GrblProtocolError: When the line is too long or has realtime or non-ASCII bytes.
            GrblAlarm: When GRBL is locked by a critical alarm (reset first).
            LinkLost: When the link is gone.
            GrblTimeout: When the buffer has no room in time.
        """
        payload = self._encode(line)
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        router = self._router
        with self._send_lock:
            with router.lock:
                if not router.wait(lambda: self._has_room(len(payload)), timeout_s):
                    raise GrblTimeout(f"GRBL's receive buffer stayed full; could not send {line!r}")
                pending = Pending(line, self._clock(), expects_reset=expects_reset)
                router.pending.append(pending)
                router.inflight += pending.size
            self._log_wire(">", line)
            self._write(payload)
        return pending

    def command(self, line: str, timeout_s: float | None = None, **kwargs: Any) -> Reply:
        """Send one line and wait for its ``ok``.

        Raises:
            GrblError: GRBL answered ``error:N``.
            GrblAlarm: An alarm came first.
            GrblTimeout: No answer within ``timeout_s``.
            BoardReset, LinkLost: The board reset or the link failed first.
        """
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        return self.send(line, timeout_s=timeout_s, **kwargs).result(timeout_s)

    def realtime(self, byte: bytes) -> None:
        """Send one realtime byte (``?``, ``!``, ``~``, 0x18, 0x85, overrides) past the queue."""
        if len(byte) != 1:
            raise GrblProtocolError(f"a realtime command is one byte, got {byte!r}")
        self._log_wire(">", repr(byte))
        self._write(byte)

    def _encode(self, line: str) -> bytes:
        if "\n" in line or "\r" in line:
            raise GrblProtocolError(f"one line at a time: {line!r}")
        if any(c in line for c in "?!~\x18") or not line.isascii():
            raise GrblProtocolError(f"line contains realtime or non-ASCII characters: {line!r}")
        if len(line.replace(" ", "")) > _MAX_LINE:
            raise GrblProtocolError(f"line longer than GRBL's {_MAX_LINE} characters: {line!r}")
        return line.encode("ascii") + b"\n"

    def _has_room(self, size: int) -> bool:
        """Whether ``size`` more bytes fit in GRBL's receive buffer (lock held).

        Raises whatever `_check_usable` raises when the board cannot take lines at all.
        """
        self._check_usable()
        return self._router.inflight + size <= self._rx_budget

    def _check_usable(self) -> None:
        """Raise unless a line may be sent now (lock held)."""
        router = self._router
        router.check_link()
        if self._port is None:
            raise LinkLost(f"{self.url} is not connected")
        if router.critical_alarm is not None:
            raise GrblAlarm(router.critical_alarm, "GRBL is locked until a soft reset")
        if router.awaiting_banner or router.reset_coming:
            raise BoardReset("GRBL is resetting; wait for its banner")

    def _write(self, data: bytes) -> None:
        port = self._port
        if port is None:
            raise LinkLost(f"{self.url} is not connected")
        try:
            with self._port_lock:
                port.write(data)
        except (serial.SerialException, OSError) as error:
            self._router.lost(error)
            raise LinkLost(f"writing to {self.url} failed: {error}") from error

    # ------------------------------------------------------------------ requests

    def status(self, timeout_s: float | None = None, *, alarms_seen: int | None = None) -> Status:
        """Ask for a status report and return the first one that arrives after the request.

        A report that is late (``status_ask_s``) is asked for again, and one garbled on the way
        (line noise) at once, until ``timeout_s`` has passed in all; three garbled in a row
        end the wait, naming what came.

        Args:
            timeout_s: Longest wait in all, s (default `status_timeout_s`).
            alarms_seen: Fail at once with `GrblAlarm` when GRBL prints an alarm beyond this
                many (`alarm_count`) before its report.

        Raises:
            GrblTimeout: No report in time (GRBL sends none while homing or locked by an alarm),
                or only garbled ones.
            GrblAlarm: An alarm came first (with ``alarms_seen``), or GRBL is locked by one
                until a soft reset (ALARM:1/2: it answers nothing then).
            LinkLost: The link is gone.
        """
        total_s = self.status_timeout_s if timeout_s is None else timeout_s
        router = self._router
        deadline = self._clock() + total_s
        asks = garbled_in_row = 0
        while asks == 0 or deadline - self._clock() > 0:
            with router.lock:
                router.check_link()
                if router.critical_alarm is not None:
                    # protocol.c's critical-event loop answers nothing but a reset.
                    code = router.critical_alarm
                    raise GrblAlarm(code, "GRBL is locked until a soft reset: no status report")
                seq, garbled = router.status_seq, router.ignored_lines
            self.realtime(STATUS)
            asks += 1

            def answered(seq: int = seq, garbled: int = garbled) -> bool:
                return (
                    router.status_seq != seq
                    or router.ignored_lines != garbled
                    or (alarms_seen is not None and router.alarm_count > alarms_seen)
                )

            with router.lock:
                router.wait(answered, max(min(self.status_ask_s, deadline - self._clock()), 0.0))
                if alarms_seen is not None and router.alarm_count > alarms_seen:
                    raise GrblAlarm(router.last_alarm or 0, "before GRBL's status report")
                if router.status_seq != seq:
                    assert router.status is not None
                    return router.status
                if router.critical_alarm is not None:
                    continue  # raised at the top
                if router.ignored_lines == garbled:
                    garbled_in_row = 0
                    log.warning(
                        "no status report within %g s; asking GRBL again", self.status_ask_s
                    )
                    continue
                garbled_in_row += 1
                if garbled_in_row >= _GARBLED_TRIES:
                    raise GrblTimeout(
                        f"no readable status report from GRBL: {garbled_in_row} garbled in a row, "
                        f"the last {router.last_ignored!a}"
                    )
            log.info("GRBL's status report was garbled; asking again")
        raise GrblTimeout(f"no status report from GRBL within {total_s:g} s ({asks} requests)")

    def wait_idle(self, timeout_s: float, poll_s: float = 0.02) -> Status:
        """Poll status until GRBL is Idle (`waits.wait_idle`)."""
        return wait_idle(self, timeout_s, poll_s)

    def sync(self, timeout_s: float | None = None, *, hold_limit_s: float = HOLD_LIMIT_S) -> Reply:
        """Wait until every queued move is done (``G4 P0.01`` is answered only then).

        GRBL may answer the line and report an alarm right after it (an alarm raised in the
        dwell's last step is reported at the next check, after the ``ok``); a status report
        after the ``ok`` comes after any such alarm (protocol.c handles alarms first), so the
        motion counts as done only once that report has come with no alarm before it. Past
        ``timeout_s`` an operator's feed hold or a slow override is waited for, at most
        ``hold_limit_s`` more (`waits.await_motion`).

        Raises:
            GrblAlarm: An alarm came before or right after the ``ok``.
            BoardReset: GRBL reset meanwhile.
            MotionHeld: The machine stayed held longer than ``hold_limit_s``.
            GrblTimeout: GRBL did not answer and is neither held nor moving.
        """
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        router = self._router
        with router.lock:
            alarms, resets = router.alarm_count, router.unexpected_resets
        pending = self.send("G4 P0.01", timeout_s=timeout_s)
        reply = await_motion(self, pending, timeout_s, hold_limit_s)
        self.status(alarms_seen=alarms)
        with router.lock:
            if router.unexpected_resets > resets:
                raise BoardReset("GRBL reset as the motion ended")
        return reply

    def unlock(self) -> Reply:
        """``$X``: leave the Alarm lock without homing."""
        return self.command("$X")

    def home(self, timeout_s: float = 120.0) -> Reply:
        """``$H``: run the homing cycle (GRBL answers only when it is done)."""
        return self.command("$H", timeout_s)

    def read_settings(self) -> dict[int, float]:
        """``$$``: read every setting, and keep them in `settings`."""
        values = dict(
            parse_setting(line) for line in self.command("$$").lines if line.startswith("$")
        )
        with self._router.lock:
            self._router.inches = bool(values.get(13, 0))
            if self.info is not None:
                self.info = FirmwareInfo(
                    self.info.version, self.info.build, values, self.info.firmware
                )
        return values

    def restore_defaults(self, what: str = "$", timeout_s: float | None = None) -> ResetReport:
        """``$RST=$`` (settings), ``#`` (offsets) or ``*`` (both); GRBL resets after its ``ok``."""
        if what not in ("$", "#", "*"):
            raise GrblProtocolError(f"$RST= takes $, # or *, got {what!r}")
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        start = self._clock()
        seq = self._router.banner_seq
        self.command(f"$RST={what}", timeout_s, expects_reset=True)
        if not self._wait_banner(seq, timeout_s):
            raise GrblTimeout(f"GRBL did not restart within {timeout_s:g} s after $RST={what}")
        self.read_settings()
        return ResetReport(self._router.reset_alarm, self._router.banner, self._clock() - start)

    def soft_reset(self, timeout_s: float | None = None) -> ResetReport:
        """Send 0x18 and wait for the banner; every command still waiting fails with `BoardReset`.

        Whatever GRBL prints before the banner (a stray ``ok`` of the interrupted line) is
        discarded; an ``ALARM:3`` (reset while moving) is reported in the result. After a
        locking alarm (hard or soft limit) GRBL drops a reset that comes before its
        ``[MSG:Reset to continue]`` (it prints it about 500 ms after the alarm), so the reset
        waits for that message first, at most `RESET_INVITATION_S`.

        Raises:
            GrblTimeout: No banner within ``timeout_s``.
            LinkLost: The link is gone.
        """
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        start = self._clock()
        router = self._router
        if not router.await_reset_invitation(RESET_INVITATION_S):
            log.warning("GRBL did not say 'Reset to continue' within %g s", RESET_INVITATION_S)
        with router.lock:
            seq = router.banner_seq
            # After ALARM:3 (a reset from elsewhere) GRBL is restarting already: a second
            # reset byte would reset it again after its banner.
            under_way = router.reset_coming
            router.awaiting_banner, router.reset_coming = True, False
            router.reset_alarm = router.last_alarm if under_way else None
            router.fail_pending(BoardReset("GRBL was soft-reset before it answered"))
        if not under_way:
            self.realtime(RESET)
        if not self._wait_banner(seq, timeout_s):
            raise GrblTimeout(f"no banner within {timeout_s:g} s of a soft reset")
        return ResetReport(router.reset_alarm, router.banner, self._clock() - start)

    def feed_hold(self) -> None:
        """``!``: decelerate to a stop and hold (a jog is cancelled instead)."""
        self._queue_end.forget()
        self.realtime(HOLD)

    def cycle_start(self) -> None:
        """``~``: resume after a hold."""
        self.realtime(RESUME)

    def jog_cancel(self) -> None:
        """0x85: stop a jog and flush the jog moves."""
        self._queue_end.forget()
        self.realtime(JOG_CANCEL)

    def hold_and_wait(self, timeout_s: float) -> Status:
        """Feed hold, then wait until the machine has stopped (`waits.hold_and_wait`)."""
        return hold_and_wait(self, timeout_s)

    def move_to(
        self,
        x: float | None = None,
        y: float | None = None,
        z: float | None = None,
        feed_mm_s: float | None = None,
        *,
        machine: bool = True,
        timeout_s: float | None = None,
    ) -> Reply:
        """Queue a straight move (``G1`` at ``feed_mm_s``, or ``G0`` without a feed).

        Returns once GRBL has planned the move, not when it is done (see `sync`).

        Args:
            x: Target x, mm; ``None`` leaves the axis where it is.
            y: Target y, mm; ``None`` leaves the axis where it is.
            z: Target z, mm; ``None`` leaves the axis where it is.
            feed_mm_s: Feed, mm/s; ``None`` for a rapid move.
            machine: Target in machine coordinates (``G53``) rather than the work frame.
            timeout_s: Wait for the ``ok``, s.

        Raises:
            EnvelopeError: The target does not pass `guard` (nothing was sent).
        """
        axes = (x, y, z)
        line = move_line(axes, feed_mm_s, machine)
        target = self._guarded(axes, machine=machine, incremental=False)
        return self._moved(self.command(line, timeout_s), target)

    def jog(
        self,
        x: float | None = None,
        y: float | None = None,
        z: float | None = None,
        *,
        feed_mm_s: float,
        incremental: bool = False,
        machine: bool = False,
    ) -> Reply:
        """``$J=``: jog; GRBL answers G-code with ``error:9`` until the jog ends or is cancelled.

        Raises:
            EnvelopeError: The jog's end does not pass `guard` (nothing was sent).
        """
        axes = (x, y, z)
        line = jog_line(axes, feed_mm_s, incremental, machine)
        target = self._guarded(axes, machine=machine, incremental=incremental)
        return self._moved(self.command(line), target)

    def _guarded(self, axes: Axes, *, machine: bool, incremental: bool) -> Point | None:
        """Where a move ends (machine frame), checked by `guard`; ``None`` without a guard."""
        if self.guard is None:
            return None
        needs_start = incremental or None in axes
        start = self._queue_end.get(self._marks()) if needs_start else (0.0, 0.0, 0.0)
        if start is None:
            start = self.status().mpos
        wco = None
        if not (machine or incremental):
            self.status()  # a fresh report, so that the offset is the one in effect
            wco = self._router.wco
        if start is None:
            raise GrblProtocolError("GRBL's status report has no machine position")
        target = end_point(axes, start, machine=machine, incremental=incremental, wco=wco)
        problem = self.guard(target)
        if problem is not None:
            raise EnvelopeError(f"motion target refused: {problem}")
        return target

    def _moved(self, reply: Reply, target: Point | None) -> Reply:
        self._queue_end.set(target, self._marks())
        return reply

    def _marks(self) -> tuple[int, int]:
        """What makes a remembered queue end stale: an alarm or a reset since."""
        with self._router.lock:
            return (self._router.alarm_count, self._router.banner_seq)

    # ------------------------------------------------------------------ reader thread

    def _read_loop(self) -> None:
        try:
            self._read_lines()
        except Exception as error:
            # A dead reader would leave every later command waiting for an answer that never
            # comes: fail them (and every later one) with what went wrong instead.
            if not self._closing:
                log.error("GRBL reader thread failed: %r", error)
                self._router.lost(RuntimeError(f"the reader thread failed: {error!r}"))

    def _read_lines(self) -> None:
        buffer = bytearray()
        while not self._closing:
            port = self._port
            if port is None:
                return
            try:
                chunk = port.read(max(1, port.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as error:
                if not self._closing:
                    self._router.lost(error)
                return
            if not chunk:
                continue
            buffer += chunk
            while b"\n" in buffer:
                raw, _, rest = buffer.partition(b"\n")
                buffer = bytearray(rest)
                raw = raw.rstrip(b"\r")
                # Line noise is logged as the bytes that came (\xNN), so the log stays ASCII.
                self._log_wire("<", raw.decode("ascii", errors="backslashreplace"))
                self._router.route(raw.decode("ascii", errors="replace"))

    def _wait_banner(self, seq: int, timeout_s: float) -> bool:
        with self._router.lock:
            return self._router.wait(lambda: self._router.banner_seq != seq, timeout_s)

    def _log_wire(self, direction: str, text: str) -> None:
        if self._wire_log is None:
            return
        with self._log_lock:
            self._wire_log.write(f"{self._clock() - self._t0:10.4f} {direction} {text}\n")
            self._wire_log.flush()


def _why_not_open(url: str, error: BaseException) -> str:
    """Why ``url`` did not open, without the repetitions of its name in pyserial's text."""
    number = getattr(error, "errno", None)
    if isinstance(number, int) and number > 0:
        return os.strerror(number)
    text = str(error).replace(f" in {url!r}", "")
    head, sep, tail = text.partition(f"{url}: ")
    if sep and head.lower() in ("could not open port ", ""):
        text = tail
    return text
