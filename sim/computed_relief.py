"""The rigid relief computed from its shapes: round holes, spherical beads, the bed below.

`ComputedDepth` is a depth pass (`sim.depth.DepthPass`) without MuJoCo: exact for the circles
and spheres the scene's mesh and geoms approximate, and far faster than ray casting.
"""

from __future__ import annotations

import numpy as np

from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.plate import BeadConfiguration

__all__ = ["ComputedDepth", "relief_at"]

# What a ray past the bed would report in the MuJoCo passes (`sim.depth`): far below any press.
_NO_HIT_MM = -1e3


def relief_at(
    xs: np.ndarray,
    ys: np.ndarray,
    configuration: BeadConfiguration,
    plate: PlateGeometry,
    bed_margin_mm: float,
) -> np.ndarray:
    """Height of the rigid relief above the plate's top surface at workspace points, mm.

    What a vertical ray from above meets first: a bead's cap (a sphere of the bead's radius
    centred `PlateGeometry.bead_centre_z_mm` above its hole's centre), else the plate's top
    surface (z = 0) outside the holes, else the CNC bed (z = -thickness) through a hole or
    beside the plate, and nothing beyond the bed (``-1000``), as in `sim.scene`.

    Args:
        xs: Workspace x, mm (any shape).
        ys: Workspace y, mm (the same shape).
        configuration: The beads on the plate.
        plate: Plate geometry.
        bed_margin_mm: How far the bed reaches beyond the plate on every side, mm (the
            scene's: the sensor's field).

    Returns:
        float64 heights, mm, of the shape of ``xs``.
    """
    x, y = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    # Beads are narrower than the pitch, so only the nearest hole (and its bead) can be under
    # a point: one hole per point, found by rounding, and no search.
    col = np.clip(np.rint((x - plate.first_hole_x_mm) / plate.pitch_mm), 0, plate.cols - 1)
    row = np.clip(np.rint((y - plate.first_hole_y_mm) / plate.pitch_mm), 0, plate.rows - 1)
    dx = x - plate.hole_x_mm(col)
    dy = y - plate.hole_y_mm(row)
    r2 = dx * dx + dy * dy
    on_plate = (x >= 0) & (x <= plate.width_mm) & (y >= 0) & (y <= plate.height_mm)
    on_bed = (
        (x >= -bed_margin_mm)
        & (x <= plate.width_mm + bed_margin_mm)
        & (y >= -bed_margin_mm)
        & (y <= plate.height_mm + bed_margin_mm)
    )
    surface = np.where(on_plate & (r2 >= plate.hole_radius_mm**2), 0.0, -plate.thickness_mm)
    surface = np.where(on_bed, surface, _NO_HIT_MM)
    occupied = np.asarray(configuration.occupied, dtype=bool)[row.astype(int), col.astype(int)]
    cap2 = plate.bead_radius_mm**2 - r2
    under_bead = occupied & (cap2 > 0)
    cap = plate.bead_centre_z_mm + np.sqrt(np.where(under_bead, cap2, 0.0))
    return np.where(under_bead, np.maximum(surface, cap), surface)


class ComputedDepth:
    """A depth pass that computes the relief from the plate's and beads' shapes (no ray casting).

    The same grid as the MuJoCo passes: ``depth_px`` squared pixels of ``depth_mm_per_px``
    centred on the press, row 0 at +y, column 0 at -x. It matches the rangefinder's relief to
    float32 rounding except within the mesh's polygon sagitta of an empty hole's rim (the
    mesh's holes are 32-gons; tests/sim/test_computed_relief.py).

    Args:
        configuration: The beads on the plate.
        plate: Plate geometry.
        params: The (true) sensor: its depth grid, and its field, which is how far the scene's
            bed reaches beyond the plate.
    """

    def __init__(
        self, configuration: BeadConfiguration, plate: PlateGeometry, params: SensorParams
    ) -> None:
        self.configuration = configuration
        self.plate = plate
        self.size_px = params.depth_px
        self.mm_per_px = params.depth_mm_per_px
        self._bed_margin_mm = params.field_mm
        self._offsets = (np.arange(self.size_px) - (self.size_px - 1) / 2) * self.mm_per_px

    def relief(self, x: float, y: float) -> np.ndarray:
        """Return the ``(size_px, size_px)`` float32 relief height (mm) around (x, y) mm."""
        xs = (x + self._offsets)[None, :]
        ys = (y - self._offsets)[:, None]
        xs, ys = np.broadcast_arrays(xs, ys)
        heights = relief_at(xs, ys, self.configuration, self.plate, self._bed_margin_mm)
        return heights.astype(np.float32)

    def close(self) -> None:
        """Nothing to free."""
