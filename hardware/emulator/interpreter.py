"""The emulated GRBL board's G-code interpreter: ``gc_execute_line`` for straight moves only.

It checks a block against the modal state, updates it and returns what it asks (`Effects`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from palpate.hardware.emulator.settings import COORD_NAMES, MM_PER_INCH, Eeprom
from palpate.hardware.gcode import (
    COOLANT,
    COORD,
    DISTANCE,
    FEED_MODE,
    FLOW,
    MOTION,
    NON_MODAL,
    SPINDLE,
    UNITS,
    GcodeError,
    Words,
    parse_words,
)
from palpate.hardware.motion import Move, axis_limited

__all__ = ["Effects", "GcodeInterpreter", "ModalState"]


@dataclass
class ModalState:
    """G-code parser state (GRBL's gc_state), reset by every soft reset.

    Attributes:
        motion: Motion mode (0, 1 or 80).
        distance: 90 (absolute) or 91 (incremental).
        units: 20 (inches) or 21 (mm).
        feed_mode: 93 (inverse time) or 94 (units per minute).
        coord: Index of the work coordinate system (0 = G54).
        spindle: 3, 4 or 5.
        coolant: 8 or 9.
        feed: Feed rate, mm/min (G93: 1/min).
        g92: The G92 offset, mm.
        tlo: Tool length offset, mm.
        position: Where the parser believes the machine is (the end of the last planned
            move), machine frame, mm.
    """

    motion: float = 0
    distance: int = 90
    units: int = 21
    feed_mode: int = 94
    coord: int = 0
    spindle: int = 5
    coolant: int = 9
    feed: float = 0.0
    g92: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tlo: float = 0.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class Effects:
    """What a block asks of the machine once the interpreter has taken it.

    Attributes:
        moves: Planned moves, to queue in order (check mode discards them).
        beyond_travel: A target lies past the soft limits: ``moves`` holds the ones planned
            before it, and the machine raises the soft-limit alarm instead of queueing them.
        dwell_s: ``G4``: once every queued move is done, wait this long (before time scaling).
        store: ``G10``: a coordinate system's name and new offset, written once motion is done.
        flow: ``M0``, ``M2`` or ``M30``: pause or end the program once motion is done.
        offsets_changed: The work offset moved (the next status report carries ``WCO``).
    """

    moves: list[Move] = field(default_factory=list)
    beyond_travel: bool = False
    dwell_s: float | None = None
    store: tuple[str, np.ndarray] | None = None
    flow: int | None = None
    offsets_changed: bool = False


@dataclass(frozen=True)
class _Block:
    """A checked G-code block: its modes and its target in machine coordinates, mm."""

    units: int
    feed_mode: int
    feed: float
    non_modal: float | None
    coord: int
    motion: float
    axes: dict[str, float]
    distance: int
    offset: np.ndarray
    target: np.ndarray


class GcodeInterpreter:
    """GRBL's ``gc_execute_line`` for the emulated subset (no arcs, probing or tool offsets).

    Args:
        eeprom: The settings (rates, accelerations, soft limits) and the stored offsets.

    Attributes:
        modal: The modal state blocks are read against.
    """

    def __init__(self, eeprom: Eeprom) -> None:
        self._eeprom = eeprom
        self.modal = ModalState()

    def reset(self, position: np.ndarray) -> None:
        """Return to the power-up modes (a soft reset), with the machine at ``position``."""
        self.modal = ModalState(position=position.copy())

    def sync_position(self, position: np.ndarray) -> None:
        """The machine moved outside the parser (a jog, homing): continue from ``position``."""
        self.modal.position = position.copy()

    def end_program(self) -> None:
        """``M2``/``M30``: back to the default modes (the offsets and position are kept)."""
        p = self.modal
        p.motion, p.distance, p.feed_mode, p.coord, p.spindle, p.coolant = 1, 90, 94, 0, 5, 9

    def modes_report(self) -> str:
        """The ``$G`` line: the active modes, feed and tool."""
        p = self.modal
        modes = f"G{p.motion:g} G{54 + p.coord} G17 G{p.units} G{p.distance} G{p.feed_mode}"
        return f"[GC:{modes} M{p.spindle} M{p.coolant} T0 F{p.feed:g} S0]"

    def execute(self, line: str, number: int, *, jog: bool = False) -> Effects:
        """Interpret one cleaned block, line ``number``; a jog leaves the modes untouched.

        Raises:
            GcodeError: With GRBL's code when the block is malformed, unsupported, or (for a
                jog) beyond the soft limits; the modal state is then unchanged.
        """
        words = parse_words(line, jog=jog)
        block = self._check_block(words, jog)
        if jog:
            return self._jog(block.target, block.feed, number)
        return self._run_block(words, block, number)

    # ------------------------------------------------------------------ checking

    def _check_block(self, words: Words, jog: bool) -> _Block:
        """Step 3 of ``gc_execute_line``: error checks and the block's target, in mm."""
        p, commands = self.modal, words.commands
        # A jog is an implicit G1 that takes only G20/G21, G90/G91 and G53 besides its words.
        if jog and (
            set(commands) - {DISTANCE, UNITS, NON_MODAL} or commands.get(NON_MODAL, 53) != 53
        ):
            raise GcodeError(16)
        units = int(commands.get(UNITS, p.units))
        scale = MM_PER_INCH if units == 20 else 1.0
        feed_mode = 94 if jog else int(commands.get(FEED_MODE, p.feed_mode))
        feed = self._block_feed(words, jog, scale, feed_mode)
        non_modal = commands.get(NON_MODAL)
        if non_modal == 4 and "P" not in words.values:
            raise GcodeError(28)
        coord = int(commands.get(COORD, 54 + p.coord)) - 54
        motion = 1 if jog else commands.get(MOTION, p.motion)
        axes = {k: v * scale for k, v in words.axis_words.items()}
        _check_non_modal(words, non_modal, motion, axes)
        _check_motion(words, motion, axes, feed)
        _check_unused_words(words, jog, non_modal)
        distance = int(commands.get(DISTANCE, p.distance))
        offset = self._eeprom.coords[COORD_NAMES[coord]]
        target = self._target(axes, distance, non_modal, offset)
        return _Block(
            units, feed_mode, feed, non_modal, coord, motion, axes, distance, offset, target
        )

    def _block_feed(self, words: Words, jog: bool, scale: float, feed_mode: int) -> float:
        """Feed of the block, mm/min (G93: inverse time, 1/min)."""
        if jog:
            if "F" not in words.values:
                raise GcodeError(22)
            return words.values["F"] * scale
        if feed_mode == 93:
            return words.values.get("F", 0.0)
        if "F" in words.values:
            return words.values["F"] * scale
        return self.modal.feed if self.modal.feed_mode == 94 else 0.0

    def _target(
        self,
        axes: dict[str, float],
        distance: int,
        non_modal: float | None,
        offset: np.ndarray,
    ) -> np.ndarray:
        p = self.modal
        target = p.position.copy()
        for index, axis in enumerate("XYZ"):
            if axis not in axes:
                continue
            if non_modal == 53:
                target[index] = axes[axis]
            elif distance == 90:
                tlo = p.tlo if index == 2 else 0.0
                target[index] = axes[axis] + offset[index] + p.g92[index] + tlo
            else:
                target[index] = p.position[index] + axes[axis]
        return target

    # ------------------------------------------------------------------ executing

    def _run_block(self, words: Words, block: _Block, number: int) -> Effects:
        """Step 4 of ``gc_execute_line``: modes, then the non-modal action, then the motion."""
        p, commands = self.modal, words.commands
        p.units, p.feed_mode, p.feed = block.units, block.feed_mode, block.feed
        p.distance, p.motion = block.distance, block.motion
        p.spindle = int(commands.get(SPINDLE, p.spindle))
        p.coolant = int(commands.get(COOLANT, p.coolant))
        coord_changed = block.coord != p.coord
        p.coord = block.coord
        effects = self._action(words, block, number)
        effects.offsets_changed |= coord_changed
        return effects

    def _action(self, words: Words, block: _Block, number: int) -> Effects:
        p, non_modal, axes = self.modal, block.non_modal, block.axes
        # G4, G10, G28 and G30 end the block: a program-flow word beside them is not acted on.
        if non_modal == 4:
            return Effects(dwell_s=words.values["P"])
        if non_modal == 10:
            return Effects(store=self._coordinates(words, axes, block.coord))
        if non_modal in (28, 30):
            stored = self._eeprom.coords[f"G{int(non_modal)}"].copy()
            route = [block.target, stored] if axes else [stored]
            return self._line_to(route, 0.0, True, number, 94)
        effects = Effects()
        if non_modal in (28.1, 30.1):
            self._eeprom.coords[f"G{int(non_modal)}"] = p.position.copy()
        elif non_modal == 92:
            self._set_g92(axes, block.offset)
            effects.offsets_changed = True
        elif non_modal == 92.1:
            p.g92, effects.offsets_changed = np.zeros(3), True
        elif words.axis_command == "motion" and axes and p.motion in (0, 1):
            effects = self._line_to([block.target], p.feed, p.motion == 0, number, p.feed_mode)
        flow = words.commands.get(FLOW)
        if flow in (0, 2, 30):
            effects.flow = int(flow)
        return effects

    def _coordinates(
        self, words: Words, axes: dict[str, float], coord: int
    ) -> tuple[str, np.ndarray]:
        """``G10 L2``/``G10 L20``: the coordinate system to write and its new offset."""
        p = self.modal
        index = int(words.values["P"])
        name = COORD_NAMES[index - 1 if index > 0 else coord]
        values = self._eeprom.coords[name].copy()
        for i, axis in enumerate("XYZ"):
            if axis not in axes:
                continue
            if int(words.values["L"]) == 20:
                values[i] = p.position[i] - p.g92[i] - (p.tlo if i == 2 else 0.0) - axes[axis]
            else:
                values[i] = axes[axis]
        return name, values

    def _set_g92(self, axes: dict[str, float], offset: np.ndarray) -> None:
        p = self.modal
        for i, axis in enumerate("XYZ"):
            if axis in axes:
                tlo = p.tlo if i == 2 else 0.0
                p.g92[i] = p.position[i] - offset[i] - tlo - axes[axis]

    def _line_to(
        self,
        targets: list[np.ndarray],
        feed: float,
        rapid: bool,
        number: int,
        feed_mode: int,
    ) -> Effects:
        """``mc_line`` for each target: soft-limit check, then plan the move."""
        p = self.modal
        effects = Effects()
        for target in targets:
            if self._eeprom.settings[20] and self._beyond_travel(target):
                effects.beyond_travel = True
                return effects
            start, p.position = p.position.copy(), target.copy()
            move = self._plan_move(start, target, feed, rapid, number, feed_mode)
            if move is not None:
                effects.moves.append(move)
        return effects

    def _jog(self, target: np.ndarray, feed: float, number: int) -> Effects:
        if self._eeprom.settings[20] and self._beyond_travel(target):
            raise GcodeError(15)  # a jog past the soft limits is refused, not an alarm
        p = self.modal
        move = self._plan_move(p.position.copy(), target, feed, False, number, 94, jog=True)
        if move is None:
            return Effects()
        p.position = target.copy()
        return Effects(moves=[move])

    def _plan_move(
        self,
        start: np.ndarray,
        target: np.ndarray,
        feed: float,
        rapid: bool,
        number: int,
        feed_mode: int,
        jog: bool = False,
    ) -> Move | None:
        delta = target - start
        length = float(np.linalg.norm(delta))
        if length < 1e-9:
            return None
        settings = self._eeprom.settings
        direction = delta / length
        max_rates = np.array([settings[110 + a] for a in range(3)]) / 60.0
        accels = np.array([settings[120 + a] for a in range(3)])
        limit = axis_limited(direction, max_rates)
        programmed = None if rapid else (length * feed if feed_mode == 93 else feed) / 60.0
        rate = limit if programmed is None else min(programmed, limit)
        accel = axis_limited(direction, accels)
        return Move(start, target, rate, accel, number, jog, programmed, limit)

    def _beyond_travel(self, target: np.ndarray) -> bool:
        """GRBL's ``system_check_travel_limits``: machine space is [-$13x, 0] on every axis."""
        for axis in range(3):
            if target[axis] > 0 or target[axis] < -self._eeprom.settings[130 + axis]:
                return True
        return False


