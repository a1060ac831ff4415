"""Bead configurations: which holes hold a bead, the plain-text plate picture, and a generator.

The plate file format is a picture of the plate as a person standing at the front of the rig sees
it from above, one line per row of holes and one character per hole:

- ``o`` is a bead, ``.`` an empty hole;
- the first picture line is the far row (row 9, y = 83.45 mm on the default plate) and the last
  line the near row (row 0, y = 6.95 mm); the first character of a line is column 0
  (x = 9.75 mm), the last is column 33 (x = 290.25 mm). Hole (row r, column c) sits at
  x = 9.75 + 8.5 c, y = 6.95 + 8.5 r (mm), as in the workspace frame;
- lines starting with ``#`` before the picture are comments; blank lines before and after the
  picture are ignored, and so is trailing whitespace on any line.

Example (a 3 x 6 plate)::

    # two beads on the far row, one near the front left
    ..oo..
    ......
    o.....

A malformed file (wrong number of rows, a row of the wrong length, an unknown character, a bead
beyond the plate's last row or column) raises `ConfigurationError` with file, line and column.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import cv2
import numpy as np

from palpate.assets import asset_path
from palpate.explore.errors import ConfigurationError
from palpate.explore.rig import Grid, GroundTruth
from palpate.sim.clusters import grow_clusters
from palpate.sim.geometry import PlateGeometry
from palpate.sim.truth import ground_truth

__all__ = [
    "BEAD",
    "EMPTY",
    "BeadConfiguration",
    "PlateGeometry",
    "bundled_configurations",
    "generate",
]

BEAD = "o"
EMPTY = "."
_COMMENT = "#"


@dataclass(frozen=True, eq=False)
class BeadConfiguration:
    """The set of holes that hold a bead.

    Attributes:
        occupied: ``(rows, cols)`` read-only bool array, ``occupied[r, c]`` for hole (row r,
            column c); row 0 is the row nearest y = 0, column 0 the one nearest x = 0.
    """

    occupied: np.ndarray

    def __post_init__(self) -> None:
        occupied = np.array(self.occupied, dtype=bool, copy=True)
        if occupied.ndim != 2 or min(occupied.shape) == 0:
            raise ConfigurationError(
                f"a bead configuration is a non-empty (rows, cols) array, got {occupied.shape}"
            )
        occupied.flags.writeable = False
        object.__setattr__(self, "occupied", occupied)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BeadConfiguration):
            return NotImplemented
        return self.shape == other.shape and bool(np.array_equal(self.occupied, other.occupied))

    def __hash__(self) -> int:
        return hash((self.shape, self.occupied.tobytes()))

    @classmethod
    def empty(cls, plate: PlateGeometry | None = None) -> BeadConfiguration:
        """Return a configuration with no bead on ``plate`` (default: the paper's plate)."""
        return cls(np.zeros((plate or PlateGeometry()).shape, dtype=bool))

    @classmethod
    def from_holes(
        cls, holes: Iterable[tuple[int, int]], plate: PlateGeometry | None = None
    ) -> BeadConfiguration:
        """Return the configuration with a bead in each (row, col) of ``holes``."""
        plate = plate or PlateGeometry()
        occupied = np.zeros(plate.shape, dtype=bool)
        for row, col in holes:
            if not (0 <= row < plate.rows and 0 <= col < plate.cols):
                raise ConfigurationError(
                    f"hole (row {row}, col {col}) is outside the {plate.rows} x {plate.cols} plate"
                )
            occupied[row, col] = True
        return cls(occupied)

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the hole array."""
        return self.occupied.shape

    @property
    def count(self) -> int:
        """Number of beads."""
        return int(np.count_nonzero(self.occupied))

    def holes(self) -> list[tuple[int, int]]:
        """Return the occupied holes as (row, col) pairs, row-major."""
        return [(int(r), int(c)) for r, c in zip(*np.nonzero(self.occupied), strict=True)]

    def centres_mm(self, plate: PlateGeometry | None = None) -> np.ndarray:
        """Return the ``(n, 2)`` workspace (x, y) of the beads' hole centres, mm."""
        plate = self._plate(plate)
        rows, cols = np.nonzero(self.occupied)
        return plate.hole_centres_mm(rows, cols)

    def groups(self) -> int:
        """Return the number of groups of beads that touch along a row or a column."""
        count, _ = cv2.connectedComponents(self.occupied.astype(np.uint8), connectivity=4)
        return count - 1

    def ground_truth(self, grid: Grid, plate: PlateGeometry | None = None) -> GroundTruth:
        """Return presence (``beads``, ``clusters``) and bead height rasters on ``grid``.

        See `sim.truth.ground_truth` for what each raster means.
        """
        return ground_truth(self.occupied, grid, self._plate(plate))

    def to_text(self, comments: Iterable[str] = ()) -> str:
        """Return the plate file text: optional ``#`` comment lines, then the picture."""
        header = [f"{_COMMENT} {line}".rstrip() for line in comments]
        picture = [
            "".join(BEAD if hole else EMPTY for hole in self.occupied[row])
            for row in range(self.shape[0] - 1, -1, -1)
        ]
        return "\n".join([*header, *picture]) + "\n"

    def with_rulers(self) -> str:
        """Return the picture with column numbers above and row numbers on the left."""
        rows, cols = self.shape
        tens = "".join(str(c // 10) if c % 10 == 0 else " " for c in range(cols))
        units = "".join(str(c % 10) for c in range(cols))
        width = len(str(rows - 1))
        lines = [f"{'':>{width}}  {tens.rstrip()}", f"{'':>{width}}  {units}"]
        for line, row in zip(self.to_text().splitlines(), range(rows - 1, -1, -1), strict=True):
            lines.append(f"{row:>{width}}  {line}")
        return "\n".join(lines)

    def write(self, path: str | PathLike[str], comments: Iterable[str] | None = None) -> Path:
        """Write the plate file to ``path`` and return the path.

        Args:
            path: File to write (its folder must exist).
            comments: Comment lines for the top; by default a line that explains the format.
        """
        if comments is None:
            comments = _default_comments(self.shape)
        path = Path(path)
        path.write_text(self.to_text(comments), encoding="utf-8")
        return path

    @classmethod
    def read(
        cls, path: str | PathLike[str], plate: PlateGeometry | None = None
    ) -> BeadConfiguration:
        """Read a plate file (format in this module's docstring).

        Raises:
            ConfigurationError: The file is malformed; the message gives file, line and column.
            OSError: The file cannot be read.
        """
        raw = Path(path).read_bytes()
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as error:
            line = raw[: error.start].count(b"\n") + 1
            raise ConfigurationError("not a UTF-8 text file", path=path, line=line) from error
        return cls.parse(text, path=path, plate=plate)

    @classmethod
    def parse(
        cls,
        text: str,
        path: str | PathLike[str] | None = None,
        plate: PlateGeometry | None = None,
    ) -> BeadConfiguration:
        """Parse plate file text; ``path`` only names the source in error messages."""
        return cls(_parse(text, path, plate or PlateGeometry()))

    def _plate(self, plate: PlateGeometry | None) -> PlateGeometry:
        plate = plate or PlateGeometry()
        if plate.shape != self.shape:
            raise ConfigurationError(
                f"the configuration has {self.shape[0]} x {self.shape[1]} holes but the plate "
                f"has {plate.rows} x {plate.cols}"
            )
        return plate


def _default_comments(shape: tuple[int, int]) -> list[str]:
    rows, cols = shape
    return [
        f"palpate bead configuration: {rows} rows x {cols} columns; '{BEAD}' bead, '{EMPTY}' empty",
        f"seen from the front of the rig: first line row {rows - 1} (far), last line row 0 (near),",
        f"column 0 (x nearest 0) on the left, column {cols - 1} on the right",
    ]


def _parse(text: str, path: str | PathLike[str] | None, plate: PlateGeometry) -> np.ndarray:
    lines = [line.rstrip() for line in text.splitlines()]
    start = 0
    while start < len(lines) and (not lines[start] or lines[start].startswith(_COMMENT)):
        start += 1
    end = len(lines)
    while end > start and not lines[end - 1]:
        end -= 1
    picture = lines[start:end]
    if not picture:
        raise ConfigurationError("no plate picture (only comments or blank lines)", path=path)
    occupied = np.zeros(plate.shape, dtype=bool)
    for index, line in enumerate(picture):
        number = start + index + 1
        if index >= plate.rows:
            _check_extra_row(line, path, number, plate)
        row = plate.rows - 1 - index
        occupied[row] = _parse_row(line, path, number, plate)
    if len(picture) < plate.rows:
        raise ConfigurationError(
            f"the picture has {len(picture)} rows, the plate {plate.rows}",
            path=path,
            line=end + 1,
            column=1,
        )
    return occupied


def _parse_row(
    line: str, path: str | PathLike[str] | None, number: int, plate: PlateGeometry
) -> np.ndarray:
    for column, char in enumerate(line, start=1):
        if char not in (BEAD, EMPTY):
            what = "a comment inside the picture" if char == _COMMENT else f"character {char!r}"
            raise ConfigurationError(
                f"unknown {what}; use '{BEAD}' for a bead and '{EMPTY}' for an empty hole"
                + (" (comments go above the picture)" if char == _COMMENT else ""),
                path=path,
                line=number,
                column=column,
            )
    extra = line[plate.cols :]
    if BEAD in extra:
        raise ConfigurationError(
            f"bead outside the plate: the plate has {plate.cols} columns",
            path=path,
            line=number,
            column=plate.cols + extra.index(BEAD) + 1,
        )
    if len(line) != plate.cols:
        raise ConfigurationError(
            f"the row has {len(line)} holes, the plate {plate.cols}",
            path=path,
            line=number,
            column=min(len(line), plate.cols) + 1,
        )
    return np.frombuffer(line.encode("ascii"), dtype=np.uint8) == ord(BEAD)


def _check_extra_row(
    line: str, path: str | PathLike[str] | None, number: int, plate: PlateGeometry
) -> None:
    if BEAD in line:
        raise ConfigurationError(
            f"bead outside the plate: the plate has {plate.rows} rows",
            path=path,
            line=number,
            column=line.index(BEAD) + 1,
        )
    raise ConfigurationError(
        f"the picture has more rows than the plate's {plate.rows}",
        path=path,
        line=number,
        column=1,
    )


def generate(
    rng: np.random.Generator | int,
    *,
    clusters: int = 3,
    beads_mean: float = 34.0,
    beads_spread: float = 4.0,
    min_separation: int = 2,
    max_elongation: float = 4.0,
    plate: PlateGeometry | None = None,
    max_attempts: int = 200,
) -> BeadConfiguration:
    """Generate a random configuration of connected bead clusters, reproducible from the seed.

    Args:
        rng: Random generator, or a seed for one.
        clusters: Number of clusters (paper: 3).
        beads_mean: Mean number of beads per cluster (paper: about 34).
        beads_spread: Standard deviation of the number of beads per cluster (rounded, >= 1).
        min_separation: Empty holes kept between any two clusters, diagonals included.
        max_elongation: Largest preference for growing along rows over columns or back; 1 gives
            compact blobs, larger values also give bars.
        plate: Plate geometry (default: the paper's plate).
        max_attempts: Layouts tried before giving up.

    Raises:
        ConfigurationError: Invalid options, or the clusters do not fit on the plate.
    """
    plate = plate or PlateGeometry()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    _check_generator_options(clusters, beads_mean, beads_spread, min_separation, max_elongation)
    if max_attempts < 1:
        raise ConfigurationError("max_attempts must be at least 1", key="max_attempts")
    if clusters * beads_mean > plate.rows * plate.cols:
        raise ConfigurationError(
            f"{clusters} clusters of about {beads_mean:g} beads do not fit in "
            f"{plate.rows * plate.cols} holes"
        )
    sizes = np.maximum(1, np.rint(rng.normal(beads_mean, beads_spread, clusters))).astype(int)
    labels = grow_clusters(
        rng,
        plate.shape,
        sizes.tolist(),
        min_separation=min_separation,
        max_elongation=max_elongation,
        max_attempts=max_attempts,
    )
    return BeadConfiguration(labels > 0)


def _check_generator_options(
    clusters: int, beads_mean: float, beads_spread: float, min_separation: int, elongation: float
) -> None:
    for name, value in (("clusters", clusters), ("min_separation", min_separation)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigurationError(f"{name} must be a non-negative integer, got {value!r}")
    if clusters < 1:
        raise ConfigurationError("clusters must be at least 1", key="clusters")
    if not (math.isfinite(beads_mean) and beads_mean >= 1):
        raise ConfigurationError(f"beads_mean must be at least 1, got {beads_mean!r}")
    if not (math.isfinite(beads_spread) and beads_spread >= 0):
        raise ConfigurationError(f"beads_spread must be non-negative, got {beads_spread!r}")
    if not (math.isfinite(elongation) and elongation >= 1):
        raise ConfigurationError(f"max_elongation must be at least 1, got {elongation!r}")


def bundled_configurations() -> list[Path]:
    """Return the paths of the ten bundled configurations ``c01.txt`` ... ``c10.txt``, sorted."""
    return sorted(asset_path("configurations").glob("c*.txt"))
