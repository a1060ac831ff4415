"""A map drawn on the sites objects sit on: each site's probability as the region it would cover.

`SiteMap` turns one probability per site (the classifier's at the hole centres) into a map on a
grid, drawn the way the ground truth draws its clusters: object discs closed by half the pitch.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.spatial import cKDTree

from palpate.explore.errors import DataError
from palpate.explore.method.gp import LaplaceGPC, probit_average
from palpate.explore.rig import Grid, ObjectRegion

__all__ = ["SiteMap"]


class SiteMap:
    """Site probabilities drawn on a grid as the union of object discs, closed by half the pitch.

    A cell's value is the largest t for which it lies in the region that the sites of p >= t
    would cover if they held objects: the discs of the region's radius around them, closed (a
    dilation, then an erosion) by a disc of ``closing_mm``, as the ground truth's ``clusters``
    mask joins neighbouring beads (ARCHITECTURE.md, "Metrics"). So ``{map > 0.5}`` is the
    clusters mask of the sites the classifier calls present (to the grid's resolution, below),
    and a cell no site's disc or closing reaches is 0: objects sit on sites only.

    Grey-level closing commutes with thresholds, so the whole map is one dilation (each cell
    takes the highest p of the sites within radius + closing) and one erosion by the closing
    disc, both on the grid, and the discs themselves drawn exactly. The erosion samples the
    closing disc at grid points only, which would count a cell as covered up to about half a
    step beyond the continuous closing, so the dilation reaches 0.4 steps less: against the
    ground truth's closing on a 0.1 mm raster, random plates at 0.5 mm then get no cell too
    many and miss 1-2 % of the clusters' cells, in the gaps' rims.

    Args:
        region: The sites and the objects' radius (`Rig.object_region`).
        grid: The grid to draw on (evenly spaced along each axis).
        closing_mm: Radius of the closing disc, mm; None: half the smallest distance between
            two sites (the perforated plate's half pitch, 4.25 mm).

    Raises:
        DataError: The grid is not evenly spaced, or the closing radius is negative.
    """

    def __init__(self, region: ObjectRegion, grid: Grid, closing_mm: float | None = None) -> None:
        sites = np.asarray(region.sites, dtype=float)
        if closing_mm is None:
            distance, _ = cKDTree(sites).query(sites, k=2)
            closing_mm = 0.5 * float(distance[:, 1].min())
        if not (math.isfinite(closing_mm) and closing_mm >= 0):
            raise DataError(f"the closing radius must be >= 0 mm, got {closing_mm!r}")
        self.region, self.grid, self.closing_mm = region, grid, float(closing_mm)
        self.sites = sites
        step_x, step_y = _step(grid.xs, "x"), _step(grid.ys, "y")
        # The dilation reaches closing_mm beyond the grid, so that the erosion sees the real
        # cover there (the ground truth's closing does not stop at the workspace's edge).
        self._pad = (math.ceil(self.closing_mm / step_y), math.ceil(self.closing_mm / step_x))
        xs = grid.xs[0] + step_x * np.arange(-self._pad[1], grid.xs.size + self._pad[1])
        ys = grid.ys[0] + step_y * np.arange(-self._pad[0], grid.ys.size + self._pad[0])
        self._padded_shape = (ys.size, xs.size)
        gx, gy = np.meshgrid(xs, ys)
        tree = cKDTree(sites)
        reach = max(region.radius_mm + self.closing_mm - 0.4 * min(step_x, step_y), 0.0)
        padded = np.column_stack([gx.ravel(), gy.ravel()])
        most = int(tree.query_ball_point(padded, reach, return_length=True).max())
        # Each padded cell's sites (the discs grown by the closing radius that cover it), the
        # missing ones as the sentinel k, whose rank is below every site's.
        _, reached = tree.query(padded, k=max(most, 1), distance_upper_bound=reach)
        self._reached = np.ascontiguousarray(reached.reshape(gx.size, -1).T)  # (most, cells)
        self._kernel = _disc(self.closing_mm, step_x, step_y)
        cells = grid.points()
        distance, nearest = tree.query(cells)
        self._in_disc = np.flatnonzero(distance < region.radius_mm)
        self._disc_site = nearest[self._in_disc]

    def draw(self, p_sites: np.ndarray) -> np.ndarray:
        """``(ny, nx)`` map of one probability per site (in `region.sites` order).

        Raises:
            DataError: ``p_sites`` has the wrong length or leaves [0, 1].
        """
        p = np.asarray(p_sites, dtype=float).reshape(-1)
        if p.size != self.sites.shape[0]:
            raise DataError(f"{p.size} site probabilities for {self.sites.shape[0]} sites")
        if not np.all((p >= 0) & (p <= 1)):
            raise DataError("site probabilities must lie in [0, 1]")
        # Closing by ranks (uint16, which OpenCV erodes fastest) is closing by p: a min or a max
        # commutes with the order-keeping map from rank to p.
        values = np.append(p, 0.0)
        order = np.argsort(values, kind="stable")
        dtype = np.uint16 if values.size <= 1 << 16 else np.float64
        rank = np.empty(values.size, dtype=dtype)
        rank[order] = np.arange(values.size, dtype=dtype)
        rank[-1] = 0  # the sentinel (no site): below every site, or tied with p = 0
        cover = np.take(rank, self._reached).max(axis=0).reshape(self._padded_shape)
        eroded = cv2.erode(cover, self._kernel, borderType=cv2.BORDER_REPLICATE)
        closed = values[order][eroded.astype(np.intp)]
        (top, left), (ny, nx) = self._pad, self.grid.shape
        out = np.ascontiguousarray(closed[top : top + ny, left : left + nx])
        flat = out.ravel()
        flat[self._in_disc] = np.maximum(flat[self._in_disc], p[self._disc_site])
        return out

    def site_probability(self, gp: LaplaceGPC) -> np.ndarray:
        """``(k,)`` the classifier's presence probability at each site."""
        return probit_average(*gp.latent(self.sites))

    def of(self, gp: LaplaceGPC) -> np.ndarray:
        """The map of the classifier's probabilities at the sites (`draw` of them)."""
        return self.draw(self.site_probability(gp))


def _step(ticks: np.ndarray, axis: str) -> float:
    """The grid's spacing along one axis, mm."""
    if ticks.size < 2:
        raise DataError(f"a site map needs at least two grid points along {axis}")
    steps = np.diff(ticks)
    if not np.allclose(steps, steps[0], rtol=1e-9, atol=1e-9) or steps[0] <= 0:
        raise DataError(f"a site map needs a grid evenly spaced along {axis}")
    return float(steps[0])


def _disc(radius_mm: float, step_x: float, step_y: float) -> np.ndarray:
    """The grid points within ``radius_mm`` of a cell, as an erosion kernel (uint8)."""
    ry, rx = math.floor(radius_mm / step_y + 1e-9), math.floor(radius_mm / step_x + 1e-9)
    j, i = np.mgrid[-ry : ry + 1, -rx : rx + 1]
    inside = (i * step_x) ** 2 + (j * step_y) ** 2 <= radius_mm**2 + 1e-9
    return inside.astype(np.uint8)
