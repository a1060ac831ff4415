"""The rig calibration file (TOML): transform, press, feeds, press area, envelope, camera, depth.

Loading validates every value; unknown tables or keys and bad values raise `ConfigurationError`
naming the file, the line and the key. ``assets/rig/default.toml`` documents every key.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from palpate.explore.errors import ConfigurationError, DataError, WorkspaceError
from palpate.explore.rig import SensorFootprint, Workspace
from palpate.hardware.envelope import Envelope
from palpate.hardware.frames import MachineTransform

__all__ = [
    "Calibration",
    "CameraSettings",
    "DepthSettings",
    "Feeds",
    "PressSettings",
    "Timeouts",
    "calibration_diff",
    "default_calibration_path",
    "edit_calibration",
    "load_calibration",
    "parse_calibration",
    "sensor_changes",
    "with_footprint",
]


@dataclass(frozen=True)
class PressSettings:
    """How a press goes, workspace z in mm.

    Attributes:
        foam_surface_z_mm: z of the foam's top surface (where the dome tip first touches it).
        press_depth_mm: How far below the foam surface the press goes.
        safe_z_mm: Travel height between presses.
        dwell_s: Time at depth before the frame is taken (the foam and gel settle).
    """

    foam_surface_z_mm: float
    press_depth_mm: float
    safe_z_mm: float
    dwell_s: float

    @property
    def press_z_mm(self) -> float:
        """Workspace z of the dome tip at depth, mm."""
        return self.foam_surface_z_mm - self.press_depth_mm


@dataclass(frozen=True)
class Feeds:
    """Feeds, mm/s.

    Attributes:
        travel_mm_s: Moves at safe z.
        press_mm_s: The descent into the foam.
        retract_mm_s: The way back up to safe z.
    """

    travel_mm_s: float
    press_mm_s: float
    retract_mm_s: float


@dataclass(frozen=True)
class CameraSettings:
    """The sensor camera and how its frames are cropped to the sensor's image.

    Attributes:
        width_px: Capture width asked of the camera.
        height_px: Capture height asked of the camera.
        fourcc: Pixel format asked of the camera (four characters, e.g. ``"MJPG"``).
        exposure: Exposure in the camera backend's units, or ``None`` for automatic exposure.
        crop_center_px: Centre (column, row) of the sensor's circle in the raw frame.
        crop_radius_px: Radius of that circle in the raw frame.
        output_px: Side of the square sensor image the crop is resized to.
        mask_radius_fraction: Pixels within this fraction of the output radius see the gel.
        mm_per_px: Scale of the output image in the workspace plane, mm per pixel.
        rotation_deg: Image axes against workspace axes, degrees counter-clockwise.
        flush_frames: Frames to discard after the machine reports it is at depth.
        capture_timeout_s: Longest wait for a fresh frame, s.
    """

    width_px: int
    height_px: int
    fourcc: str
    exposure: float | None
    crop_center_px: tuple[float, float]
    crop_radius_px: float
    output_px: int
    mask_radius_fraction: float
    mm_per_px: float
    rotation_deg: float
    flush_frames: int
    capture_timeout_s: float


@dataclass(frozen=True)
class DepthSettings:
    """Which depth model turns frames into depth images.

    Attributes:
        model: ``module:function`` of a callable ``(frame, reference_frame) -> depth mm``.
        replay_dir: A directory of recorded depth images to replay instead.
        timeout_s: Longest time the model may take for one frame, s.
    """

    model: str | None = None
    replay_dir: Path | None = None
    timeout_s: float = 10.0


@dataclass(frozen=True)
class Timeouts:
    """Bounds on every wait, s.

    Attributes:
        command_s: An answer to one line.
        homing_s: The homing cycle.
        motion_margin_s: Added to the expected duration of a move when waiting for it.
        hold_s: How long an operator's feed hold (or a slow feed override) is waited for
            beyond that, before the run stops and says so.
        status_s: A status report, in all: GRBL answers ``?`` within milliseconds, so one not
            answered within a second is asked for again (a reply held up by a loaded host),
            until this much time has passed and the link counts as lost.
    """

    command_s: float
    homing_s: float
    motion_margin_s: float
    hold_s: float = 900.0
    status_s: float = 5.0


@dataclass(frozen=True)
class Calibration:
    """Everything the rig needs to know about the machine, the plate and the sensor.

    Attributes:
        machine: Machine <-> workspace transform.
        press: How a press goes.
        feeds: Feeds.
        workspace: Where presses may go (the calibrated press area).
        envelope: Where the sensor may be at all.
        camera: Camera and crop settings.
        depth: The depth model.
        timeouts: Bounds on every wait.
        footprint: The sensor's detection curve `rig calibrate` measured (the optional
            ``[footprint]`` table), None until it has.
        source: The file it was read from.
        sha256: Digest of that file's text.
    """

    machine: MachineTransform
    press: PressSettings
    feeds: Feeds
    workspace: Workspace
    envelope: Envelope
    camera: CameraSettings
    depth: DepthSettings
    timeouts: Timeouts
    footprint: SensorFootprint | None = None
    source: str | None = None
    sha256: str | None = None

    def describe(self) -> dict[str, Any]:
        """A JSON-able description for ``run.json``."""
        out = asdict(self)
        out["depth"] = {
            "model": self.depth.model,
            "replay_dir": None if self.depth.replay_dir is None else str(self.depth.replay_dir),
            "timeout_s": self.depth.timeout_s,
        }
        return out


def default_calibration_path() -> Path:
    """The bundled ``rig/default.toml``."""
    from palpate.assets import asset_path

    return asset_path("rig", "default.toml")


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration file.

    Raises:
        ConfigurationError: Naming the file, line and key of the first problem.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ConfigurationError(f"cannot read calibration file: {error}", path=path) from error
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        line = raw[: error.start].count(b"\n") + 1
        raise ConfigurationError("not a UTF-8 text file", path=path, line=line) from None
    return parse_calibration(text, path)


def parse_calibration(text: str, path: str | Path | None = None) -> Calibration:
    """Validate calibration TOML text (``path`` is used in messages and for relative paths).

    Raises:
        ConfigurationError: Naming the file, line and key of the first problem.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        line, column = _toml_error_position(str(error))
        raise ConfigurationError(
            f"not valid TOML: {error}", path=path, line=line, column=column
        ) from None
    reader = _Reader(data, _Locator(text), path)
    reader.check_known()
    calibration = _build(reader, Path(path).parent if path is not None else Path.cwd())
    _cross_check(calibration, reader)
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
    source = None if path is None else str(path)
    return dataclasses.replace(calibration, source=source, sha256=digest)