def _check_non_modal(
    words: Words,
    non_modal: float | None,
    motion: float,
    axes: dict[str, float],
) -> None:
    if non_modal == 10:
        if not axes:
            raise GcodeError(26)
        if "P" not in words.values or "L" not in words.values:
            raise GcodeError(28)
        if int(words.values["P"]) > len(COORD_NAMES):
            raise GcodeError(29)
        if int(words.values["L"]) not in (2, 20):
            raise GcodeError(20)
    if non_modal == 92 and not axes:
        raise GcodeError(26)
    if non_modal == 53 and motion not in (0, 1):
        raise GcodeError(30)


def _check_motion(words: Words, motion: float, axes: dict[str, float], feed: float) -> None:
    if motion == 80 and axes:
        raise GcodeError(31)
    if motion not in (0, 1, 80) or words.axis_command == "tool_length":
        raise GcodeError(20)  # arcs, probing and tool offsets are outside the emulated subset
    if motion == 1 and words.axis_command == "motion" and axes and feed == 0:
        raise GcodeError(22)


def _check_unused_words(words: Words, jog: bool, non_modal: float | None) -> None:
    used = {"F", "N"} if jog else {"F", "N", "S", "T"}
    used |= set("XYZ") if words.axis_command else set()
    used |= {"P"} if non_modal == 4 else set()
    used |= {"L", "P"} if non_modal == 10 else set()
    if set(words.values) - used:
        raise GcodeError(36)
