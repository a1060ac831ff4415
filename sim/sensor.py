"""The simulated DenseTact 2.0: MuJoCo depth pass of the relief, layered contact model, noise.

`DenseTact` composes the scene's depth pass (or its relief cache) with `sim.contact` and returns
the sensor's depth image; every parameter is a field of `SensorParams`.
"""

from __future__ import annotations

import functools
import math
import threading
import time

import cv2
import numpy as np

from palpate.explore.rig import Workspace
from palpate.sim.computed_relief import ComputedDepth
from palpate.sim.contact import ContactModel
from palpate.sim.depth import (
    DepthPass,
    OpenGLDepth,
    RangefinderDepth,
    ReliefCache,
    open_depth_pass,
)
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.plate import BeadConfiguration
from palpate.sim.scene import load_scene, park_position

__all__ = ["DenseTact", "SensorParams", "reference_image", "valid_mask"]


def _radius_mm(params: SensorParams) -> np.ndarray:
    """Distance of each image pixel centre from the sensor axis, mm."""
    n = params.image_px
    offsets = (np.arange(n) - (n - 1) / 2) * params.mm_per_px
    return np.hypot(offsets[None, :], offsets[:, None])


# Both images are read-only constants of the sensor's parameters, built at every new plate's
# sensor and every env reset: kept per parameters (a few MB each for the few sensors a process
# uses).
@functools.lru_cache(maxsize=8)
def reference_image(params: SensorParams) -> np.ndarray:
    """Return the undeformed sensor's depth image, float32 mm (read-only).

    Depth is how far the gel surface lies behind the plane of the dome's tip, along the axis:
    ``R - sqrt(R^2 - r^2)`` over the dome, R beyond it. Pressing pushes the gel further back, so
    a press reads ``reference + deformation``.
    """
    radius = params.dome_radius_mm
    r = np.minimum(_radius_mm(params), radius)
    image = (radius - np.sqrt(radius**2 - r**2)).astype(np.float32)
    image.flags.writeable = False
    return image


@functools.lru_cache(maxsize=8)
def valid_mask(params: SensorParams) -> np.ndarray:
    """Return the pixels that see the gel: the dome's footprint disc (read-only bool)."""
    mask = _radius_mm(params) <= params.dome_radius_mm
    mask.flags.writeable = False
    return mask


class DenseTact:
    """The sensor in its scene: renders the relief under a press and the gel's response.

    Args:
        configuration: The beads on the plate.
        plate: Plate geometry.
        params: Sensor parameters (with any mounting error: `physical` is the true sensor).
        workspace: Where presses may go (the relief cache covers it).
    """

    def __init__(
        self,
        configuration: BeadConfiguration,
        plate: PlateGeometry,
        params: SensorParams,
        workspace: Workspace,
    ) -> None:
        self.params = params
        # The physics is the true sensor's; with a mounting error the image is rendered at the
        # true pose (`relief`), and only the touch reports the nominal one.
        params = params.true_sensor()
        self.physical = params
        source = _depth_pass(configuration, plate, params)
        self.renderer = _renderer_name(source)
        self.depth_pass: DepthPass = source
        if params.relief == "cache":
            self.depth_pass = _relief_cache(
                source, configuration, plate, params, _cache_area(workspace, self.params)
            )
        self.contact = ContactModel(params, plate)
        self.reference = reference_image(params)
        self.valid = valid_mask(params)
        self._valid_u8 = self.valid.astype(np.uint8)  # cv2.copyTo's mask

    def relief(self, x: float, y: float) -> np.ndarray:
        """Return the relief height under a press at (x, y) on the contact grid, float32 mm.

        With a mounting error, the relief under the sensor's true axis (x + dx, y + dy), on its
        true pixel grid turned by its true rotation.
        """
        if self.params.mounted:
            assert isinstance(self.depth_pass, ReliefCache)
            return self.depth_pass.sample(*_mounted_grid(self.params, self.physical, x, y))
        relief = self.depth_pass.relief(x, y)
        n = self.params.contact_px
        if relief.shape[0] != n:
            relief = cv2.resize(relief, (n, n), interpolation=cv2.INTER_AREA)
        return relief

    def deformation(self, x: float, y: float) -> np.ndarray:
        """Return the noise-free gel deformation of a press at (x, y), image pixels, float32 mm."""
        return self._to_image(self.contact.deformation(self.relief(x, y)))

    def press(
        self, x: float, y: float, rng: np.random.Generator
    ) -> tuple[np.ndarray, dict[str, float]]:
        """Return the depth image of a press at (x, y) mm and its per-stage timings (s).

        The timings are ``depth_pass_s`` (relief, including any cache tiles rendered for this
        press) and ``contact_s`` (contact model, noise, resampling to the image).
        """
        start = time.perf_counter()
        relief = self.relief(x, y)
        rendered = time.perf_counter()
        contact = self.contact.deformation(relief) + self.contact.noise(rng)
        depth = self.reference + self._to_image(contact)
        step = self.params.quantization_mm
        if step > 0:
            depth = np.round(depth / np.float32(step)) * np.float32(step)
        done = time.perf_counter()
        return depth, {"depth_pass_s": rendered - start, "contact_s": done - rendered}

    def _to_image(self, contact: np.ndarray) -> np.ndarray:
        n = self.physical.image_px
        image = cv2.resize(contact, (n, n), interpolation=cv2.INTER_LINEAR)
        # The camera sees only the gel: nothing (neither deformation nor noise) outside the dome.
        # np.where's floats (+0 outside), in a fifth of its time on the 640 x 640 image.
        return cv2.copyTo(image, self._valid_u8, np.zeros_like(image))

    def close(self) -> None:
        """Release the depth pass."""
        self.depth_pass.close()


