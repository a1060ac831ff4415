"""`ReplayRig`: recorded presses answer new ones, so policies compare offline on real sensor data.

A press at (x, y) gets the nearest recorded press of a run directory (a raster from `palpate rig
raster`, or any run recorded with images), says how far it was, and refuses one too far away.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from palpate.explore.errors import DataError, WorkspaceError
from palpate.explore.rig import (
    Grid,
    GroundTruth,
    GroundTruthSource,
    ObjectRegion,
    RigBase,
    SensorFootprint,
    Touch,
    Workspace,
)
from palpate.explore.runs.journal import ASKED_KEY, RunDirectory

if TYPE_CHECKING:
    from palpate.explore.sweeps.summaries import EpisodeSpec

__all__ = ["ReplayDistanceError", "ReplayFactory", "ReplayRig"]

log = logging.getLogger(__name__)


class ReplayDistanceError(WorkspaceError):
    """No recorded press lies within the replay radius of the point asked (nothing is answered).

    Attributes:
        distance_mm: How far the nearest recorded press is, mm.
    """

    def __init__(self, message: str, distance_mm: float) -> None:
        self.distance_mm = distance_mm
        super().__init__(message)


class ReplayRig(RigBase):
    """A rig that answers every press with the nearest press recorded in a run directory.

    Nearest rather than interpolated: a touch is a whole depth image whose bumps sit where the
    recorded press saw them, so the answer is that touch, reported at the position it was taken
    (perception then puts its bumps at their true places); blending two images would show each
    bead twice, faintly. The touch's ``meta["replay"]`` says which press answered and how far it
    was from the point asked (``distance_mm``), and ``meta["asked_mm"]`` the point asked.

    Args:
        source: The run directory (recorded with images).
        radius_mm: Refuse a press farther than this from every recorded one (default: half the
            diagonal of the recording's grid cell, the farthest any point inside a regular
            raster is from its nearest press).
        truth: Where the objects are, for metrics; by default the run's ``truth.npz``.
        workspace: Where presses may go; by default the box around the recorded presses.

    Raises:
        DataError: The directory holds no press, or presses without images.
    """

    def __init__(
        self,
        source: str | PathLike[str],
        *,
        radius_mm: float | None = None,
        truth: GroundTruthSource | None = None,
        workspace: Workspace | None = None,
    ) -> None:
        self.run = RunDirectory.open(source)
        self.positions = self.run.touch_positions()
        if len(self.positions) == 0:
            raise DataError(f"{self.run.path} holds no recorded press to replay")
        if self.run.read_touch(0).depth is None:
            raise DataError(f"{self.run.path} was recorded without images; it cannot be replayed")
        self._tree = cKDTree(self.positions)
        self.spacing_mm = _spacing(self._tree, self.positions)
        default = self.spacing_mm * math.sqrt(2) / 2 + 1e-9
        self.radius_mm = default if radius_mm is None else float(radius_mm)
        if not (math.isfinite(self.radius_mm) and self.radius_mm > 0):
            raise DataError(f"the replay radius must be a positive number of mm, got {radius_mm}")
        self.workspace = workspace or _bounding_box(self.positions)
        self._truth = truth
        self.answers: list[float] = []

    @property
    def presses(self) -> int:
        """Recorded presses available."""
        return len(self.positions)

    def press(self, x: float, y: float) -> Touch:
        """The recorded touch nearest (x, y) mm, reported where it was taken.

        Raises:
            WorkspaceError: (x, y) lies outside the workspace.
            ReplayDistanceError: The nearest recorded press is farther than the radius.
        """
        self.workspace.check(x, y)
        distance, index = self._tree.query([x, y])
        distance, index = float(distance), int(index)
        near = self.positions[index]
        if distance > self.radius_mm:
            raise ReplayDistanceError(
                f"no recorded press within {self.radius_mm:.2f} mm of ({x:.3f}, {y:.3f}): the "
                f"nearest, press {index} at ({near[0]:.3f}, {near[1]:.3f}), is {distance:.2f} mm "
                f"away in {self.run.path}",
                distance,
            )
        recorded = self.run.read_touch(index).to_touch()
        meta = dict(recorded.meta)
        meta["replay"] = {"press": index, "distance_mm": distance, "source": str(self.run.path)}
        meta[ASKED_KEY] = [float(x), float(y)]
        self.answers.append(distance)
        return Touch(
            recorded.x,
            recorded.y,
            recorded.depth,
            recorded.reference,
            recorded.mm_per_px,
            recorded.valid,
            recorded.press_depth_mm,
            recorded.rotation_deg,
            meta,
        )

    def ground_truth(self, grid: Grid) -> GroundTruth | None:
        """The given truth on ``grid``, else the recording's truth sampled at its nearest cells."""
        if self._truth is not None:
            return self._truth.ground_truth(grid)
        stored = self.run.read_truth()
        if stored is None:
            return None
        return _resample(stored, grid)

    def object_region(self) -> ObjectRegion | None:
        """Where objects can be, as the recording's rig said (None if it did not)."""
        region = self.run.config.get("object_region")
        return None if region is None else ObjectRegion.from_json(region)

    def footprint(self) -> SensorFootprint | None:
        """The recording rig's detection curve (None if it reported none, or ran before)."""
        curve = self.run.config.get("footprint")
        return None if curve is None else SensorFootprint.from_json(curve)

    def describe(self) -> Mapping[str, Any]:
        """What answers the presses: the recording and the radius (its ``identity``)."""
        recorded = self.run.config.get("rig", {})
        identity = {
            "rig": "ReplayRig",
            "source": str(self.run.path),
            "presses": self.presses,
            "radius_mm": self.radius_mm,
            "recorded_rig": recorded.get("identity", recorded.get("rig")),
        }
        return {"rig": "ReplayRig", "identity": identity, "spacing_mm": self.spacing_mm}