# ---------------------------------------------------------------------- schema

_Check = Callable[[Any], Any]


def _number(*, minimum: float | None = None, positive: bool = False) -> _Check:
    def check(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"must be finite, got {value!r}")
        if positive and value <= 0:
            raise ValueError(f"must be positive, got {value:g}")
        if minimum is not None and value < minimum:
            raise ValueError(f"must be at least {minimum:g}, got {value:g}")
        return value

    return check


# No desktop CNC moves faster (60 m/min; GRBL caps every feed at its $110-$112 anyway): a feed
# above it is a typo, and one near the float limit turns infinite once in mm/min.
_MAX_FEED_MM_S = 1000.0


def _feed(value: Any) -> float:
    value = _number(positive=True)(value)
    if value > _MAX_FEED_MM_S:
        raise ValueError(f"must be at most {_MAX_FEED_MM_S:g} mm/s, got {value:g}")
    return value


def _integer(*, minimum: int) -> _Check:
    def check(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"must be an integer, got {value!r}")
        if value < minimum:
            raise ValueError(f"must be at least {minimum}, got {value}")
        return value

    return check


def _numbers(count: int) -> _Check:
    def check(value: Any) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != count:
            raise ValueError(f"must be a list of {count} numbers, got {value!r}")
        return tuple(_number()(v) for v in value)

    return check


def _range(value: Any) -> tuple[float, float]:
    lo, hi = _numbers(2)(value)
    if not hi > lo:
        raise ValueError(f"must be [low, high] with high > low, got {value!r}")
    return (lo, hi)


def _signs(value: Any) -> tuple[int, int, int]:
    if not isinstance(value, list) or len(value) != 3 or any(v not in (1, -1) for v in value):
        raise ValueError(f"must be three of 1 or -1, got {value!r}")
    if any(isinstance(v, bool) for v in value):
        raise ValueError(f"must be three of 1 or -1, got {value!r}")
    return (int(value[0]), int(value[1]), int(value[2]))


def _fourcc(value: Any) -> str:
    if not isinstance(value, str) or len(value) != 4 or not value.isascii():
        raise ValueError(f"must be four ASCII characters such as 'MJPG', got {value!r}")
    return value


def _exposure(value: Any) -> float | None:
    if value == "auto":
        return None
    if isinstance(value, str):
        raise ValueError(f"must be a number or 'auto', got {value!r}")
    return _number()(value)


def _fraction(value: Any) -> float:
    value = _number(positive=True)(value)
    if value > 1:
        raise ValueError(f"must be in (0, 1], got {value:g}")
    return value


