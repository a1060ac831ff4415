"""Ground-truth rasters of a bead layout on any workspace grid: bead discs, clusters, heights.

Works from the hole occupancy and the plate geometry alone, so a plate file gives ground truth
without a simulator.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from palpate.explore.rig import Grid, GroundTruth
from palpate.sim.geometry import PlateGeometry

__all__ = ["CLOSING_RASTER_MM", "ground_truth"]

# Resolution of the auxiliary raster on which the cluster closing is computed, mm: the closing's
# boundary is accurate to about this, well below the 0.5 mm metric grid.
CLOSING_RASTER_MM = 0.1


def ground_truth(occupied: np.ndarray, grid: Grid, plate: PlateGeometry) -> GroundTruth:
    """Return the ground truth of the beads in ``occupied`` on ``grid``.

    - ``beads``: inside a bead's footprint disc (bead radius around an occupied hole centre);
    - ``clusters``: the bead discs closed (dilation then erosion) with a disc of half the hole
      pitch, so the gaps between neighbouring beads of a cluster count as present;
    - ``height``: the bead's top surface above the plate,
      ``centre_z + sqrt(R^2 - r^2)`` inside ``r < R``, 0 elsewhere.

    Args:
        occupied: ``(rows, cols)`` bool, True where a hole holds a bead.
        grid: Workspace grid to raster on (any spacing, mm).
        plate: The plate geometry.
    """
    gx, gy = np.meshgrid(grid.xs, grid.ys)
    row, col = plate.nearest_hole(gx, gy)
    # Bead discs are narrower than the pitch, so only the nearest hole can cover a point.
    r2 = (gx - plate.hole_x_mm(col)) ** 2 + (gy - plate.hole_y_mm(row)) ** 2
    radius = plate.bead_radius_mm
    beads = occupied[row, col] & (r2 < radius**2)
    height = np.where(
        beads, plate.bead_centre_z_mm + np.sqrt(np.clip(radius**2 - r2, 0.0, None)), 0.0
    )
    clusters = beads | _closed_discs(occupied, grid, plate)
    return GroundTruth(grid=grid, beads=beads, clusters=clusters, height=height)


def _closed_discs(occupied: np.ndarray, grid: Grid, plate: PlateGeometry) -> np.ndarray:
    """Return, on ``grid``, the closing of the bead discs by a disc of half a pitch.

    With A the union of bead discs (radius a) and B the structuring disc (radius b), a point is
    in the closing unless some disc of radius b around it misses A, that is unless it lies within
    b of the free set F = {z : |z - c| > a + b for every bead centre c}. F is rastered finely and
    a Euclidean distance transform gives each point's distance to it.
    """
    if not occupied.any():
        return np.zeros(grid.shape, dtype=bool)
    occupied = np.ascontiguousarray(occupied, dtype=bool)
    distance_mm, x0, y0 = _free_distance(occupied.tobytes(), occupied.shape, plate)
    return _sample(distance_mm, x0, y0, CLOSING_RASTER_MM, grid) > plate.pitch_mm / 2


# A rig draws its truth on two grids (the metric grid, and the env's candidate grid for its fast
# reward) from the same raster, whose distance transform is most of the cost: the last few kept.
@functools.lru_cache(maxsize=4)
def _free_distance(
    occupied: bytes, shape: tuple[int, int], plate: PlateGeometry
) -> tuple[np.ndarray, float, float]:
    """The distance to F on the fine raster (read-only), mm, and the raster's origin (x0, y0)."""
    rows, cols = np.nonzero(np.frombuffer(occupied, dtype=bool).reshape(shape))
    centres = plate.hole_centres_mm(rows, cols)
    a, b = plate.bead_radius_mm, plate.pitch_mm / 2
    step = CLOSING_RASTER_MM
    # F only matters within b of a point that is within a + b of a bead centre.
    reach = a + 2 * b + 2 * step
    x0, y0 = centres.min(axis=0) - reach
    nx, ny = (np.ceil((centres.max(axis=0) + reach - (x0, y0)) / step).astype(int) + 1).tolist()
    near = _union_of_discs(centres, a + b, x0, y0, step, (ny, nx))
    distance_mm = cv2.distanceTransform(near, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * step
    distance_mm.flags.writeable = False
    return distance_mm, float(x0), float(y0)


def _union_of_discs(
    centres: np.ndarray, radius: float, x0: float, y0: float, step: float, shape: tuple[int, int]
) -> np.ndarray:
    """Raster of a union of discs (uint8, 1 inside); pixel (j, i) is at x0 + i step, y0 + j step."""
    mask = np.zeros(shape, dtype=np.uint8)
    half = math.ceil(radius / step) + 1
    offsets = np.arange(-half, half + 1)
    for cx, cy in centres:
        ci, cj = round((cx - x0) / step), round((cy - y0) / step)
        xs = x0 + (ci + offsets) * step - cx
        ys = y0 + (cj + offsets) * step - cy
        disc = (xs[None, :] ** 2 + ys[:, None] ** 2 <= radius**2).astype(np.uint8)
        window = mask[cj - half : cj + half + 1, ci - half : ci + half + 1]
        np.maximum(window, disc, out=window)
    return mask


def _sample(raster: np.ndarray, x0: float, y0: float, step: float, grid: Grid) -> np.ndarray:
    """Bilinear samples of ``raster`` at the grid points; 0 outside the raster."""
    ny, nx = raster.shape
    fx = (grid.xs - x0) / step
    fy = (grid.ys - y0) / step
    map_x = np.broadcast_to(fx[None, :], grid.shape).astype(np.float32)
    map_y = np.broadcast_to(fy[:, None], grid.shape).astype(np.float32)
    inside = (map_x >= 0) & (map_x <= nx - 1) & (map_y >= 0) & (map_y <= ny - 1)
    values = cv2.remap(raster, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return np.where(inside, values, 0.0)