@dataclass(frozen=True)
class ReplayFactory:
    """The rig of a replayed sweep's episodes, picklable for worker processes.

    Attributes:
        run_dir: The recorded run directory every episode replays.
        radius_mm: The replay radius (None: the rig's default).
    """

    run_dir: str
    radius_mm: float | None = None

    def __call__(self, spec: EpisodeSpec) -> ReplayRig:
        """A replay rig for ``spec`` (its plate text is not needed: the recording is the plate)."""
        return ReplayRig(self.run_dir, radius_mm=self.radius_mm)


def _spacing(tree: cKDTree, positions: np.ndarray) -> float:
    """The median distance from a recorded press to its nearest neighbour, mm."""
    if len(positions) < 2:
        return 0.0
    distances, _ = tree.query(positions, k=2)
    return float(np.median(distances[:, 1]))


def _bounding_box(positions: np.ndarray) -> Workspace:
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    hi = np.maximum(hi, lo + 1e-6)  # a single press, or one row: a sliver, not an empty box
    return Workspace(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def _resample(stored: GroundTruth, grid: Grid) -> GroundTruth | None:
    """``stored`` at the nearest of its cells to each point of ``grid`` (None if outside it)."""
    sg = stored.grid
    half = 0.5 * max(_step(sg.xs), _step(sg.ys))
    inside = (
        grid.xs[0] >= sg.xs[0] - half
        and grid.xs[-1] <= sg.xs[-1] + half
        and grid.ys[0] >= sg.ys[0] - half
        and grid.ys[-1] <= sg.ys[-1] + half
    )
    if not inside:
        log.warning("the recording's ground truth does not cover the grid; no metrics")
        return None
    iy, ix = sg.index_of(grid.points())
    shape = grid.shape

    def take(raster: np.ndarray) -> np.ndarray:
        return raster[iy, ix].reshape(shape)

    return GroundTruth(grid, take(stored.beads), take(stored.clusters), take(stored.height))


def _step(axis: np.ndarray) -> float:
    return float(axis[1] - axis[0]) if axis.size > 1 else 0.0