def _model_spec(value: Any) -> str:
    if not isinstance(value, str) or not re.fullmatch(r"[\w.]+:[\w.]+", value):
        raise ValueError(f"must be 'module:function', got {value!r}")
    return value


def _list(item: _Check) -> _Check:
    def check(value: Any) -> tuple[Any, ...]:
        if not isinstance(value, list) or not value:
            raise ValueError(f"must be a non-empty list, got {value!r}")
        return tuple(item(v) for v in value)

    return check


def _text(value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"must be a non-empty string, got {value!r}")
    if "\x00" in value:  # no path or module name holds one; the OS refuses it later
        raise ValueError(f"must not contain a NUL character, got {value!r}")
    return value


_SCHEMA: dict[str, dict[str, tuple[_Check, bool]]] = {
    "machine": {"origin_mm": (_numbers(3), True), "axis_signs": (_signs, True)},
    "press": {
        "foam_surface_z_mm": (_number(), True),
        "press_depth_mm": (_number(positive=True), True),
        "safe_z_mm": (_number(), True),
        "dwell_s": (_number(minimum=0.0), True),
    },
    "feeds": {
        "travel_mm_s": (_feed, True),
        "press_mm_s": (_feed, True),
        "retract_mm_s": (_feed, True),
    },
    "workspace": {"x_mm": (_range, True), "y_mm": (_range, True)},
    "envelope": {"x_mm": (_range, True), "y_mm": (_range, True), "z_floor_mm": (_number(), True)},
    "camera": {
        "width_px": (_integer(minimum=1), True),
        "height_px": (_integer(minimum=1), True),
        "fourcc": (_fourcc, True),
        "exposure": (_exposure, True),
        "crop_center_px": (_numbers(2), True),
        "crop_radius_px": (_number(positive=True), True),
        "output_px": (_integer(minimum=16), True),
        "mask_radius_fraction": (_fraction, True),
        "mm_per_px": (_number(positive=True), True),
        "rotation_deg": (_number(), True),
        "flush_frames": (_integer(minimum=0), True),
        "capture_timeout_s": (_number(positive=True), True),
    },
    "depth": {
        "model": (_model_spec, False),
        "replay_dir": (_text, False),
        "timeout_s": (_number(positive=True), False),
    },
    "timeouts": {
        "command_s": (_number(positive=True), True),
        "homing_s": (_number(positive=True), True),
        "motion_margin_s": (_number(minimum=0.0), True),
        "hold_s": (_number(positive=True), False),
        "status_s": (_number(positive=True), False),
    },
    "footprint": {
        "press_depth_mm": (_number(positive=True), True),
        "offsets_mm": (_list(_number(minimum=0.0)), True),
        "felt": (_list(_integer(minimum=0)), True),
        "presses": (_list(_integer(minimum=1)), True),
        "measured": (_text, False),
    },
}
_OPTIONAL_TABLES = frozenset({"depth", "footprint"})


class _Locator:
    """Finds the line and column of a table header or a key by scanning the file's text."""

    _HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.-]+)\s*\]")
    _KEY = re.compile(r"^(\s*)([A-Za-z0-9_-]+)\s*=")

    def __init__(self, text: str) -> None:
        self.positions: dict[tuple[str, str | None], tuple[int, int]] = {}
        table = ""
        for number, line in enumerate(text.splitlines(), start=1):
            header = self._HEADER.match(line)
            if header:
                table = header.group(1)
                self.positions.setdefault((table, None), (number, line.index("[") + 1))
                continue
            key = self._KEY.match(line)
            if key:
                self.positions.setdefault((table, key.group(2)), (number, len(key.group(1)) + 1))

    def find(self, table: str, key: str | None = None) -> tuple[int | None, int | None]:
        """Return (line, column) of ``[table]`` or of ``key`` in it, 1-based, if found."""
        found = self.positions.get((table, key)) or self.positions.get((table, None))
        return found if found else (None, None)


