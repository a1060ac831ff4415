"""Every parameter of the simulated DenseTact sensor, in one documented dataclass (`SensorParams`).

Re-exported as `sim.sensor.SensorParams` and `sim.SensorParams`; the testbed's geometry (foam
thickness, press depth, beads) is `sim.geometry.PlateGeometry`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields, replace

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.footprint import Footprint
from palpate.explore.rig import SensorFootprint
from palpate.sim.calibration import (
    CALIBRATIONS,
    CONTACT_CONSTANTS,
    DEFAULT_CALIBRATION,
    PAPER,
    calibration,
)

__all__ = [
    "FOOTPRINT_DEPTHS_MM",
    "RELIEF_MODES",
    "RENDERERS",
    "SensorParams",
    "footprint_depths_mm",
    "measured_footprint",
    "sensor_footprint",
]

RELIEF_MODES = ("cache", "direct")
RENDERERS = ("auto", "rangefinder", "opengl", "computed")
_SIGNED = frozenset({"mount_dx_mm", "mount_dy_mm", "mount_rotation_deg"})


@dataclass(frozen=True)
class SensorParams:
    """The simulated sensor: image, dome, depth pass, foam/gel contact law, noise.

    The defaults reproduce the paper's physics (ARCHITECTURE.md, Testbed): about 0.5 mm of gel
    deformation on bare foam, a 2.7 mm peak over a bead under the axis, beads detected out to about
    6 mm off the axis, and no false cluster on bare foam with a 4 mm^2 minimum cluster area.

    Attributes:
        image_px: Side of the square depth image the sensor reports, px (DenseTact: 640).
        mm_per_px: Image scale in the workspace plane, mm per px (35.2 mm field by default).
        dome_radius_mm: Radius of the gel dome; its footprint disc is the valid pixel mask.
        contact_px: Side of the grid the contact model runs on, px. The gel spreads a press over
            `spread_mm`, so a 0.22 mm grid (160 px) resolves everything the image shows; the
            result is resampled to `image_px`.
        relief: ``"cache"``: render the rigid relief of the whole plate once (lazily, in
            sensor-sized tiles through the same MuJoCo depth pass) and sample it per press;
            ``"direct"``: one MuJoCo depth pass per press. The relief does not change between
            presses; the cache samples it in well under a millisecond where a 160 x 160
            rangefinder pass takes some 30 ms (benchmarks/speed_sim.py), and gives the same
            deformation to within a few hundredths of a mm.
        renderer: Depth pass: ``"rangefinder"`` (MuJoCo camera rangefinder, no OpenGL needed),
            ``"opengl"`` (`mujoco.Renderer` depth; needs ``MUJOCO_GL=egl``, ``osmesa`` or
            ``glfw``), or ``"auto"``: OpenGL when ``MUJOCO_GL`` names a backend that works,
            else the rangefinder. The default is the rangefinder so that a seed gives the same
            images on every machine: the two passes agree to about 0.02 mm, not bit for bit,
            and with the relief cache OpenGL only saves about a second of cache building.
            ``"computed"`` (`sim.computed_relief`): no ray casting, the relief computed from
            the round holes and spherical beads; it matches the rangefinder to float32
            rounding except on the rims of empty holes (the mesh's holes are 32-gons), a
            bead's silhouette, and the few rays the ray caster loses along the mesh's edges.
        depth_supersample: Depth-pass rays per contact pixel along each axis; above 1 the
            relief is rendered finer and area-averaged onto the contact grid.
        calibration: The named set of contact constants (`sim.calibration.CALIBRATIONS`) the
            seven constants below come from: ``"paper"`` (the default, tuned to the paper's
            figures) or ``"reference"`` (fitted to the reference press). While the seven are
            exactly some calibration's, they are set to the named one's (so
            ``SensorParams(calibration="reference")`` and ``replace(p, calibration="paper")``
            do what they say); a constant given otherwise is kept, a variation of the named
            calibration.
        foam_plateau_kpa: Foam plateau (collapse) stress, kPa.
        foam_modulus_mpa: Foam initial slope (Young's modulus), MPa.
        foam_densification_strain: Compressive strain where the foam starts to densify.
        foam_densification_mpa: Densification coefficient C of
            ``C (strain - densification_strain)^2 / (1 - strain)``, MPa.
        gel_modulus_mpa: Gel elastic modulus, MPa.
        gel_thickness_mm: Gel layer thickness, mm (the gel's stress is E delta / thickness).
        spread_mm: Lateral spread of the gel's indentation (Gaussian sigma), mm.
        noise_mm: Standard deviation of the depth noise, mm.
        noise_correlation_mm: Correlation length of the noise (Gaussian sigma), mm.
        quantization_mm: Depth quantization step, mm; 0 reports depths unquantized.
        table_points: Samples of the per-pixel foam/gel balance table over the gap.
        mount_dx_mm: Mounting error: where the sensor's axis really is along x, relative to
            the press position the rig reports, mm (a sensor off the spindle axis).
        mount_dy_mm: The same along y, mm.
        mount_scale: The image's true scale over the `mm_per_px` the touches report (1.03:
            each pixel really spans 3 % more).
        mount_rotation_deg: The image's true rotation against the workspace (the touches
            report 0), degrees counter-clockwise. With any mounting error the image is rendered
            at the true pose while the touch reports the nominal one; it needs the relief cache.
    """

    image_px: int = 640
    mm_per_px: float = 0.055
    dome_radius_mm: float = 17.0
    contact_px: int = 160
    relief: str = "cache"
    renderer: str = "rangefinder"
    depth_supersample: int = 1
    calibration: str = DEFAULT_CALIBRATION
    foam_plateau_kpa: float = PAPER.foam_plateau_kpa
    foam_modulus_mpa: float = PAPER.foam_modulus_mpa
    foam_densification_strain: float = PAPER.foam_densification_strain
    foam_densification_mpa: float = PAPER.foam_densification_mpa
    gel_modulus_mpa: float = PAPER.gel_modulus_mpa
    gel_thickness_mm: float = PAPER.gel_thickness_mm
    spread_mm: float = PAPER.spread_mm
    noise_mm: float = 0.3
    noise_correlation_mm: float = 1.0
    quantization_mm: float = 0.0
    table_points: int = 4096
    mount_dx_mm: float = 0.0
    mount_dy_mm: float = 0.0
    mount_scale: float = 1.0
    mount_rotation_deg: float = 0.0

    def __post_init__(self) -> None:
        for spec in fields(self):
            value = getattr(self, spec.name)
            if spec.type == "int":
                _check_int(spec.name, value)
            elif spec.type == "float":
                _check_float(spec.name, value, signed=spec.name in _SIGNED)
        self._apply_calibration()
        for name, choices in (("relief", RELIEF_MODES), ("renderer", RENDERERS)):
            if getattr(self, name) not in choices:
                raise ConfigurationError(
                    f"{name} must be one of {choices}, got {getattr(self, name)!r}", key=name
                )
        self._check_ranges()

    def _apply_calibration(self) -> None:
        named = calibration(self.calibration).constants()
        current = {name: getattr(self, name) for name in CONTACT_CONSTANTS}
        presets = [c.constants() for c in CALIBRATIONS.values()]
        if current != named and current in presets:
            for name, value in named.items():
                object.__setattr__(self, name, value)  # frozen: set once, while initialising

    def _check_ranges(self) -> None:
        positive: tuple[str, ...] = (
            "mm_per_px",
            "dome_radius_mm",
            "foam_modulus_mpa",
            "foam_densification_mpa",
        )
        positive += ("mount_scale",)
        positive += ("gel_modulus_mpa", "gel_thickness_mm", "foam_plateau_kpa")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigurationError(f"{name} must be positive", key=name)
        if not 0 < self.foam_densification_strain < 1:
            raise ConfigurationError(
                "foam_densification_strain must lie strictly between 0 and 1",
                key="foam_densification_strain",
            )
        if self.contact_px > self.image_px:
            raise ConfigurationError("contact_px must not exceed image_px", key="contact_px")
        if self.mounted and self.relief != "cache":
            raise ConfigurationError(
                "a mounting error is rendered from the relief cache: use relief='cache'",
                key="relief",
            )
        if self.table_points < 16:
            raise ConfigurationError("table_points must be at least 16", key="table_points")
        if 2 * self.dome_radius_mm > self.field_mm:
            raise ConfigurationError(
                f"the {2 * self.dome_radius_mm:g} mm dome does not fit the image's "
                f"{self.field_mm:g} mm field (image_px x mm_per_px)",
                key="dome_radius_mm",
            )

    @property
    def mounted(self) -> bool:
        """Whether a mounting error is injected (the image is not where the touch says)."""
        return (self.mount_dx_mm, self.mount_dy_mm, self.mount_scale, self.mount_rotation_deg) != (
            0.0,
            0.0,
            1.0,
            0.0,
        )

    def true_sensor(self) -> SensorParams:
        """The sensor as it really is: the true scale, and no mounting error left to apply."""
        return replace(
            self,
            mm_per_px=self.mm_per_px * self.mount_scale,
            mount_dx_mm=0.0,
            mount_dy_mm=0.0,
            mount_scale=1.0,
            mount_rotation_deg=0.0,
        )

    @property
    def field_mm(self) -> float:
        """Side of the image's field of view in the workspace plane, mm."""
        return self.image_px * self.mm_per_px

    @property
    def contact_mm_per_px(self) -> float:
        """Pixel size of the contact-model grid, mm."""
        return self.field_mm / self.contact_px

    @property
    def depth_px(self) -> int:
        """Side of the depth-pass image, px (rays per axis)."""
        return self.contact_px * self.depth_supersample

    @property
    def depth_mm_per_px(self) -> float:
        """Pixel size of the depth pass, mm."""
        return self.field_mm / self.depth_px


def _check_int(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigurationError(f"{name} must be a positive integer, got {value!r}", key=name)


def _check_float(name: str, value: object, signed: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        ok = False
    else:
        ok = math.isfinite(value) and (signed or value >= 0)
    if not ok:
        kind = "a finite" if signed else "a non-negative"
        raise ConfigurationError(f"{name} must be {kind} number, got {value!r}", key=name)


# Each calibration's footprint, measured by benchmarks/footprint.py: presses felt a lone bead at
# offsets 0, 0.5, ..., 10 mm from the press axis, by press depth (mm), as (presses an offset,
# felt counts). The 12 mm press, which the rig uses, was measured around nine holes in eight
# directions (`--holes ... --around`: results/footprint_around.json and
# footprint_around_reference.json, the nine holes' counts summed; 96 noise seeds x 8 directions x
# 9 holes): the one-hole curve of 288 presses (which are among these) sat near the top of its
# interval at 6 mm, where a press between four holes sits, 0.83 against 0.81. The other depths are
# one hole's, three directions (results/footprint.json, footprint_reference.json: 96 seeds x 3).
# Paper: below 11 mm the sensor barely feels a bead; its 12 mm press feels one out to about
# 5.2 mm for sure (P >= 0.95) and 6.8 mm half the time.
_FOOTPRINT_STEP_MM = 0.5
_ONE_HOLE, _AROUND = 288, 6912
# fmt: off
_FOOTPRINT_FELT: dict[str, dict[float, tuple[int, tuple[int, ...]]]] = {
    "paper": {
        8.0: (_ONE_HOLE, (0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0)),
        10.0: (_ONE_HOLE, (13, 9, 8, 5, 1, 3, 3, 1, 0, 0, 1, 1, 0, 1, 1, 0, 0, 0, 1, 0, 0)),
        11.0: (_ONE_HOLE, (233, 235, 244, 226, 216, 199, 165, 124, 114, 67, 40, 28, 8, 6, 2, 0, 0,
            0, 1, 0, 0)),
        12.0: (_AROUND, (6912, 6912, 6912, 6911, 6911, 6909, 6910, 6901, 6885, 6820, 6681, 6376,
            5579, 4396, 2904, 1524, 587, 186, 59, 15, 5)),
        12.5: (_ONE_HOLE, (288, 288, 288, 288, 288, 288, 288, 288, 288, 288, 288, 288, 285, 278,
            255, 210, 142, 50, 28, 5, 3)),
    },
    # Wider: its 12 mm press is sure out to 7.2 mm and feels a bead half the time at 8.2 mm.
    "reference": {
        8.0: (_ONE_HOLE, (0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)),
        10.0: (_ONE_HOLE, (97, 87, 72, 71, 41, 40, 18, 7, 4, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)),
        11.0: (_ONE_HOLE, (288, 288, 288, 287, 288, 288, 287, 285, 282, 272, 227, 185, 110, 40, 18,
            0, 0, 0, 0, 0, 0)),
        12.0: (_AROUND, (6912, 6912, 6912, 6912, 6912, 6912, 6912, 6912, 6912, 6912, 6912, 6912,
            6912, 6901, 6826, 6290, 4644, 2075, 468, 35, 3)),
        12.5: (_ONE_HOLE, (288, 288, 288, 288, 288, 288, 288, 288, 288, 288, 288, 288, 288, 288,
            288, 288, 287, 265, 188, 77, 15)),
    },
}
# fmt: on
FOOTPRINT_DEPTHS_MM = tuple(_FOOTPRINT_FELT[DEFAULT_CALIBRATION])


def footprint_depths_mm(calibration_name: str = DEFAULT_CALIBRATION) -> tuple[float, ...]:
    """The press depths a calibration's footprint was measured at, mm."""
    calibration(calibration_name)  # an unknown name is refused as such
    return tuple(_FOOTPRINT_FELT.get(calibration_name, {}))


@functools.lru_cache(maxsize=64)  # a constant per (depth, calibration); `Footprint` is frozen
def measured_footprint(
    press_depth_mm: float = 12.0, calibration_name: str = DEFAULT_CALIBRATION
) -> Footprint:
    """A calibration's measured footprint at a press depth it was measured at (`Footprint`).

    Args:
        press_depth_mm: The press depth, mm.
        calibration_name: The sensor's `SensorParams.calibration` (default ``paper``).

    Raises:
        ConfigurationError: An unknown calibration, or no measurement at that depth (the message
            lists the depths there are).
    """
    depths = footprint_depths_mm(calibration_name)
    measured = _FOOTPRINT_FELT.get(calibration_name, {}).get(float(press_depth_mm))
    if measured is None:
        raise ConfigurationError(
            f"no footprint of the {calibration_name} calibration measured at a "
            f"{press_depth_mm:g} mm press; measured at "
            f"{', '.join(f'{d:g}' for d in depths) or 'no depth'} mm (benchmarks/footprint.py)"
        )
    presses, felt = measured
    offsets = [k * _FOOTPRINT_STEP_MM for k in range(len(felt))]
    return Footprint.from_counts(offsets, felt, [presses] * len(felt), press_depth_mm)


# The depth pass's choices render the same relief to within hundredths of a mm: a curve
# measured under the defaults holds for them too.
_FOOTPRINT_INDIFFERENT = ("relief", "renderer")


def sensor_footprint(sensor: SensorParams, press_depth_mm: float) -> SensorFootprint | None:
    """The detection curve a simulated rig reports (`Rig.footprint`), or None if not measured.

    The sensor's calibration's curve at the press depth (`measured_footprint`) when the sensor
    is that calibration's as the footprint benchmark pressed it (any relief mode and renderer);
    None for a variation of it (other constants, noise or a mounting error) or a press depth no
    curve was measured at: the policy then says it falls back on its default.

    Args:
        sensor: The rig's sensor.
        press_depth_mm: The rig's press depth, mm.
    """
    measured_as = SensorParams(calibration=sensor.calibration)
    kept = {name: getattr(measured_as, name) for name in _FOOTPRINT_INDIFFERENT}
    if replace(sensor, **kept) != measured_as:
        return None
    if float(press_depth_mm) not in footprint_depths_mm(sensor.calibration):
        return None
    curve = measured_footprint(press_depth_mm, sensor.calibration)
    return SensorFootprint(
        curve.offsets_mm,
        curve.felt,
        curve.presses,
        curve.press_depth_mm,
        f"the testbed's {sensor.calibration} calibration (benchmarks/footprint.py)",
    )
