"""The depth pass: the rigid relief under the sensor, rendered through MuJoCo, and its plate cache.

A pass returns, for a press at (x, y) mm, the height above the plate's top surface (mm) of the
rigid relief (bed, plate, beads; never the foam or the sensor) at each pixel of a square grid
centred on the axis, in the `Touch` pixel convention (row 0 at +y, column 0 at -x).
"""

from __future__ import annotations

import logging
import math
import os
import threading
from typing import Protocol

import cv2
import mujoco
import numpy as np

from palpate.explore.errors import ConfigurationError, RigError
from palpate.explore.rig import Workspace
from palpate.sim.scene import CAMERA, DEPTH_SENSOR, JOINTS, RELIEF_GROUP, Park

__all__ = [
    "GL_BACKENDS",
    "DepthPass",
    "OpenGLDepth",
    "RangefinderDepth",
    "ReliefCache",
    "open_depth_pass",
]

log = logging.getLogger(__name__)

GL_BACKENDS = ("egl", "osmesa", "glfw")
_MM = 1e-3
# Height reported where a ray hits nothing (it cannot happen over the bed): far below any press.
_NO_HIT_MM = -1e3


class DepthPass(Protocol):
    """Anything that renders the relief under the sensor.

    Attributes:
        size_px: Side of the square relief image, px.
        mm_per_px: Its pixel size, mm.
    """

    size_px: int
    mm_per_px: float

    def relief(self, x: float, y: float) -> np.ndarray:
        """Return the ``(size_px, size_px)`` float32 relief height (mm) around (x, y) mm."""
        ...

    def close(self) -> None:
        """Free what the pass holds (an OpenGL context)."""
        ...


class _GantryPass:
    """Shared part of the MuJoCo passes: a private model whose gantry puts the camera in place."""

    def __init__(self, model: mujoco.MjModel, park: Park, tip_z_mm: float) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self._camera = model.camera(CAMERA).id
        self._park = park
        self._tip_z_mm = tip_z_mm
        self._qpos = [model.jnt_qposadr[model.joint(name).id] for name in JOINTS]
        self.size_px = int(model.cam_resolution[self._camera][0])
        self.mm_per_px = float(model.cam_fovy[self._camera]) / self.size_px / _MM

    def _move(self, x: float, y: float) -> float:
        """Put the sensor tip at (x, y) at press height; return the camera's height, mm."""
        target = (x - self._park.x, y - self._park.y, self._tip_z_mm - self._park.z)
        for address, value in zip(self._qpos, target, strict=True):
            self.data.qpos[address] = value * _MM
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return float(self.data.cam_xpos[self._camera][2]) / _MM

    def _to_relief(self, camera_z_mm: float, depth_m: np.ndarray) -> np.ndarray:
        relief = camera_z_mm - depth_m / _MM
        return np.where(depth_m > 0, relief, _NO_HIT_MM).astype(np.float32)

    def close(self) -> None:
        """Nothing to free but memory."""


class RangefinderDepth(_GantryPass):
    """Depth pass through the camera's ``rangefinder`` sensor: plain ray casting, no OpenGL.

    MuJoCo's rangefinder skips the geoms of the camera's own body (the dome) and fully
    transparent geoms, but not geom groups, so this pass makes every geom outside the relief
    group transparent in its private copy of the model.
    """

    def __init__(self, model: mujoco.MjModel, park: Park, tip_z_mm: float) -> None:
        super().__init__(model, park, tip_z_mm)
        model.geom_rgba[model.geom_group != RELIEF_GROUP, 3] = 0.0
        sensor = model.sensor(DEPTH_SENSOR)
        self._address = int(sensor.adr[0])

    def relief(self, x: float, y: float) -> np.ndarray:
        """Return the relief around (x, y) mm (see `DepthPass`)."""
        camera_z = self._move(x, y)
        mujoco.mj_sensorPos(self.model, self.data)
        n = self.size_px
        depth = self.data.sensordata[self._address : self._address + n * n].reshape(n, n)
        return self._to_relief(camera_z, depth)