def _renderer_name(source: DepthPass) -> str:
    """What made the relief, as a run records it."""
    if isinstance(source, OpenGLDepth):
        return "opengl"
    return "computed" if isinstance(source, ComputedDepth) else "rangefinder"


def _depth_pass(
    configuration: BeadConfiguration, plate: PlateGeometry, physical: SensorParams
) -> DepthPass:
    if physical.renderer == "computed":
        return ComputedDepth(configuration, plate, physical)  # no scene to compile
    model = load_scene(configuration, plate, physical)
    return open_depth_pass(physical.renderer, model, park_position(plate), plate.tip_z_mm)


def _relief_cache(
    source: DepthPass,
    configuration: BeadConfiguration,
    plate: PlateGeometry,
    physical: SensorParams,
    area: Workspace,
) -> ReliefCache:
    """The relief cache of a scene; tiles that no bead reaches come from the shared blank plate.

    The camera is orthographic: a ray sees a bead only if it passes within the bead's radius of
    its centre, so a tile whose rays all pass farther (with two pixels to spare) casts the same
    rays as in the bead-free scene, which the ray caster answers bit for bit the same (each
    geom's hit is computed alone, and the nearest one wins). Only the rangefinder is shared: an
    OpenGL context belongs to its thread, and a rasterized depth buffer is not promised exact.
    """
    if not isinstance(source, RangefinderDepth) or configuration.count == 0:
        return ReliefCache(source, area)
    blank = _blank_cache(plate, physical, area)
    reach = plate.bead_radius_mm + 2 * source.mm_per_px
    centres = configuration.centres_mm(plate)
    rows, cols = blank.tiles
    free = [
        [_clear_of(blank.tile_extent(r, c), centres, reach) for c in range(cols)]
        for r in range(rows)
    ]
    return ReliefCache(source, area, blank=blank, free=np.array(free))


def _clear_of(extent: Workspace, centres: np.ndarray, reach_mm: float) -> bool:
    """Whether every point of ``extent`` lies farther than ``reach_mm`` from all ``centres``."""
    dx = np.maximum(np.maximum(extent.x_min - centres[:, 0], centres[:, 0] - extent.x_max), 0)
    dy = np.maximum(np.maximum(extent.y_min - centres[:, 1], centres[:, 1] - extent.y_max), 0)
    return bool(np.all(np.hypot(dx, dy) > reach_mm))


def _blank_cache(plate: PlateGeometry, physical: SensorParams, area: Workspace) -> ReliefCache:
    """The process's relief cache of the bead-free plate, shared by every scene on the same lattice.

    A sweep or a learning env meets plate after plate; each plate then renders only the tiles
    its beads reach, and the bead-free ones once per process.
    """
    key = (plate, physical, area)
    with _BLANKS_LOCK:
        cache = _BLANKS.pop(key, None)
        if cache is None:
            empty = BeadConfiguration.empty(plate)
            model = load_scene(empty, plate, physical)
            source = RangefinderDepth(model, park_position(plate), plate.tip_z_mm)
            cache = ReliefCache(source, area)
        _BLANKS[key] = cache  # most recently used last
        while len(_BLANKS) > _BLANKS_KEPT:
            _BLANKS.pop(next(iter(_BLANKS)))
    return cache


# The bead-free plates' relief caches by (plate, sensor, area): a few MB each (see _blank_cache).
_BLANKS: dict[tuple[PlateGeometry, SensorParams, Workspace], ReliefCache] = {}
_BLANKS_LOCK = threading.Lock()
_BLANKS_KEPT = 4


def _mounted_grid(
    mount: SensorParams, physical: SensorParams, x: float, y: float
) -> tuple[np.ndarray, np.ndarray]:
    """Workspace (x, y) mm of each contact pixel of a sensor whose axis is at (x, y) + offset."""
    n, pitch = physical.contact_px, physical.contact_mm_per_px
    offsets = (np.arange(n) - (n - 1) / 2) * pitch
    east, north = np.meshgrid(offsets, -offsets)  # row 0 at +y, column 0 at -x
    angle = math.radians(mount.mount_rotation_deg)
    c, s = math.cos(angle), math.sin(angle)
    xs = x + mount.mount_dx_mm + c * east - s * north
    ys = y + mount.mount_dy_mm + s * east + c * north
    return xs, ys


def _cache_area(workspace: Workspace, mount: SensorParams) -> Workspace:
    """The area the relief cache must cover: a turned or shifted image reaches beyond the press."""
    if not mount.mounted:
        return workspace
    half = mount.true_sensor().field_mm / 2
    reach = math.hypot(mount.mount_dx_mm, mount.mount_dy_mm) + (math.sqrt(2) - 1) * half + 1.0
    return Workspace(
        workspace.x_min - reach,
        workspace.x_max + reach,
        workspace.y_min - reach,
        workspace.y_max + reach,
    )
