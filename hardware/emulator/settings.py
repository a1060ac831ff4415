"""The emulated GRBL board's settings and ``$`` system commands (GRBL's settings.c and system.c).

`Eeprom` holds what survives a reset; `SystemCommands` answers every line that starts with ``$``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Protocol

import numpy as np

from palpate.hardware.gcode import parse_words, read_number

if TYPE_CHECKING:
    from palpate.hardware.emulator.firmware import Flavour
    from palpate.hardware.emulator.interpreter import GcodeInterpreter

__all__ = [
    "COORD_NAMES",
    "MM_PER_INCH",
    "RIG_DEFAULT_SETTINGS",
    "Board",
    "Eeprom",
    "SystemCommands",
    "triple",
]

# The board's compiled-in defaults ($RST=$ restores them): GRBL 1.1's generic defaults, with
# homing, soft limits, travel and rates of a desktop gantry big enough for a 300 mm plate.
RIG_DEFAULT_SETTINGS: dict[int, float] = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
    20: 1, 21: 0, 22: 1, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0, 30: 1000, 31: 0, 32: 0,
    100: 80.0, 101: 80.0, 102: 400.0, 110: 3000.0, 111: 3000.0, 112: 600.0,
    120: 200.0, 121: 200.0, 122: 50.0, 130: 400.0, 131: 300.0, 132: 80.0,
}  # fmt: skip
_INTEGER_SETTINGS = frozenset({0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 32})

COORD_NAMES = ("G54", "G55", "G56", "G57", "G58", "G59")
MM_PER_INCH = 25.4
_HELP = "[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]"


def triple(values: np.ndarray, inches: bool = False) -> str:
    """Format an X,Y,Z triple given in mm as GRBL prints it (3 decimals, 4 in inches)."""
    if inches:
        return ",".join(f"{v / MM_PER_INCH:.4f}" for v in values)
    return ",".join(f"{v:.3f}" for v in values)


class Eeprom:
    """What GRBL keeps in EEPROM, so that it survives a soft reset.

    Attributes:
        defaults: The compiled-in settings ``$RST=$`` restores.
        settings: The ``$`` settings by number.
        coords: The G54-G59 work offsets and the G28/G30 positions by name, machine frame, mm.
        startup: The two ``$N`` startup lines.
    """

    def __init__(self, defaults: Mapping[int, float]) -> None:
        self.defaults = dict(defaults)
        self.settings: dict[int, float] = dict(self.defaults)
        self.coords = {name: np.zeros(3) for name in (*COORD_NAMES, "G28", "G30")}
        self.startup = ["", ""]

    def switch_coordinate(self, axis: int) -> float:
        """Machine coordinate of the axis's homing switch (GRBL homes to 0 unless ``$23`` says)."""
        if int(self.settings[23]) & (1 << axis):
            return -self.settings[130 + axis]
        return 0.0

    def setting_lines(self) -> list[str]:
        """The ``$$`` listing, one ``$n=value`` line per setting."""
        lines = []
        for number in sorted(self.settings):
            value = self.settings[number]
            if number in _INTEGER_SETTINGS:
                text = f"{int(value)}"
            else:
                text = f"{value:.0f}" if number in (30, 31) else f"{value:.3f}"
            lines.append(f"${number}={text}")
        return lines

    def write_setting(self, key: int, value: float) -> int:
        """Store ``$key=value`` as GRBL's ``settings_store_global_setting``; return the status."""
        if value < 0:
            return 4
        if key in _INTEGER_SETTINGS:
            value = float(int(value))
        if key == 0 and value < 3:
            return 6
        if key == 20 and value and not self.settings[22]:
            return 10
        self.settings[key] = value
        if key == 22 and not value:
            # Soft limits are defined by the homed frame: without homing they cannot stay on.
            self.settings[20] = 0.0
        return 0

    def restore(self, what: str) -> None:
        """``$RST=$`` restores the settings, ``$RST=#`` zeroes the offsets, ``$RST=*`` both."""
        if what in ("$", "*"):
            self.settings = dict(self.defaults)
        if what in ("#", "*"):
            for values in self.coords.values():
                values[:] = 0.0


class Board(Protocol):
    """What the ``$`` commands need of the board they run on (firmware thread, lock held)."""

    state: str
    flavour: Flavour
    version: str
    build_date: str
    planner_blocks: int
    rx_buffer_size: int

    def emit(self, text: str) -> None:
        """Send one line to the host."""

    def request_reset(self) -> None:
        """Soft-reset the board as soon as the current line is done."""

    def home(self, now: float) -> int | None:
        """Start the homing cycle; return its status, or ``None`` when it answers later."""

    def jog(self, block: str, number: int) -> int | None:
        """Execute the text after ``$J=`` as jog line ``number``; return its status."""