class OpenGLDepth(_GantryPass):
    """Depth pass through `mujoco.Renderer` depth rendering (needs an OpenGL backend)."""

    def __init__(self, model: mujoco.MjModel, park: Park, tip_z_mm: float) -> None:
        super().__init__(model, park, tip_z_mm)
        self._renderer = mujoco.Renderer(model, self.size_px, self.size_px)
        self._renderer.enable_depth_rendering()
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = 0
        self._option.geomgroup[RELIEF_GROUP] = 1

    def relief(self, x: float, y: float) -> np.ndarray:
        """Return the relief around (x, y) mm (see `DepthPass`)."""
        camera_z = self._move(x, y)
        self._renderer.update_scene(self.data, camera=self._camera, scene_option=self._option)
        return self._to_relief(camera_z, self._renderer.render().astype(np.float64))

    def close(self) -> None:
        """Release the OpenGL context."""
        self._renderer.close()


def open_depth_pass(
    renderer: str, model: mujoco.MjModel, park: Park, tip_z_mm: float
) -> RangefinderDepth | OpenGLDepth:
    """Open the pass ``renderer`` names (``"auto"``, ``"rangefinder"`` or ``"opengl"``).

    ``"auto"`` uses OpenGL when ``MUJOCO_GL`` names a backend and a context opens, else the
    rangefinder.

    Raises:
        RigError: ``"opengl"`` was asked for and no OpenGL context could be made.
    """
    backend = os.environ.get("MUJOCO_GL", "").lower()
    if renderer == "rangefinder" or (renderer == "auto" and backend not in GL_BACKENDS):
        return RangefinderDepth(model, park, tip_z_mm)
    if renderer not in ("auto", "opengl"):
        raise ConfigurationError(f"unknown renderer {renderer!r}", key="renderer")
    try:
        return OpenGLDepth(model, park, tip_z_mm)
    except Exception as error:  # the GL stack raises anything from ValueError to OSError
        if renderer == "opengl":
            raise RigError(
                f"no OpenGL depth pass (MUJOCO_GL={backend or 'unset'}): {error}"
            ) from error
        log.warning("OpenGL depth pass unavailable (%s); using the rangefinder", error)
        return RangefinderDepth(model, park, tip_z_mm)