class _Reader:
    """Reads validated values out of the parsed TOML, raising located errors."""

    def __init__(self, data: dict[str, Any], locator: _Locator, path: str | Path | None) -> None:
        self.data, self.locator, self.path = data, locator, path

    def error(self, message: str, table: str, key: str | None = None) -> ConfigurationError:
        line, column = self.locator.find(table, key)
        name = table if key is None else f"{table}.{key}"
        return ConfigurationError(
            f"{name}: {message}", path=self.path, line=line, column=column, key=name
        )

    def check_known(self) -> None:
        for table, content in self.data.items():
            if table not in _SCHEMA:
                known = ", ".join(sorted(_SCHEMA))
                raise self.error(f"unknown table [{table}] (known tables: {known})", table)
            if not isinstance(content, dict):
                raise self.error("must be a table", table)
            for key in content:
                if key not in _SCHEMA[table]:
                    known = ", ".join(sorted(_SCHEMA[table]))
                    raise self.error(f"unknown key (known keys: {known})", table, key)
        for table in _SCHEMA:
            if table not in self.data and table not in _OPTIONAL_TABLES:
                raise self.error(f"missing table [{table}]", table)

    def get(self, table: str, key: str) -> Any:
        check, required = _SCHEMA[table][key]
        content = self.data.get(table, {})
        if key not in content:
            if required:
                raise self.error("missing key", table, key)
            return None
        try:
            return check(content[key])
        except ValueError as error:
            raise self.error(str(error), table, key) from None


def _build(r: _Reader, base: Path) -> Calibration:
    machine = MachineTransform(r.get("machine", "origin_mm"), r.get("machine", "axis_signs"))
    press = PressSettings(**_table(r, "press"))
    feeds = Feeds(**_table(r, "feeds"))
    (wx0, wx1), (wy0, wy1) = r.get("workspace", "x_mm"), r.get("workspace", "y_mm")
    try:
        workspace = Workspace(wx0, wx1, wy0, wy1)
    except WorkspaceError as error:
        raise r.error(str(error), "workspace") from None
    (ex0, ex1), (ey0, ey1) = r.get("envelope", "x_mm"), r.get("envelope", "y_mm")
    envelope = Envelope(ex0, ex1, ey0, ey1, r.get("envelope", "z_floor_mm"))
    camera = CameraSettings(**_table(r, "camera"))
    model, replay = r.get("depth", "model"), r.get("depth", "replay_dir")
    if model is not None and replay is not None:
        raise r.error("give either model or replay_dir, not both", "depth", "replay_dir")
    replay_dir = None if replay is None else (base / replay).resolve()
    timeouts = Timeouts(**_table(r, "timeouts"))
    depth = DepthSettings(model, replay_dir, **_table(r, "depth", ("timeout_s",)))
    footprint = _footprint(r) if "footprint" in r.data else None
    return Calibration(
        machine, press, feeds, workspace, envelope, camera, depth, timeouts, footprint
    )


def _footprint(r: _Reader) -> SensorFootprint:
    """The ``[footprint]`` table: the detection curve `rig calibrate` measured."""
    measured = r.get("footprint", "measured")
    try:
        return SensorFootprint(
            r.get("footprint", "offsets_mm"),
            r.get("footprint", "felt"),
            r.get("footprint", "presses"),
            r.get("footprint", "press_depth_mm"),
            f"rig calibrate{'' if measured is None else f' ({measured})'}",
        )
    except DataError as error:
        raise r.error(str(error), "footprint") from None


