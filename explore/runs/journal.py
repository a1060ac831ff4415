"""Run directories: everything one episode did, written as it happens, readable without executing.

``run.json`` (configuration, versions, seeds), ``touches/NNNNN.npz`` (one per press, written before
the next press starts), ``steps.jsonl`` (one line per step, flushed and synced), final maps,
``watch/`` (map pictures) and ``operator.jsonl`` (an operator's decisions).
Only JSON and ``.npz`` read with ``allow_pickle=False``; a truncated tail is detected and reported.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import time
import uuid
import zipfile
from collections.abc import Container, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.method.observations import Observations
from palpate.explore.method.perception import Perception
from palpate.explore.method.topography import HeightMap
from palpate.explore.rig import Grid, GroundTruth, Touch
from palpate.explore.runs.compatibility import check_compatible, differences
from palpate.explore.runs.files import (
    TMP,
    NpzArchive,
    fsync_append,
    fsync_write,
    load_npz,
    npz_bytes,
    read_json_file,
    read_jsonl,
    storage,
    to_json,
)
from palpate.explore.runs.touchcodec import (
    CODE_KEY,
    IMAGE_KEYS,
    PLANES_KEY,
    decode_arrays,
    decode_depth,
    decode_points,
    encode_arrays,
    encode_depth,
    encode_points,
    start_encode_depth,
)

# check_compatible, differences, load_npz and to_json are re-exported for the modules and
# scripts that import them from here.
__all__ = [
    "ASKED_KEY",
    "RUN_FORMAT",
    "RecordedTouch",
    "RunDirectory",
    "StepsLog",
    "check_compatible",
    "differences",
    "load_npz",
    "to_json",
]

log = logging.getLogger(__name__)

# Where a rig that answers near the point asked (a replay rig) notes the point asked, in a
# touch's ``meta``: the episode chose that point, and its step record stands there.
ASKED_KEY = "asked_mm"

RUN_FORMAT = "palpate-run"
RUN_FORMAT_VERSION = 3
# Version 1 stored each depth image and point cloud as float32 arrays; version 2 stores them
# losslessly encoded (`touchcodec`), about 4x smaller, the byte planes as one bzip2 member
# (``depth_code``); version 3 packs each plane as its own bzip2 stream (``depth_planes``).
# A new version, not a new member in version 2: a palpate that reads only versions 1-2 refuses a
# version 3 run in one line rather than seeing its touches as imageless. All three read; a
# resumed run keeps writing its own version, so one directory never mixes packings.
READABLE_VERSIONS = (1, 2, 3)
_TOUCH_NAME = re.compile(r"^(\d{5})\.npz$")


@dataclass(frozen=True, eq=False)
class RecordedTouch:
    """One press as the run directory holds it.

    Attributes:
        index: Press index (0-based).
        x: Sensor axis x, mm.
        y: Sensor axis y, mm.
        observations: The training points the press gave.
        cloud: ``(m, 3)`` float32 thresholded point cloud (x, y, height) mm.
        depth: The depth image, mm, when images were saved.
        reference: The reference image, mm, when images were saved.
        valid: The valid-pixel mask, when images were saved.
        mm_per_px: Image scale, mm per pixel.
        rotation_deg: Image rotation, degrees.
        press_depth_mm: Press depth below the foam surface, mm.
        meta: The rig's extras, as JSON.
    """

    index: int
    x: float
    y: float
    observations: Observations
    cloud: np.ndarray
    depth: np.ndarray | None
    reference: np.ndarray | None
    valid: np.ndarray | None
    mm_per_px: float
    rotation_deg: float
    press_depth_mm: float
    meta: dict[str, Any]

    def to_touch(self) -> Touch:
        """Rebuild the `Touch` (requires a run recorded with images)."""
        if self.depth is None or self.reference is None or self.valid is None:
            raise DataError(f"touch {self.index} was recorded without images")
        return Touch(
            self.x,
            self.y,
            self.depth,
            self.reference,
            self.mm_per_px,
            self.valid,
            self.press_depth_mm,
            self.rotation_deg,
            self.meta,
        )


@dataclass
class StepsLog:
    """The readable records of ``steps.jsonl``.

    Attributes:
        records: Every record before the first damaged line.
        damaged_line: 1-based number of the first line that was cut short or unreadable.
        reason: What was wrong with it.
    """

    records: list[dict[str, Any]] = field(default_factory=list)
    damaged_line: int | None = None
    reason: str = ""


class RunDirectory:
    """One episode's directory on disk (see the module docstring for its layout)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.touches_dir = self.path / "touches"
        self.steps_path = self.path / "steps.jsonl"
        self.config: dict[str, Any] = {}
        self._reference: np.ndarray | None = None
        self._valid: np.ndarray | None = None
        self._digests: dict[int, str] = {}  # of the touch files this object wrote, by press

    # ------------------------------------------------------------------ lifecycle

    @classmethod
    def create(cls, path: str | os.PathLike[str], config: Mapping[str, Any]) -> RunDirectory:
        """Start a new run directory; refuses one that already holds a run (see `start`)."""
        return cls(path).start(config)

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> RunDirectory:
        """Open an existing run directory and read its ``run.json`` (see `load`)."""
        return cls(path).load()

    def start(self, config: Mapping[str, Any]) -> RunDirectory:
        """Start a new run here: ``run.json`` (``config`` and the format), ``touches/``, steps.

        Returns:
            This directory, for chaining.

        Raises:
            ConfigurationError: The directory already holds a run.
        """
        if (self.path / _CONFIG).exists():
            raise ConfigurationError(
                f"{self.path} already holds a run; resume it or choose another directory"
            )
        self.config = {
            "format": RUN_FORMAT,
            "version": RUN_FORMAT_VERSION,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "run_id": uuid.uuid4().hex,  # what ties each step record to this run
            **config,
        }
        with storage(self.path):
            self.touches_dir.mkdir(parents=True, exist_ok=True)
            self.steps_path.touch()
        fsync_write(self.path / _CONFIG, to_json(self.config, indent=2).encode() + b"\n")
        return self

    def load(self) -> RunDirectory:
        """Read the run recorded here (``run.json``, the reference images).

        Returns:
            This directory, for chaining.

        Raises:
            DataError: The directory holds no palpate run, or one of an unreadable version.
        """
        config_path = self.path / _CONFIG
        if not config_path.is_file():
            raise DataError(f"{self.path} is not a run directory (no run.json)")
        config = read_json_file(config_path)
        if not isinstance(config, dict) or config.get("format") != RUN_FORMAT:
            raise DataError(f"{config_path} is not a palpate run (format {RUN_FORMAT!r})")
        if config.get("version") not in READABLE_VERSIONS:
            raise DataError(
                f"{config_path} has format version {config.get('version')!r}; "
                f"this palpate reads versions {', '.join(map(str, READABLE_VERSIONS))}"
            )
        self.config = config
        reference = self.path / "reference.npz"
        if reference.is_file():
            arrays = decode_arrays(load_npz(reference))
            self._reference, self._valid = arrays.get("reference"), arrays.get("valid")
        return self

    def remove_temporaries(self) -> int:
        """Remove the temporary files of writes a kill cut short; how many there were.

        Each is a copy that was never renamed into place: the file it stood for is the
        previous version (or absent), so nothing recorded goes with it.
        """
        found = [
            p
            for folder in (self.path, self.touches_dir, self.path / _WATCH)
            for p in (folder.glob(f"*{TMP}") if folder.is_dir() else [])
        ]
        for path in found:
            path.unlink(missing_ok=True)
        if found:
            log.info("%s: removed %d unfinished temporary files", self.path, len(found))
        return len(found)

    # ------------------------------------------------------------------ touches

    def touch_path(self, index: int) -> Path:
        """Path of press ``index``'s file."""
        return self.touches_dir / f"{index:05d}.npz"

    def write_touch(
        self, index: int, touch: Touch, perception: Perception, save_images: bool
    ) -> None:
        """Record press ``index`` (synced to disk before returning)."""
        version = self.config.get("version", RUN_FORMAT_VERSION)
        compact, packed = version >= 2, version >= 3
        # Format 3's planes compress in other threads while this one writes the rest.
        pending = (
            start_encode_depth(touch.depth, touch.reference) if save_images and packed else None
        )
        archive = NpzArchive(*_touch_compression(compact, save_images))
        archive.add("position", np.array([touch.x, touch.y]))
        archive.add(
            "geometry", np.array([touch.mm_per_px, touch.rotation_deg, touch.press_depth_mm])
        )
        archive.add("observations", perception.observations.rows())
        archive.add("meta", np.array(to_json(touch.meta)))
        if compact:
            archive.add("cloud_code", encode_points(perception.cloud.reshape(-1, 3)))
        else:
            archive.add("cloud", perception.cloud)
        if save_images:
            reference, valid = self._run_images(touch)
            if pending is not None:
                for name, array in pending().items():
                    archive.add(name, array, stored=name == PLANES_KEY)
            elif compact:
                for name, array in encode_depth(touch.depth, touch.reference).items():
                    archive.add(name, array)
            else:
                archive.add("depth", touch.depth)
            if not np.array_equal(touch.reference, reference):
                archive.add("reference", touch.reference)
            if not np.array_equal(touch.valid, valid):
                archive.add("valid", touch.valid)
        data = archive.close()
        fsync_write(self.touch_path(index), data)
        self._digests[index] = _digest(data)  # its step record carries it: no read back

    def _run_images(self, touch: Touch) -> tuple[np.ndarray, np.ndarray]:
        """The run's reference image and valid mask; the first press with images writes them."""
        if self._reference is None or self._valid is None:
            self._write_reference(touch)
            return touch.reference, touch.valid
        return self._reference, self._valid

    def _write_reference(self, touch: Touch) -> None:
        self._reference, self._valid = touch.reference, touch.valid
        arrays: dict[str, np.ndarray] = {"reference": touch.reference, "valid": touch.valid}
        if self.config.get("version", RUN_FORMAT_VERSION) >= 2:
            arrays = encode_arrays(arrays)
        fsync_write(self.path / "reference.npz", npz_bytes(arrays))

    def read_touch(self, index: int, images: bool = True) -> RecordedTouch:
        """Read press ``index`` (without its images when ``images`` is False: faster).

        Raises:
            TruncatedRecordError: The file is damaged or cut short.
            FileNotFoundError: There is no such press.
        """
        path = self.touch_path(index)
        arrays = load_npz(path, () if images else IMAGE_KEYS)
        try:
            x, y = (float(v) for v in arrays["position"])
            mm_per_px, rotation, press_depth_mm = (float(v) for v in arrays["geometry"])
            observations = Observations.from_rows(arrays["observations"])
            if "cloud_code" in arrays:
                cloud = decode_points(arrays["cloud_code"]).reshape(-1, 3)
            else:
                cloud = arrays["cloud"].astype(np.float32).reshape(-1, 3)
            meta = json.loads(str(arrays["meta"]))
        except (KeyError, ValueError, TypeError, IndexError, DataError) as error:
            raise DataError(f"{path}: missing or malformed field ({error})") from None
        imaged = _holds_image(arrays)
        reference = arrays.get("reference", self._reference if imaged else None)
        valid = arrays.get("valid", self._valid if imaged else None)
        depth = arrays.get("depth")
        if CODE_KEY in arrays or PLANES_KEY in arrays:
            if reference is None:
                raise DataError(f"{path}: an encoded depth image but no reference.npz")
            try:
                depth = decode_depth(arrays, reference)
            except DataError as error:
                raise DataError(f"{path}: {error}") from None
        return RecordedTouch(
            index,
            x,
            y,
            observations,
            cloud,
            depth,
            reference,
            valid,
            mm_per_px,
            rotation,
            press_depth_mm,
            meta,
        )

    def stores_images(self) -> bool | None:
        """Whether the run keeps its presses' depth images (None: no press recorded yet).

        Read off the first press file's entries (not its arrays), so that a resume keeps storing
        what the run stored: ``--no-images`` is not a setting of ``run.json``.
        """
        path = self.touch_path(0)
        try:
            with zipfile.ZipFile(path) as archive:
                names = {Path(n).stem for n in archive.namelist()}
        except FileNotFoundError:
            return None
        except (OSError, zipfile.BadZipFile) as error:
            raise DataError(f"{path}: not a readable press file ({error})") from None
        return _holds_image(names)

    def touch_count(self) -> int:
        """Number of consecutive press files from press 0 (not read; see `readable_touches`)."""
        count = 0
        while self.touch_path(count).is_file():
            count += 1
        return count

    def touch_positions(self) -> np.ndarray:
        """``(n, 2)`` (x, y) mm of the consecutive presses from press 0 whose position reads.

        Only each file's position is read (a raster of a thousand presses opens in a moment);
        a press that turns out damaged later raises `TruncatedRecordError` when it is read.
        """
        found: list[tuple[float, float]] = []
        while self.touch_path(len(found)).is_file():
            path = self.touch_path(len(found))
            try:
                with np.load(path, allow_pickle=False) as data:
                    x, y = (float(v) for v in data["position"])
            except (zipfile.BadZipFile, EOFError, ValueError, KeyError, OSError) as error:
                log.warning(
                    "%s: unreadable (%s); keeping the %d presses before it", path, error, len(found)
                )
                break
            found.append((x, y))
        return np.array(found, dtype=float).reshape(-1, 2)

    def touches_after(self, index: int) -> list[int]:
        """Indices of the press files recorded after press ``index`` (beyond a gap), in order."""
        if not self.touches_dir.is_dir():
            return []
        found = (_TOUCH_NAME.match(p.name) for p in self.touches_dir.iterdir())
        return sorted(n for n in (int(m.group(1)) for m in found if m) if n > index)

    def set_aside_touches(self, indices: list[int]) -> Path:
        """Move press files out of the way of new presses (into ``touches/set-aside-STAMP/``).

        Returns:
            The folder they are kept in.
        """
        folder = self.touches_dir / f"set-aside-{time.strftime('%Y%m%dT%H%M%S')}"
        with storage(folder):
            folder.mkdir(parents=True, exist_ok=True)
            for index in indices:
                os.replace(self.touch_path(index), folder / self.touch_path(index).name)
        log.warning("%s: %d press files set aside in %s", self.path, len(indices), folder)
        return folder

    def readable_touches(self, images: bool = False) -> int:
        """Number of consecutive readable presses from press 0 (damaged ones are reported).

        Args:
            images: Decode each press's depth image too (slower: a resume checks them, so that
                a damaged image is not carried into a finished run).
        """
        return sum(1 for _ in self.leading_touches(images))

    def leading_touches(self, images: bool = True) -> Iterator[RecordedTouch]:
        """The consecutive readable presses from press 0, read in order.

        The first damaged one ends them, and is reported.
        """
        index = 0
        while self.touch_path(index).is_file():
            try:
                touch = self.read_touch(index, images=images)
            except DataError as error:
                log.warning("%s; keeping the %d presses before it", error, index)
                return
            yield touch
            index += 1

    # ------------------------------------------------------------------ steps

    def append_step(self, record: Mapping[str, Any]) -> None:
        """Append one step record to ``steps.jsonl``, flushed and synced before returning.

        The record carries what ties it to its press (a digest of the touch file) and to this run
        (``run.json``'s ``run_id``), so that `consistent_steps` can tell a record that belongs
        elsewhere.
        """
        tied = dict(record)
        index = int(record["index"])
        if index in self._digests or self.touch_path(index).is_file():
            tied["touch_sha256"] = self._digests.pop(index, None) or self.touch_digest(index)
        if "run_id" in self.config:
            tied["run_id"] = self.config["run_id"]
        fsync_append(self.steps_path, to_json(tied).encode() + b"\n")

    def touch_digest(self, index: int) -> str:
        """The SHA-256 of press ``index``'s file (hex, its first 16 characters)."""
        return _digest(self.touch_path(index).read_bytes())

    def consistent_steps(self, records: Sequence[Mapping[str, Any]]) -> tuple[int, str]:
        """How many leading ``records`` belong to this run's presses, and why the next does not.

        A record belongs when its index is its line's and its touch file exists; a record that
        carries them must also have this run's id and its touch file's digest, and one written
        before records carried them must stand where its press was asked (``asked_mm``, else
        the touch's own position).
        """
        for i, record in enumerate(records):
            why = self._mismatch(i, record)
            if why:
                return i, f"{self.steps_path}:{i + 1}: {why}"
        return len(records), ""

    def _mismatch(self, i: int, record: Mapping[str, Any]) -> str:
        if record.get("index") != i:
            return f"the record of press {record.get('index')!r} stands where press {i}'s belongs"
        if not self.touch_path(i).is_file():
            return f"press {i} has a record but no touch file ({self.touch_path(i).name})"
        if "run_id" in record and record["run_id"] != self.config.get("run_id", record["run_id"]):
            return (
                f"press {i}'s record was written by another run ({record['run_id']}) than "
                "run.json's"
            )
        if "touch_sha256" in record:
            same = record["touch_sha256"] == self.touch_digest(i)
            name = self.touch_path(i).name
            return "" if same else f"press {i}'s record was written for another {name}"
        asked = self._asked(i)
        xy = (float(record.get("x", math.nan)), float(record.get("y", math.nan)))
        if asked is not None and math.dist(xy, asked) > 1e-3:
            return f"press {i}'s record is at {xy} mm, its touch was asked at {asked} mm"
        return ""

    def _asked(self, index: int) -> tuple[float, float] | None:
        """Where press ``index`` was asked for, mm (None when its file does not read)."""
        try:
            with np.load(self.touch_path(index), allow_pickle=False) as data:
                x, y = (float(v) for v in data["position"])
                asked = json.loads(str(data["meta"])).get(ASKED_KEY, (x, y))
        except (zipfile.BadZipFile, EOFError, ValueError, KeyError, OSError):
            return None
        return float(asked[0]), float(asked[1])

    def read_steps(self) -> StepsLog:
        """Read ``steps.jsonl`` up to the first damaged line (which is reported, not raised)."""
        lines = read_jsonl(self.steps_path)
        damaged_line, reason = lines.first_damage or (None, "")
        return StepsLog(lines.before_damage(), damaged_line, reason)

    def rewrite_steps(self, records: Sequence[Mapping[str, Any]]) -> None:
        """Replace ``steps.jsonl`` by ``records``, keeping the old file beside it if it differed."""
        new = b"".join(to_json(r).encode() + b"\n" for r in records)
        if self.steps_path.is_file():
            old = self.steps_path.read_bytes()
            if old == new:
                return
            backup = self.steps_path.with_name(f"steps.jsonl.{time.strftime('%Y%m%dT%H%M%S')}")
            fsync_write(backup, old)
            log.warning("steps.jsonl rewritten; the previous version is kept as %s", backup.name)
        fsync_write(self.steps_path, new)

    def step_count(self) -> int:
        """Lines in ``steps.jsonl`` (cheap: nothing is parsed; for progress while a run goes)."""
        try:
            return self.steps_path.read_bytes().count(b"\n")
        except FileNotFoundError:
            return 0

    # ------------------------------------------------------------------ origin

    def write_origin(self, origin: Mapping[str, Any]) -> None:
        """Record what started the run (a sweep's episode identity), before ``run.json``."""
        self.path.mkdir(parents=True, exist_ok=True)
        self.write_json(_ORIGIN, origin)

    def read_origin(self) -> dict[str, Any]:
        """What `write_origin` recorded (empty when nothing was)."""
        if not (self.path / f"{_ORIGIN}.json").is_file():
            return {}
        origin = self.read_json(_ORIGIN)
        return origin if isinstance(origin, dict) else {}

    # ------------------------------------------------------------------ operator decisions

    def append_decision(self, decision: Mapping[str, Any]) -> None:
        """Append an operator's decision to ``operator.jsonl``, synced before returning."""
        fsync_append(self.path / _DECISIONS, to_json(decision).encode() + b"\n")

    def read_decisions(self) -> list[dict[str, Any]]:
        """The recorded operator decisions, up to the first damaged line (which is reported)."""
        lines = read_jsonl(self.path / _DECISIONS, _decision)
        if damage := lines.first_damage:
            log.warning("%s:%d: %s; keeping the decisions before it", lines.path, *damage)
        return lines.before_damage()

    def has_decisions(self) -> bool:
        """Whether an operator steered this run (``operator.jsonl`` exists)."""
        return (self.path / _DECISIONS).is_file()

    # ------------------------------------------------------------------ extras and results

    def write_arrays(
        self, name: str, arrays: Mapping[str, np.ndarray], compact: bool = False
    ) -> None:
        """Write a named ``.npz`` of arrays in the directory (atomically).

        ``compact`` stores float32 rasters losslessly encoded (`touchcodec.encode_arrays`):
        several times smaller, read back by `read_arrays`, not by `numpy.load` alone.
        """
        stored = encode_arrays(arrays) if compact else arrays
        # Deflate's fastest level: the map snapshots of a sweep episode in 57 ms, not 135 ms
        # (level 6), for 6 % more bytes.
        fsync_write(self.path / f"{name}.npz", npz_bytes(stored, level=1))

    def read_arrays(self, name: str) -> dict[str, np.ndarray]:
        """Read a named ``.npz`` written by `write_arrays` (compact or not)."""
        return decode_arrays(load_npz(self.path / f"{name}.npz"))

    def write_json(self, name: str, value: Any) -> None:
        """Write a named JSON file in the directory (atomically)."""
        fsync_write(self.path / f"{name}.json", to_json(value, indent=2).encode() + b"\n")

    def read_json(self, name: str) -> Any:
        """Read a named JSON file written by `write_json`."""
        return read_json_file(self.path / f"{name}.json")

    def write_picture(self, name: str, png: bytes) -> Path:
        """Write a PNG picture as ``watch/NAME.png`` and as ``watch/latest.png`` (atomically).

        Returns:
            The path of ``watch/NAME.png``.
        """
        folder = self.path / _WATCH
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{name}.png"
        fsync_write(path, png)
        fsync_write(folder / "latest.png", png)
        return path

    def pictures(self) -> list[Path]:
        """The map snapshots written by `write_picture`, in name order (``latest.png`` aside)."""
        folder = self.path / _WATCH
        if not folder.is_dir():
            return []
        return sorted(p for p in folder.glob("*.png") if p.name != "latest.png")

    def write_truth(self, truth: GroundTruth) -> None:
        """Store the ground truth of the run's metrics (``truth.npz``)."""
        self.write_arrays(
            _TRUTH,
            {
                "xs": truth.grid.xs,
                "ys": truth.grid.ys,
                "beads": truth.beads,
                "clusters": truth.clusters,
                "height": truth.height,
            },
        )

    def read_truth(self) -> GroundTruth | None:
        """The stored ground truth, or None when the run had none."""
        if not (self.path / f"{_TRUTH}.npz").is_file():
            return None
        arrays = self.read_arrays(_TRUTH)
        try:
            grid = Grid(arrays["xs"], arrays["ys"])
            return GroundTruth(grid, arrays["beads"], arrays["clusters"], arrays["height"])
        except KeyError as error:
            raise DataError(f"{self.path / 'truth.npz'}: missing array {error}") from None

    def has_artifacts(self) -> bool:
        """Whether the rig's artifacts (``rig.npz``) are stored."""
        return (self.path / f"{_ARTIFACTS}.npz").is_file()

    def write_artifacts(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Store the arrays a rig keeps once per run (`Rig.artifacts`)."""
        self.write_arrays(_ARTIFACTS, arrays)

    def read_artifacts(self) -> dict[str, np.ndarray]:
        """The rig's stored artifacts (empty when it stored none)."""
        return self.read_arrays(_ARTIFACTS) if self.has_artifacts() else {}

    def write_topography(self, height: HeightMap) -> None:
        """Write the fused height map as a PLY point cloud (``topography.ply``, mm)."""
        with storage(self.path / "topography.ply"):
            height.to_ply(self.path / "topography.ply")

    def write_summary(self, summary: Mapping[str, Any]) -> None:
        """Write the finished episode's summary (``result.json``), the last file of a run."""
        self.write_json(_SUMMARY, summary)

    def read_summary(self) -> dict[str, Any]:
        """The finished episode's summary.

        Raises:
            DataError: ``result.json`` is not a JSON object (damaged, or another file's).
        """
        summary = self.read_json(_SUMMARY)
        if not isinstance(summary, dict):
            raise DataError(
                f"{self.path / f'{_SUMMARY}.json'}: not a run's summary (a JSON object), got a "
                f"{type(summary).__name__}"
            )
        return summary

    def is_complete(self) -> bool:
        """Whether the episode finished and wrote all its final files."""
        return (self.path / f"{_SUMMARY}.json").is_file()

    @staticmethod
    def holds_run(path: str | os.PathLike[str]) -> bool:
        """Whether ``path`` holds a run directory (its ``run.json``)."""
        return (Path(path) / _CONFIG).is_file()


_CONFIG = "run.json"
_TRUTH = "truth"
_ARTIFACTS = "rig"
_SUMMARY = "result"
_WATCH = "watch"
_DECISIONS = "operator.jsonl"
_ORIGIN = "origin"


def _digest(data: bytes) -> str:
    """A touch file's digest as its step record carries it (SHA-256, first 16 hex digits)."""
    return hashlib.sha256(data).hexdigest()[:16]


def _holds_image(keys: Container[str]) -> bool:
    """Whether a touch file's entries include its depth image (raw or encoded)."""
    return "depth" in keys or CODE_KEY in keys or PLANES_KEY in keys


def _touch_compression(compact: bool, images: bool) -> tuple[int, int | None]:
    """The zip method and level of a touch file.

    bzip2 packs a touch with images 4.6 times against deflate's 3.6 (in format 3 its depth
    planes come packed already, each its own bzip2 stream, and are stored; format 2's one
    planes member is packed by the member's bzip2). Without images the point cloud
    is the file, and deflate's fastest level writes it in 0.5 ms against bzip2's 1.9 ms (a
    sweep's every press) for 40 % more bytes. Format 1 keeps the deflate it always wrote.
    """
    if not compact:
        return zipfile.ZIP_DEFLATED, None
    return (zipfile.ZIP_BZIP2, None) if images else (zipfile.ZIP_DEFLATED, 1)


def _decision(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict) or "index" not in value:
        raise ValueError("not a decision")
    return value