class SystemCommands:
    """GRBL's ``system_execute_line``: every line that starts with ``$``.

    Args:
        eeprom: The settings, offsets and startup lines the commands read and write.
        gcode: The G-code interpreter, for its modes (``$G``) and G92/tool offsets (``$#``).
        board: The board, for its state, its output, resets, homing and jogging.
    """

    def __init__(self, eeprom: Eeprom, gcode: GcodeInterpreter, board: Board) -> None:
        self._eeprom, self._gcode, self._board = eeprom, gcode, board

    def execute(self, line: str, number: int, now: float) -> int | None:
        """Execute one cleaned ``$`` line; return its status code, or ``None`` if it answers later.

        Raises:
            GcodeError: When a jog or a startup line does not parse.
        """
        if line == "$":
            self._board.emit(_HELP)
            return 0
        key = line[1]
        if key == "J":
            return self._jog(line, number)
        if key in "$GCX":
            if len(line) != 2:
                return 3
            actions: dict[str, Callable[[], int]] = {
                "$": self._print_settings,
                "G": self._print_modes,
                "C": self._toggle_check,
                "X": self._unlock,
            }
            return actions[key]()
        if self._board.state not in ("Idle", "Alarm"):
            return 8
        return self._execute_at_rest(line, key, now)

    def _execute_at_rest(self, line: str, key: str, now: float) -> int | None:
        """The commands only accepted in Idle or Alarm."""
        if key in "#I":
            if len(line) != 2:
                return 3
            return self._print_parameters() if key == "#" else self._print_build_info()
        if key == "H":
            return self._home(line, now)
        if key == "S":
            return self._sleep() if line == "$SLP" else 3
        if key == "R":
            return self._restore(line[5:]) if line.startswith("$RST=") else 3
        if key == "N":
            return self._startup_lines(line)
        return self._store_setting(line)

    def _jog(self, line: str, number: int) -> int | None:
        if self._board.state not in ("Idle", "Jog"):
            return 8
        if line[2:3] != "=":
            return 3
        return self._board.jog(line[3:], number)

    def _print_settings(self) -> int:
        if self._board.state in ("Run", "Hold"):
            return 8
        for text in self._eeprom.setting_lines():
            self._board.emit(text)
        return 0

    def _print_modes(self) -> int:
        self._board.emit(self._gcode.modes_report())
        return 0

    def _toggle_check(self) -> int:
        board = self._board
        if board.state == "Check":
            board.emit("[MSG:Disabled]")
            board.request_reset()
            return 0
        if board.state != "Idle":
            return 8
        board.state = "Check"
        board.emit("[MSG:Enabled]")
        return 0

    def _unlock(self) -> int:
        if self._board.state == "Alarm":
            self._board.emit("[MSG:Caution: Unlocked]")
            self._board.state = "Idle"
        return 0

    def _sleep(self) -> int:
        self._board.state = "Sleep"
        self._board.emit("[MSG:Sleeping]")
        return 0

    def _print_parameters(self) -> int:
        modal = self._gcode.modal
        for name, values in self._eeprom.coords.items():
            self._board.emit(f"[{name}:{triple(values)}]")
        self._board.emit(f"[G92:{triple(modal.g92)}]")
        self._board.emit(f"[TLO:{modal.tlo:.3f}]")
        self._board.emit("[PRB:0.000,0.000,0.000:0]")
        return 0

    def _print_build_info(self) -> int:
        board = self._board
        lines = board.flavour.build_info(
            board.version, board.build_date, board.planner_blocks, board.rx_buffer_size
        )
        for line in lines:
            board.emit(line)
        return 0

    def _home(self, line: str, now: float) -> int | None:
        if not self._eeprom.settings[22]:
            return 5
        if len(line) != 2:
            return 3
        return self._board.home(now)

    def _restore(self, what: str) -> int:
        if what not in ("$", "#", "*"):
            return 3
        self._eeprom.restore(what)
        self._board.emit("[MSG:Restoring defaults]")
        self._board.request_reset()
        return 0

    def _startup_lines(self, line: str) -> int:
        """``$N`` lists the startup lines, ``$N0=...`` and ``$N1=...`` store one."""
        if line == "$N":
            for index, stored in enumerate(self._eeprom.startup):
                self._board.emit(f"$N{index}={stored}")
            return 0
        if self._board.state != "Idle":
            return 8
        number = read_number(line, 2)
        if number is None:
            return 2
        slot, end = number
        if line[end : end + 1] != "=" or int(slot) not in (0, 1):
            return 3
        parse_words(line[end + 1 :])
        self._eeprom.startup[int(slot)] = line[end + 1 :]
        return 0

    def _store_setting(self, line: str) -> int:
        """``$n=value``."""
        parsed = read_number(line, 1)
        if parsed is None:
            return 2
        number, end = parsed
        if line[end : end + 1] != "=":
            return 3
        parsed_value = read_number(line, end + 1)
        if parsed_value is None:
            return 2
        value, end = parsed_value
        key = int(number)
        if end != len(line) or number > 255 or key not in self._eeprom.settings:
            return 3
        return self._eeprom.write_setting(key, value)
