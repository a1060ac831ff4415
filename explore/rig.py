"""The contract between the method and any rig: `Touch`, `Rig`, `Workspace` and their helpers.

A simulated rig and the live CNC rig both implement `Rig`; the method only ever sees `Touch`.
"""

from __future__ import annotations

import abc
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Protocol, Self, runtime_checkable

import numpy as np

from palpate.explore.errors import DataError, WorkspaceError

__all__ = [
    "Grid",
    "GroundTruth",
    "GroundTruthSource",
    "ObjectRegion",
    "Resumption",
    "Rig",
    "RigBase",
    "SensorFootprint",
    "Touch",
    "Workspace",
]

_GRID_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class Grid:
    """A regular grid of workspace points, mm.

    Rasters over a grid have shape ``(ny, nx)`` and are indexed ``[iy, ix]``; `points` lists the
    grid points in the same (row-major) order.

    Attributes:
        xs: Grid x coordinates, mm, increasing.
        ys: Grid y coordinates, mm, increasing.
    """

    xs: np.ndarray
    ys: np.ndarray

    def __post_init__(self) -> None:
        for name in ("xs", "ys"):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
                raise DataError(f"Grid.{name} must be a non-empty 1-D array of finite mm values")
            if values.size > 1 and np.any(np.diff(values) <= 0):
                raise DataError(f"Grid.{name} must be strictly increasing")
            values.flags.writeable = False
            object.__setattr__(self, name, values)

    @property
    def shape(self) -> tuple[int, int]:
        """Raster shape ``(ny, nx)``."""
        return (self.ys.size, self.xs.size)

    @property
    def size(self) -> int:
        """Number of grid points."""
        return self.xs.size * self.ys.size

    def points(self) -> np.ndarray:
        """Return all grid points as an ``(ny * nx, 2)`` array of (x, y) mm, row-major."""
        gx, gy = np.meshgrid(self.xs, self.ys)
        return np.column_stack([gx.ravel(), gy.ravel()])

    def index_of(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(iy, ix)`` of the grid cell nearest to each (x, y) point, clipped to the grid.

        Assumes uniform spacing along each axis.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        ix = _nearest_index(self.xs, points[:, 0])
        iy = _nearest_index(self.ys, points[:, 1])
        return iy, ix


def _nearest_index(axis: np.ndarray, values: np.ndarray) -> np.ndarray:
    if axis.size == 1:
        return np.zeros(values.shape, dtype=np.intp)
    step = (axis[-1] - axis[0]) / (axis.size - 1)
    index = np.rint((values - axis[0]) / step).astype(np.intp)
    return np.clip(index, 0, axis.size - 1)


@dataclass(frozen=True)
class Workspace:
    """The rectangle where presses may go, in the workspace frame (mm).

    The default is the paper's plate: 300 mm along x (34 holes) by 90.4 mm along y (10 holes).

    Attributes:
        x_min: Lower x bound, mm.
        x_max: Upper x bound, mm.
        y_min: Lower y bound, mm.
        y_max: Upper y bound, mm.
    """

    x_min: float = 0.0
    x_max: float = 300.0
    y_min: float = 0.0
    y_max: float = 90.4

    def __post_init__(self) -> None:
        bounds = (self.x_min, self.x_max, self.y_min, self.y_max)
        if not all(math.isfinite(b) for b in bounds):
            raise WorkspaceError(f"workspace bounds must be finite, got {bounds}")
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise WorkspaceError(f"workspace must have x_max > x_min and y_max > y_min: {bounds}")

    @property
    def width(self) -> float:
        """Extent along x, mm."""
        return self.x_max - self.x_min

    @property
    def height(self) -> float:
        """Extent along y, mm."""
        return self.y_max - self.y_min

    @property
    def lower(self) -> np.ndarray:
        """Lower corner (x_min, y_min), mm."""
        return np.array([self.x_min, self.y_min])

    @property
    def upper(self) -> np.ndarray:
        """Upper corner (x_max, y_max), mm."""
        return np.array([self.x_max, self.y_max])

    def contains(self, x: float, y: float) -> bool:
        """Return whether (x, y) mm lies in the workspace (boundary included)."""
        tol = _GRID_TOLERANCE
        return bool(
            math.isfinite(x)
            and math.isfinite(y)
            and self.x_min - tol <= x <= self.x_max + tol
            and self.y_min - tol <= y <= self.y_max + tol
        )

    def check(self, x: float, y: float) -> None:
        """Raise `WorkspaceError` unless (x, y) mm lies in the workspace."""
        if not self.contains(x, y):
            raise WorkspaceError(
                f"press at ({x:.3f}, {y:.3f}) mm is outside the workspace "
                f"x in [{self.x_min:g}, {self.x_max:g}], y in [{self.y_min:g}, {self.y_max:g}] mm"
            )

    def grid(self, step_mm: float) -> Grid:
        """Return the grid of spacing ``step_mm`` anchored at the lower corner.

        The grid holds every multiple of the step that fits in the workspace: 2.5 mm gives
        121 x 37 points on the default plate and 0.5 mm gives 601 x 181.
        """
        if not (math.isfinite(step_mm) and step_mm > 0):
            raise WorkspaceError(f"grid step must be a positive number of mm, got {step_mm!r}")
        nx = math.floor(self.width / step_mm + _GRID_TOLERANCE) + 1
        ny = math.floor(self.height / step_mm + _GRID_TOLERANCE) + 1
        return Grid(self.x_min + step_mm * np.arange(nx), self.y_min + step_mm * np.arange(ny))

    def to_unit(self, points: np.ndarray) -> np.ndarray:
        """Scale (x, y) mm points to the unit square, ``(n, 2) -> (n, 2)``."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        return (points - self.lower) / (self.upper - self.lower)

    def from_unit(self, unit: np.ndarray) -> np.ndarray:
        """Scale unit-square points back to workspace mm, ``(n, 2) -> (n, 2)``."""
        unit = np.asarray(unit, dtype=float).reshape(-1, 2)
        return self.lower + unit * (self.upper - self.lower)

    def check_points(self, points: np.ndarray, what: str = "points") -> np.ndarray:
        """Return ``points`` as an ``(n, 2)`` float array, or raise if any lies outside."""
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2:
            raise DataError(f"{what} must be an (n, 2) array of (x, y) mm, got {points.shape}")
        for x, y in points:
            self.check(float(x), float(y))
        return points


@dataclass(frozen=True, eq=False)
class Touch:
    """One press: the depth image the sensor reported, and how its pixels sit in the workspace.

    Image axes: row v, column u, pixel (0, 0) top-left. At ``rotation_deg = 0`` the image is a view
    from above with column u growing along +x and row v growing along -y; a positive rotation turns
    the image axes counter-clockwise against the workspace axes. The image centre
    ``((W - 1) / 2, (H - 1) / 2)`` is the sensor axis, at (x, y).

    Attributes:
        x: Sensor axis x in the workspace, mm.
        y: Sensor axis y in the workspace, mm.
        depth: ``(H, W)`` float32 depth image the sensor reports, mm.
        reference: ``(H, W)`` float32 depth image of the same sensor undeformed, mm.
        mm_per_px: Image scale in the workspace plane, mm per pixel.
        valid: ``(H, W)`` bool, the pixels that see the gel.
        press_depth_mm: How far below the foam surface the press went, mm.
        rotation_deg: Image axes against workspace axes, degrees counter-clockwise.
        meta: Rig-specific extras (timings, machine position, frame timestamps).
    """

    x: float
    y: float
    depth: np.ndarray
    reference: np.ndarray
    mm_per_px: float
    valid: np.ndarray
    press_depth_mm: float
    rotation_deg: float = 0.0
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("x", "y", "mm_per_px", "press_depth_mm", "rotation_deg"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise DataError(f"Touch.{name} must be a number, got {type(value).__name__}")
            if not math.isfinite(value):
                raise DataError(f"Touch.{name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.mm_per_px <= 0:
            raise DataError(f"Touch.mm_per_px must be positive, got {self.mm_per_px!r}")
        depth = _image(self.depth, "depth")
        reference = _image(self.reference, "reference")
        if reference.shape != depth.shape:
            raise DataError(
                f"Touch.reference has shape {reference.shape} but Touch.depth has {depth.shape}"
            )
        valid = np.asarray(self.valid)
        if valid.dtype != np.bool_:
            raise DataError(f"Touch.valid must be a bool array, got dtype {valid.dtype}")
        if valid.shape != depth.shape:
            raise DataError(
                f"Touch.valid has shape {valid.shape} but Touch.depth has {depth.shape}"
            )
        object.__setattr__(self, "depth", depth)
        object.__setattr__(self, "reference", reference)
        object.__setattr__(self, "valid", valid)
        object.__setattr__(self, "meta", dict(self.meta))

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(H, W)``."""
        return self.depth.shape

    def pixels_to_workspace(self, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Map image coordinates (row v, column u; sub-pixel allowed) to workspace (x, y) mm.

        Returns:
            An ``(n, 2)`` array of (x, y) mm.
        """
        h, w = self.shape
        du = (np.asarray(u, dtype=float).ravel() - (w - 1) / 2.0) * self.mm_per_px
        dv = (np.asarray(v, dtype=float).ravel() - (h - 1) / 2.0) * self.mm_per_px
        # Rows grow downwards in the image, which is -y in a view from above.
        east, north = du, -dv
        c, s = math.cos(math.radians(self.rotation_deg)), math.sin(math.radians(self.rotation_deg))
        return np.column_stack([self.x + c * east - s * north, self.y + s * east + c * north])

    def workspace_to_pixels(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map workspace (x, y) mm points to image coordinates ``(v, u)`` (inverse of the above)."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        dx, dy = points[:, 0] - self.x, points[:, 1] - self.y
        c, s = math.cos(math.radians(self.rotation_deg)), math.sin(math.radians(self.rotation_deg))
        east, north = c * dx + s * dy, -s * dx + c * dy
        h, w = self.shape
        return (h - 1) / 2.0 - north / self.mm_per_px, (w - 1) / 2.0 + east / self.mm_per_px


def _image(value: Any, name: str) -> np.ndarray:
    array = np.asarray(value)
    if array.ndim != 2 or min(array.shape) == 0:
        raise DataError(f"Touch.{name} must be a non-empty (H, W) image, got shape {array.shape}")
    if not np.issubdtype(array.dtype, np.number) or np.issubdtype(array.dtype, np.complexfloating):
        raise DataError(f"Touch.{name} must hold real numbers in mm, got dtype {array.dtype}")
    array = np.ascontiguousarray(array, dtype=np.float32)
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise DataError(f"Touch.{name} has {bad} non-finite pixel(s) (NaN or inf)")
    return array


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Where the hidden objects really are, rastered on a workspace grid.

    Attributes:
        grid: The grid the rasters live on.
        beads: ``(ny, nx)`` bool, inside an object's footprint (the strict mask).
        clusters: ``(ny, nx)`` bool, the region a cluster of objects covers (the headline mask).
        height: ``(ny, nx)`` float, object surface height above the plate's top surface, mm.
    """

    grid: Grid
    beads: np.ndarray
    clusters: np.ndarray
    height: np.ndarray

    MASKS = ("clusters", "beads")

    def __post_init__(self) -> None:
        for name in ("beads", "clusters", "height"):
            raster = np.asarray(getattr(self, name))
            if raster.shape != self.grid.shape:
                raise DataError(
                    f"GroundTruth.{name} has shape {raster.shape}, the grid {self.grid.shape}"
                )
            if name != "height" and raster.dtype != np.bool_:
                raise DataError(f"GroundTruth.{name} must be bool, got {raster.dtype}")
            if name == "height":
                raster = raster.astype(float)
                if not np.all(np.isfinite(raster)):
                    raise DataError("GroundTruth.height has non-finite values")
            object.__setattr__(self, name, raster)

    def mask(self, name: str) -> np.ndarray:
        """Return the presence mask ``"clusters"`` or ``"beads"``."""
        if name not in self.MASKS:
            raise DataError(f"unknown ground-truth mask {name!r}; expected one of {self.MASKS}")
        return getattr(self, name)


@runtime_checkable
class GroundTruthSource(Protocol):
    """Anything that can raster the true object layout onto a grid (a rig, a plate file)."""

    def ground_truth(self, grid: Grid) -> GroundTruth:
        """Return presence and height rasters on ``grid``."""
        ...


@dataclass(frozen=True, eq=False)
class ObjectRegion:
    """Where hidden objects can be, as far as the rig knows: around sites it can hold them at.

    For the perforated plate the sites are the hole centres and the radius a bead's; an object
    can be nowhere outside the sites' convex hull grown by the radius.

    Attributes:
        sites: ``(k, 2)`` points an object can be centred on, mm (at least three, not collinear).
        radius_mm: The objects' radius, mm.
    """

    sites: np.ndarray
    radius_mm: float

    def __post_init__(self) -> None:
        sites = np.array(self.sites, dtype=float).reshape(-1, 2)
        if sites.shape[0] < 3 or not np.all(np.isfinite(sites)):
            raise DataError("an object region needs at least three finite sites (x, y mm)")
        if not (math.isfinite(self.radius_mm) and self.radius_mm >= 0):
            raise DataError(f"an object radius must be >= 0 mm, got {self.radius_mm!r}")
        hull = _hull(sites)
        if hull.shape[0] < 3:
            raise DataError("the sites of an object region must not all lie on one line")
        sites.flags.writeable = False
        object.__setattr__(self, "sites", sites)
        object.__setattr__(self, "_hull", hull)

    def to_json(self) -> dict[str, Any]:
        """A JSON-able form (a run's ``run.json`` keeps it)."""
        return {"sites": self.sites.tolist(), "radius_mm": self.radius_mm}

    @classmethod
    def from_json(cls, value: Mapping[str, Any]) -> ObjectRegion:
        """Rebuild a region written by `to_json`.

        Raises:
            DataError: ``value`` is not such a region.
        """
        try:
            return cls(np.asarray(value["sites"], dtype=float), float(value["radius_mm"]))
        except (KeyError, TypeError, ValueError) as error:
            raise DataError(f"malformed object region ({error!r})") from None

    def covers(self, points: np.ndarray, margin_mm: float = 0.0) -> np.ndarray:
        """Whether each (x, y) mm point lies in the sites' hull grown by radius + margin.

        The hull grows by moving each face outwards, so its corners stay sharp.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        hull = self._hull  # type: ignore[attr-defined]
        edges = np.roll(hull, -1, axis=0) - hull
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        # Counter-clockwise hull: the outward normal of edge (a, b) is (b - a) turned clockwise.
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        distance = np.einsum("pkd,kd->pk", points[:, None, :] - hull[None, :, :], normals)
        return np.all(distance <= self.radius_mm + margin_mm + _GRID_TOLERANCE, axis=1)


@dataclass(frozen=True)
class SensorFootprint:
    """The sensor's detection curve as a rig knows it: presses that felt a bead, by offset.

    ``felt[i]`` of ``presses[i]`` presses felt a lone bead ``offsets_mm[i]`` off the press axis,
    at the press depth the rig uses; the method reads P(felt | d) off it (`Footprint`), so that a
    policy takes the curve of the sensor it is pressing with.

    Attributes:
        offsets_mm: Offsets from the press axis, mm, increasing, non-negative.
        felt: Presses at each offset that felt the bead.
        presses: Presses at each offset (at least one each).
        press_depth_mm: The press depth the curve was measured at, mm.
        source: Where the curve comes from (the simulated calibration, or ``rig calibrate``).
    """

    offsets_mm: tuple[float, ...]
    felt: tuple[int, ...]
    presses: tuple[int, ...]
    press_depth_mm: float
    source: str = ""

    def __post_init__(self) -> None:
        offsets = tuple(float(d) for d in self.offsets_mm)
        felt = tuple(int(k) for k in self.felt)
        presses = tuple(int(n) for n in self.presses)
        if not offsets or not (len(offsets) == len(felt) == len(presses)):
            raise DataError("a sensor footprint needs one felt and one press count per offset")
        if not all(math.isfinite(d) and d >= 0 for d in offsets):
            raise DataError("sensor footprint offsets must be finite, non-negative mm")
        if any(b <= a for a, b in itertools.pairwise(offsets)):
            raise DataError("sensor footprint offsets must increase")
        if any(n < 1 or not 0 <= k <= n for k, n in zip(felt, presses, strict=True)):
            raise DataError("every footprint offset needs presses, and at most as many felt")
        if not (math.isfinite(self.press_depth_mm) and self.press_depth_mm > 0):
            raise DataError(f"press_depth_mm must be positive, got {self.press_depth_mm!r}")
        object.__setattr__(self, "offsets_mm", offsets)
        object.__setattr__(self, "felt", felt)
        object.__setattr__(self, "presses", presses)
        object.__setattr__(self, "press_depth_mm", float(self.press_depth_mm))

    def to_json(self) -> dict[str, Any]:
        """A JSON-able form (a run's ``run.json`` keeps it)."""
        return {
            "offsets_mm": list(self.offsets_mm),
            "felt": list(self.felt),
            "presses": list(self.presses),
            "press_depth_mm": self.press_depth_mm,
            "source": self.source,
        }

    @classmethod
    def from_json(cls, value: Mapping[str, Any]) -> SensorFootprint:
        """Rebuild a footprint written by `to_json`.

        Raises:
            DataError: ``value`` is not such a footprint.
        """
        try:
            return cls(
                tuple(value["offsets_mm"]),
                tuple(value["felt"]),
                tuple(value["presses"]),
                float(value["press_depth_mm"]),
                str(value.get("source", "")),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise DataError(f"malformed sensor footprint ({error!r})") from None


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull vertices, counter-clockwise (Andrew's monotone chain)."""
    unique = np.unique(points, axis=0)
    if unique.shape[0] < 3:
        return unique

    def half(rows: np.ndarray) -> list[np.ndarray]:
        chain: list[np.ndarray] = []
        for point in rows:
            while len(chain) >= 2 and _cross(chain[-2], chain[-1], point) <= 0:
                chain.pop()
            chain.append(point)
        return chain

    lower, upper = half(unique), half(unique[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


@dataclass(frozen=True, eq=False)
class Resumption:
    """Where a resumed episode's rig picks up: what its run directory already holds.

    Attributes:
        presses: Presses recorded; the next press has this index.
        artifacts: The arrays the rig's `Rig.artifacts` gave when the run began (empty if none).
    """

    presses: int
    artifacts: Mapping[str, np.ndarray] = field(default_factory=dict)


@runtime_checkable
class Rig(Protocol):
    """A machine (simulated or real) that presses the sensor into the material.

    A rig raises `WorkspaceError` for a press outside `workspace` before anything moves, and is a
    context manager that calls `close` on exit. `RigBase` gives every hook but `press` a default.
    """

    workspace: Workspace

    def press(self, x: float, y: float) -> Touch:
        """Press the sensor at (x, y) mm and return what it saw."""
        ...

    def ground_truth(self, grid: Grid) -> GroundTruth | None:
        """Where the objects really are on ``grid``, for metrics; None when unknown."""
        ...

    def describe(self) -> Mapping[str, Any]:
        """A JSON-able description stored in the run's ``run.json``.

        What must match for a resumed run to mean the same presses goes under ``"identity"``.
        """
        ...

    def artifacts(self) -> Mapping[str, np.ndarray]:
        """Arrays stored once with the run (for example a camera's raw reference frame)."""
        ...

    def object_region(self) -> ObjectRegion | None:
        """Where objects can be (a plate's hole field and the bead radius); None if unknown."""
        ...

    def footprint(self) -> SensorFootprint | None:
        """The sensor's detection curve at the rig's press depth; None if the rig has none."""
        ...

    def resume(self, resumption: Resumption) -> None:
        """Pick up a recorded run before its next press (numbering, recorded frames)."""
        ...

    def close(self) -> None:
        """Release the rig (retract, close ports, free the simulator)."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class RigBase(abc.ABC):
    """Base class of rigs: default hooks and context-manager behaviour on top of `close`.

    A rig of your own subclasses it and implements `press` (and sets `workspace`); the other
    hooks default to "nothing to add", as a dm_control ``Task`` gives its hooks no-op defaults.
    """

    workspace: Workspace

    @abc.abstractmethod
    def press(self, x: float, y: float) -> Touch:
        """Press the sensor at (x, y) mm and return what it saw."""

    def ground_truth(self, grid: Grid) -> GroundTruth | None:
        """Where the objects really are on ``grid``; the default knows nothing (None)."""
        return None

    def describe(self) -> Mapping[str, Any]:
        """A JSON-able description for ``run.json``; the default names the class."""
        return {"class": type(self).__name__}

    def artifacts(self) -> Mapping[str, np.ndarray]:
        """Arrays stored once with the run; the default stores none."""
        return {}

    def object_region(self) -> ObjectRegion | None:
        """Where objects can be; the default does not know (None)."""
        return None

    def footprint(self) -> SensorFootprint | None:
        """The sensor's detection curve; the default has none measured (None).

        A policy that needs one then takes its documented default and logs that it did.
        """
        return None

    def resume(self, resumption: Resumption) -> None:  # noqa: B027 - a deterministic rig needs nothing
        """Pick up a recorded run; the default (a deterministic rig) needs nothing."""

    def close(self) -> None:  # noqa: B027 - rigs with nothing to release need not override
        """Release the rig. The default has nothing to release."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
