"""G-code as GRBL 1.1 reads it: line filtering, number format, words and modal groups.

The emulator's parser front end: it reproduces GRBL's checks and error codes up to the point where
the machine state is needed (protocol.c's line filter and step 2 of gcode.c's gc_execute_line).
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = [
    "LINE_BUFFER_SIZE",
    "GcodeError",
    "Words",
    "clean_line",
    "parse_words",
    "read_number",
]

# GRBL's line buffer holds 80 characters including the terminating zero.
LINE_BUFFER_SIZE = 80
MAX_LINE_NUMBER = 10_000_000
MAX_TOOL_NUMBER = 255

# Modal group ids (names follow NIST RS274-NGC table 4 as GRBL uses them).
NON_MODAL = "non_modal"
MOTION = "motion"
PLANE = "plane"
DISTANCE = "distance"
ARC_DISTANCE = "arc_distance"
FEED_MODE = "feed_mode"
UNITS = "units"
CUTTER = "cutter"
TOOL_LENGTH = "tool_length"
COORD = "coord"
PATH = "path"
FLOW = "flow"
SPINDLE = "spindle"
COOLANT = "coolant"

_VALUE_LETTERS = frozenset("FIJKLNPRSTXYZ")
_AXES = "XYZ"


class GcodeError(Exception):
    """A line GRBL would answer with ``error:code``."""

    def __init__(self, code: int) -> None:
        super().__init__(f"error:{code}")
        self.code = code


@dataclass
class Words:
    """The words of one block, sorted into GRBL's modal groups.

    Attributes:
        commands: Modal group -> command number, with a decimal for G28.1, G30.1, G92.1, G38.x,
            G43.1 and G91.1 (e.g. ``28.1``).
        values: Value words by letter (F, I, J, K, L, N, P, R, S, T, X, Y, Z) as written.
        axis_command: ``None``, ``"non_modal"`` (G10/G28/G30/G92), ``"motion"`` or
            ``"tool_length"``: which command consumes the axis words.
    """

    commands: dict[str, float] = field(default_factory=dict)
    values: dict[str, float] = field(default_factory=dict)
    axis_command: str | None = None

    @property
    def axis_words(self) -> dict[str, float]:
        """The X, Y, Z words present in the block."""
        return {axis: self.values[axis] for axis in _AXES if axis in self.values}


def clean_line(raw: str) -> tuple[str, bool]:
    """Filter one received line as GRBL's protocol loop does.

    Whitespace and control characters are dropped, ``(...)`` and ``;`` comments removed, ``/``
    (block delete) ignored and letters upper-cased.

    Returns:
        The cleaned line and whether it overflowed GRBL's 80-character line buffer.
    """
    out: list[str] = []
    in_parens = in_semicolon = overflow = False
    for char in raw:
        if in_parens or in_semicolon or overflow:
            if char == ")" and in_parens:
                in_parens = False
            continue
        if char <= " " or char == "/":
            continue
        if char == "(":
            in_parens = True
        elif char == ";":
            in_semicolon = True
        elif len(out) >= LINE_BUFFER_SIZE - 1:
            overflow = True
        else:
            out.append(char.upper())
    return "".join(out), overflow


def read_number(text: str, start: int) -> tuple[float, int] | None:
    """Read a number the way GRBL's ``read_float`` does (sign, digits, one point, no exponent).

    Returns:
        The value and the index after it, or ``None`` when no digit follows ``start``.
    """
    index = start
    sign = 1.0
    if index < len(text) and text[index] in "+-":
        sign = -1.0 if text[index] == "-" else 1.0
        index += 1
    digits_start = index
    seen_point = False
    while index < len(text) and (text[index].isdigit() or (text[index] == "." and not seen_point)):
        seen_point = seen_point or text[index] == "."
        index += 1
    literal = text[digits_start:index]
    if not any(c.isdigit() for c in literal):
        return None
    return sign * float(literal), index


def parse_words(line: str, *, jog: bool = False) -> Words:
    """Import the words of one cleaned block, as step 2 of GRBL's ``gc_execute_line``.

    Args:
        line: A line already passed through `clean_line` (for a jog, the text after ``$J=``).
        jog: Whether this is a ``$J=`` jog block.

    Returns:
        The block's words.

    Raises:
        GcodeError: With GRBL's code for a missing letter (1), bad number (2), negative F/N/P/S/T
            (4), unsupported command (20), modal group violation (21), non-integer command (23),
            axis command conflict (24) or repeated word (25).
    """
    words = Words()
    index = 0
    while index < len(line):
        letter = line[index]
        if not ("A" <= letter <= "Z"):
            raise GcodeError(1)
        number = read_number(line, index + 1)
        if number is None:
            raise GcodeError(2)
        value, index = number
        if letter == "G":
            _add_g(words, value)
        elif letter == "M":
            _add_m(words, value)
        else:
            _add_value(words, letter, value)
    if words.axis_words and words.axis_command is None:
        words.axis_command = "motion"
    return words


def _split(value: float) -> tuple[int, int]:
    integer = int(value)
    return integer, round(100 * (value - integer))


def _claim_axes(words: Words, kind: str) -> None:
    if words.axis_command is not None:
        raise GcodeError(24)
    words.axis_command = kind


def _add_g(words: Words, value: float) -> None:
    number, mantissa = _split(value)
    group, command = _g_group(words, number, mantissa)
    if group in words.commands:
        raise GcodeError(21)
    words.commands[group] = command


def _g_group(words: Words, number: int, mantissa: int) -> tuple[str, float]:
    """Return the modal group and the command of ``G<number>.<mantissa>``."""
    if number in (10, 28, 30, 92, 4, 53):
        if number in (10, 28, 30, 92) and mantissa == 0:
            _claim_axes(words, "non_modal")
        if number in (28, 30, 92):
            if mantissa not in (0, 10):
                raise GcodeError(20)
            return NON_MODAL, number + mantissa / 100
        return NON_MODAL, _integer(number, mantissa)
    if number in (0, 1, 2, 3, 38):
        _claim_axes(words, "motion")
        if number == 38:
            if mantissa not in (20, 30, 40, 50):
                raise GcodeError(20)
            return MOTION, 38 + mantissa / 100
        return MOTION, _integer(number, mantissa)
    simple = {80: MOTION, 17: PLANE, 18: PLANE, 19: PLANE, 93: FEED_MODE, 94: FEED_MODE}
    simple |= {20: UNITS, 21: UNITS, 40: CUTTER, 61: PATH}
    simple |= dict.fromkeys(range(54, 60), COORD)
    if number in simple:
        return simple[number], _integer(number, mantissa)
    if number in (90, 91):
        if mantissa == 0:
            return DISTANCE, number
        if mantissa != 10 or number == 90:
            raise GcodeError(20)
        return ARC_DISTANCE, 91.1
    if number in (43, 49):
        _claim_axes(words, "tool_length")
        if number == 43 and mantissa != 10:
            raise GcodeError(20)
        return TOOL_LENGTH, 43.1 if number == 43 else _integer(number, mantissa)
    raise GcodeError(20)


def _integer(number: int, mantissa: int) -> int:
    if mantissa > 0:
        raise GcodeError(23)
    return number


def _add_m(words: Words, value: float) -> None:
    number, mantissa = _split(value)
    if mantissa > 0:
        raise GcodeError(23)
    groups = {0: FLOW, 1: FLOW, 2: FLOW, 30: FLOW, 3: SPINDLE, 4: SPINDLE, 5: SPINDLE}
    groups |= {8: COOLANT, 9: COOLANT}
    if number not in groups:
        raise GcodeError(20)
    group = groups[number]
    if group in words.commands:
        raise GcodeError(21)
    words.commands[group] = number


def _add_value(words: Words, letter: str, value: float) -> None:
    if letter not in _VALUE_LETTERS:
        raise GcodeError(20)
    if letter == "T" and value > MAX_TOOL_NUMBER:
        raise GcodeError(38)
    if letter in words.values:
        raise GcodeError(25)
    if letter in "FNPST" and value < 0:
        raise GcodeError(4)
    words.values[letter] = value