class ReliefCache:
    """The relief of the whole workspace, rendered tile by tile with a depth pass, then sampled.

    The cache is one image on a lattice of the pass's pixel pitch; tile (i, j) is one pass with
    the sensor over its centre, rendered the first time a press needs it. A press is sampled by
    bilinear interpolation of the four lattice neighbours of each pixel, so a press on the
    lattice gives exactly the pass's own image. Tiles are fixed, so a press's relief does not
    depend on which presses came before.

    Args:
        source: The depth pass that renders a tile.
        workspace: The area the cache covers, mm.
        blank: A cache on the same lattice of a scene that differs only by what lies outside
            the ``free`` tiles (the bead-free plate): those tiles are copied from it, rendered
            there once for every scene that shares it.
        free: ``(rows, cols)`` bool, the tiles to copy from ``blank`` (see `tile_extent`).
    """

    def __init__(
        self,
        source: DepthPass,
        workspace: Workspace,
        blank: ReliefCache | None = None,
        free: np.ndarray | None = None,
    ) -> None:
        self.source = source
        self.size_px = source.size_px
        self.mm_per_px = source.mm_per_px
        n, pitch = self.size_px, self.mm_per_px
        half = (n - 1) / 2 * pitch
        # Lattice column 0 lies two pixels beyond the leftmost pixel any press can need.
        self._x0 = workspace.x_min - half - 2 * pitch
        self._y0 = workspace.y_max + half + 2 * pitch
        cols = math.ceil((workspace.width + 2 * half + 4 * pitch) / pitch) + 2
        rows = math.ceil((workspace.height + 2 * half + 4 * pitch) / pitch) + 2
        self._tiles = (math.ceil(rows / n), math.ceil(cols / n))
        self._built = np.zeros(self._tiles, dtype=bool)
        self._image = np.zeros((self._tiles[0] * n, self._tiles[1] * n), dtype=np.float32)
        self.workspace = workspace
        self._blank, self._free = blank, np.zeros(self._tiles, dtype=bool)
        if blank is not None:
            if (blank._x0, blank._y0, blank._image.shape) != (
                self._x0,
                self._y0,
                self._image.shape,
            ):
                raise ValueError("the blank relief cache lies on another lattice")
            if free is not None:
                self._free = np.asarray(free, dtype=bool).reshape(self._tiles)
        # The source's model is one MjData: two threads rendering at once would garble both.
        self._lock = threading.Lock()

    @property
    def tiles_built(self) -> int:
        """Number of tiles rendered so far."""
        return int(self._built.sum())

    @property
    def tile_count(self) -> int:
        """Number of tiles that cover the workspace."""
        return int(self._built.size)

    @property
    def tiles(self) -> tuple[int, int]:
        """The tile lattice, (rows, cols); row 0 at +y, column 0 at -x."""
        return self._tiles

    def tile_extent(self, tile_row: int, tile_col: int) -> Workspace:
        """The rectangle of a tile's pixel centres, mm: every ray the tile's pass casts."""
        n, pitch = self.size_px, self.mm_per_px
        x0 = self._x0 + tile_col * n * pitch
        y1 = self._y0 - tile_row * n * pitch
        return Workspace(x0, x0 + (n - 1) * pitch, y1 - (n - 1) * pitch, y1)

    def build_all(self) -> None:
        """Render every tile now rather than on first use."""
        for tile_row in range(self._tiles[0]):
            for tile_col in range(self._tiles[1]):
                self._ensure(tile_row, tile_col)

    def relief(self, x: float, y: float) -> np.ndarray:
        """Return the relief around (x, y) mm, as the source pass would render it."""
        n = self.size_px
        fu = (x - self._x0) / self.mm_per_px - (n - 1) / 2
        fv = (self._y0 - y) / self.mm_per_px - (n - 1) / 2
        u0, v0 = math.floor(fu), math.floor(fv)
        rows, cols = self._image.shape
        if min(u0, v0) < 0 or v0 + n >= rows or u0 + n >= cols:
            raise RigError(f"({x:.3f}, {y:.3f}) mm lies outside the relief cache")
        for tile_row in range(v0 // n, (v0 + n) // n + 1):
            for tile_col in range(u0 // n, (u0 + n) // n + 1):
                self._ensure(tile_row, tile_col)
        a, b = np.float32(fu - u0), np.float32(fv - v0)
        img = self._image
        top = (1 - a) * img[v0 : v0 + n, u0 : u0 + n] + a * img[v0 : v0 + n, u0 + 1 : u0 + 1 + n]
        low = img[v0 + 1 : v0 + 1 + n, u0 : u0 + n] * (1 - a)
        low += a * img[v0 + 1 : v0 + 1 + n, u0 + 1 : u0 + 1 + n]
        return (1 - b) * top + b * low

    def sample(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """The relief at arbitrary workspace points (x, y mm, any equal shapes), float32 mm.

        Bilinear between lattice points, as `relief`; for a sensor whose image is turned or
        scaled against the lattice (a mounting error).

        Raises:
            RigError: A point lies outside the cache.
        """
        fu = ((np.asarray(xs) - self._x0) / self.mm_per_px).astype(np.float32)
        fv = ((self._y0 - np.asarray(ys)) / self.mm_per_px).astype(np.float32)
        n = self.size_px
        rows, cols = self._image.shape
        if fu.min() < 0 or fv.min() < 0 or fu.max() >= cols - 1 or fv.max() >= rows - 1:
            raise RigError("a point of the press lies outside the relief cache")
        for tile_row in range(int(fv.min()) // n, int(fv.max()) // n + 1):
            for tile_col in range(int(fu.min()) // n, int(fu.max()) // n + 1):
                self._ensure(tile_row, tile_col)
        return cv2.remap(self._image, fu, fv, cv2.INTER_LINEAR)

    def tile(self, tile_row: int, tile_col: int) -> np.ndarray:
        """The ``(size_px, size_px)`` relief of one tile (rendered now if not yet), float32 mm."""
        self._ensure(tile_row, tile_col)
        n = self.size_px
        return self._image[tile_row * n : (tile_row + 1) * n, tile_col * n : (tile_col + 1) * n]

    def _ensure(self, tile_row: int, tile_col: int) -> None:
        if self._built[tile_row, tile_col]:
            return
        with self._lock:
            if self._built[tile_row, tile_col]:
                return  # another thread rendered it while this one waited
            n, pitch = self.size_px, self.mm_per_px
            rows = slice(tile_row * n, (tile_row + 1) * n)
            cols = slice(tile_col * n, (tile_col + 1) * n)
            if self._blank is not None and self._free[tile_row, tile_col]:
                self._image[rows, cols] = self._blank.tile(tile_row, tile_col)
            else:
                x = self._x0 + (tile_col * n + (n - 1) / 2) * pitch
                y = self._y0 - (tile_row * n + (n - 1) / 2) * pitch
                self._image[rows, cols] = self.source.relief(x, y)
            self._built[tile_row, tile_col] = True

    def close(self) -> None:
        """Close the source pass."""
        self.source.close()
