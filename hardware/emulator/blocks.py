"""The machine side of the emulated board's G-code: queue moves, dwell, store offsets, pause, stop.

`BlockMachine` is the part of `FakeGrbl` that carries out what `GcodeInterpreter` asks of a block.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from palpate.hardware.emulator.interpreter import Effects, GcodeInterpreter
from palpate.hardware.emulator.motion import Motion
from palpate.hardware.emulator.report import StatusReport
from palpate.hardware.emulator.settings import Eeprom
from palpate.hardware.motion import Move

__all__ = ["DWELL_STEP_S", "BlockMachine", "Busy", "never", "nothing"]

# GRBL dwells in steps of DWELL_TIME_STEP (config.h: 50 ms) and checks realtime commands before
# each step, not after the last one (nuts_bolts.c, delay_sec): G4 P0.01 takes 50 ms.
DWELL_STEP_S = 0.05


@dataclass
class Busy:
    """The line being executed while it waits (planner room, motion done, dwell, homing)."""

    ready: Callable[[float], bool]
    finish: Callable[[float], None]
    kind: str
    deadline: float | None = None


def never(_now: float) -> bool:
    """A wait that never ends by itself."""
    return False


def nothing(_now: float) -> None:
    """Nothing more to do."""
    return None


class BlockMachine:
    """What a G-code block does to the machine once it is parsed (GRBL's mc_* calls).

    Mixed into `FakeGrbl`, whose state it shares: the motion, the waiting line (``_busy``), the
    interpreter, the EEPROM and the status report; the firmware thread runs it, lock held. It
    calls back `FakeGrbl`'s ``emit``, ``time_scale``, ``_clock``, ``_feed_hold``,
    ``_raise_alarm`` and ``_answered`` (an alarm held back until the line's ``ok``).
    """

    state: str
    targets: list[np.ndarray]
    dwell_time_s: float
    planner_blocks: int
    _busy: Busy | None
    _critical: bool
    _soft_limit: bool
    _motion: Motion
    _gcode: GcodeInterpreter
    _eeprom: Eeprom
    _report: StatusReport
    # Supplied by `FakeGrbl` and its `SerialLine` (annotations only: nothing here shadows them).
    time_scale: float
    _clock: Callable[[], float]
    emit: Callable[[str], None]
    _feed_hold: Callable[[float], None]
    _raise_alarm: Callable[[int], None]
    _answered: Callable[[], None]

    def _answer_later(
        self,
        ready: Callable[[float], bool],
        kind: str,
        then: Callable[[float], None] = nothing,
        deadline: float | None = None,
    ) -> Busy:
        """The line waits until ``ready``; then ``then`` runs and GRBL answers ``ok``."""

        def finish(now: float) -> None:
            then(now)
            if self._busy is None and not self._critical:
                self.emit("ok")
                self._answered()

        self._busy = Busy(ready, finish, kind, deadline)
        return self._busy

    def _execute_gcode(self, line: str, number: int, *, jog: bool = False) -> int | None:
        """Interpret one block, then carry out what it asks of the machine."""
        effects = self._gcode.execute(line, number, jog=jog)
        if effects.offsets_changed:
            self._report.refresh_wco()
        if jog:
            return self._start_jog(effects.moves)
        return self._carry_out(effects)

    def _carry_out(self, effects: Effects) -> int | None:
        """The machine side of a block; return its status, or ``None`` when it answers later."""
        if effects.dwell_s is not None:
            return self._dwell(effects.dwell_s)
        if effects.store is not None:
            self._store_coordinates(*effects.store)
            return None
        status = self._queue(effects.moves, effects.beyond_travel)
        if status != 0 or effects.flow is None:
            return status
        self._program_flow(effects.flow)
        return None

    def _planner_room(self) -> bool:
        return self._motion.queued() < self.planner_blocks - 1

    def _motion_done(self) -> bool:
        return self._motion.idle() and self.state != "Run"

    def _synced(self, _now: float) -> bool:
        return self._motion_done()

    def _queue(self, moves: list[Move], beyond_travel: bool) -> int | None:
        """``mc_line``'s machine side: the soft-limit alarm, or plan, waiting for planner room."""
        if self.state == "Check":
            moves = []  # check mode runs the parser and the soft limits, never the steppers
        self.targets.extend(move.target.copy() for move in moves)
        if beyond_travel:
            self._soft_limit_alarm()
            return None
        pending = deque(moves)

        def fill(_now: float) -> bool:
            while pending and self._planner_room():
                self._motion.planner.append(pending.popleft())
            return not pending

        if fill(0.0):
            return 0
        self._answer_later(fill, "planner-full")
        return None

    def _start_jog(self, moves: list[Move]) -> int:
        # Jogs skip the planner-room wait and start at once from Idle (no cycle start needed).
        for move in moves:
            self.targets.append(move.target.copy())
            self._motion.planner.append(move)
        if moves and self.state == "Idle":
            self.state = "Jog"
            self._motion.start_next(self._clock())
        return 0

    def _dwell(self, seconds: float) -> int | None:
        """``G4``: wait for every queued move to finish, then dwell in 50 ms steps."""
        if self.state == "Check":
            return 0
        steps = math.ceil(round(seconds / DWELL_STEP_S, 9))

        def ready(now: float) -> bool:
            if busy.deadline is None:
                if not self._motion_done():
                    return False
                busy.deadline = now + steps * DWELL_STEP_S * self.time_scale
                self.dwell_time_s += steps * DWELL_STEP_S
            return now >= busy.deadline

        busy = self._answer_later(ready, "dwell")
        return None

    def _store_coordinates(self, name: str, values: np.ndarray) -> None:
        def store(_now: float) -> None:
            self._eeprom.coords[name] = values
            self._report.refresh_wco()

        # EEPROM writes wait for the planner to empty (FORCE_BUFFER_SYNC_DURING_EEPROM_WRITE).
        self._answer_later(self._synced, "eeprom", store)

    def _program_flow(self, flow: int) -> None:
        """M0 pauses (a feed hold once the queue is done); M2 and M30 end the program."""

        def pause(now: float) -> None:
            if self.state != "Check":
                self._feed_hold(now)

        def end(_now: float) -> None:
            self._gcode.end_program()
            self.emit("[MSG:Pgm End]")

        self._answer_later(self._synced, "program-flow", pause if flow == 0 else end)

    def _soft_limit_alarm(self) -> None:
        """A target beyond travel: hold to a controlled stop, then ALARM:2 until a reset."""
        self._soft_limit = True
        if self._motion.active is not None:
            self._feed_hold(self._clock())

        def alarm(_now: float) -> None:
            self._raise_alarm(2)
            self._busy = Busy(never, nothing, "soft-limit")  # the line never completes

        self._busy = Busy(lambda _now: self._motion.active is None, alarm, "soft-limit")