def _table(r: _Reader, table: str, keys: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The table's values by key; optional keys left out keep their dataclass defaults."""
    values = {key: r.get(table, key) for key in keys or tuple(_SCHEMA[table])}
    return {
        key: value
        for key, value in values.items()
        if value is not None or _SCHEMA[table][key][1]  # a required key may read None (auto)
    }


def _cross_check(c: Calibration, r: _Reader) -> None:
    if not c.envelope.covers(c.workspace):
        raise r.error(
            "the press area must lie inside the envelope's x and y bounds", "workspace", "x_mm"
        )
    if c.press.press_z_mm < c.envelope.z_floor_mm:
        raise r.error(
            f"a press reaches z = {c.press.press_z_mm:g} mm, below the envelope floor "
            f"{c.envelope.z_floor_mm:g} mm",
            "press",
            "press_depth_mm",
        )
    if c.footprint is not None and c.footprint.press_depth_mm != c.press.press_depth_mm:
        raise r.error(
            f"measured at a {c.footprint.press_depth_mm:g} mm press, but the rig presses "
            f"{c.press.press_depth_mm:g} mm deep: run `palpate rig calibrate` again",
            "footprint",
            "press_depth_mm",
        )
    if c.press.safe_z_mm <= c.press.foam_surface_z_mm:
        raise r.error(
            f"must be above the foam surface ({c.press.foam_surface_z_mm:g} mm)",
            "press",
            "safe_z_mm",
        )


def _toml_error_position(message: str) -> tuple[int | None, int | None]:
    match = re.search(r"line (\d+), column (\d+)", message)
    if match is None:
        return None, None
    return int(match.group(1)), int(match.group(2))


# ---------------------------------------------------------------------- writing


def sensor_changes(
    calibration: Calibration,
    offset_xy_mm: tuple[float, float],
    mm_per_px: float,
    rotation_deg: float,
) -> dict[tuple[str, str], Any]:
    """The calibration values a measured sensor pose changes (`rig calibrate`).

    The sensor's axis sits ``offset_xy_mm`` from where the transform puts the tool point, so
    the workspace origin moves by minus that offset in machine coordinates (the tool point
    becomes the sensor's axis); the camera's scale and rotation are replaced.
    """
    origin, signs = calibration.machine.origin_mm, calibration.machine.axis_signs
    new_origin = [
        round(origin[0] - signs[0] * offset_xy_mm[0], 3),
        round(origin[1] - signs[1] * offset_xy_mm[1], 3),
        origin[2],
    ]
    return {
        ("machine", "origin_mm"): new_origin,
        ("camera", "mm_per_px"): float(f"{mm_per_px:.6g}"),
        ("camera", "rotation_deg"): round(rotation_deg, 3),
    }


def edit_calibration(text: str, changes: dict[tuple[str, str], Any], path: str | Path) -> str:
    """``text`` with the values of ``changes`` ((table, key) -> value) put in place.

    Comments, order and everything else stay as they were; only each value between ``=`` and
    a trailing comment changes. The result is validated as a calibration file.

    Raises:
        ConfigurationError: A key is not in the file, or the edited file does not validate.
    """
    lines = text.splitlines(keepends=True)
    locator = _Locator(text)
    for (table, key), value in changes.items():
        found = locator.positions.get((table, key))
        if found is None:
            raise ConfigurationError(f"{table}.{key} is not in the file to edit", path=path)
        index = found[0] - 1
        match = _VALUE.match(lines[index])
        if match is None:
            raise ConfigurationError(
                f"{table}.{key}: cannot edit this line", path=path, line=found[0]
            )
        ending = "\n" if lines[index].endswith("\n") else ""
        lines[index] = match.group(1) + _toml_value(value) + match.group(3) + ending
    edited = "".join(lines)
    parse_calibration(edited, path)
    return edited


def with_footprint(text: str, footprint: SensorFootprint, measured: str, path: str | Path) -> str:
    """``text`` with its ``[footprint]`` table (appended, or put in place of the old one).

    Everything outside the table stays as it was; the result is validated as a calibration file.

    Args:
        text: The calibration file's text.
        footprint: The detection curve `rig calibrate` measured.
        measured: When and where, in a few words (kept as ``measured``).
        path: The file, for messages.

    Raises:
        ConfigurationError: The edited file does not validate (e.g. another press depth).
    """
    lines = text.splitlines(keepends=True)
    start = next(
        (i for i, line in enumerate(lines) if re.match(r"^\s*\[\s*footprint\s*\]", line)), None
    )
    if start is not None:
        end = next(
            (i for i in range(start + 1, len(lines)) if re.match(r"^\s*\[", lines[i])),
            len(lines),
        )
        lines = lines[:start] + lines[end:]
    kept = "".join(lines).rstrip("\n")
    table = [
        "[footprint]",
        "# The sensor's detection curve, measured by `palpate rig calibrate`: of `presses[i]`",
        "# presses `offsets_mm[i]` off the bead, `felt[i]` felt it. The method's policies read",
        "# P(felt | offset) from it; without this table they use a documented default.",
        f"press_depth_mm = {_toml_value(float(footprint.press_depth_mm))}",
        f"offsets_mm = {_toml_value([float(d) for d in footprint.offsets_mm])}",
        f"felt = {_toml_value(list(footprint.felt))}",
        f"presses = {_toml_value(list(footprint.presses))}",
        f"measured = {json.dumps(measured)}",
    ]
    edited = f"{kept}\n\n" + "\n".join(table) + "\n"
    parse_calibration(edited, path)
    return edited


def calibration_diff(old: str, new: str, path: str | Path) -> str:
    """A unified diff of two versions of a calibration file (empty when they are the same)."""
    diff = difflib.unified_diff(
        old.splitlines(keepends=True),
        new.splitlines(keepends=True),
        fromfile=f"{path} (now)",
        tofile=f"{path} (calibrated)",
    )
    return "".join(diff)


# `key = value   # comment`: the value is everything between "=" and the comment or the end.
_VALUE = re.compile(
    r"^([ \t]*[A-Za-z0-9_-]+[ \t]*=[ \t]*)(\[[^\]]*\]|[^#\n]*?)([ \t]*(?:#.*)?)\r?\n?$"
)


def _toml_value(value: Any) -> str:
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)
