"""`SimRig`: the MuJoCo testbed behind the `explore.Rig` contract, deterministic for a seed.

A press's noise comes from (seed, configuration, x, y), so a new rig object reproduces any press
exactly, and two plates pressed under one seed are independent samples.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from dataclasses import asdict
from functools import partial
from os import PathLike
from typing import TYPE_CHECKING, Any

import numpy as np

from palpate.explore.errors import RigError
from palpate.explore.rig import (
    Grid,
    GroundTruth,
    ObjectRegion,
    RigBase,
    SensorFootprint,
    Touch,
    Workspace,
)
from palpate.explore.seeding import check_seed
from palpate.sim.calibration import DEFAULT_CALIBRATION
from palpate.sim.calibration import calibration as check_calibration
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams, sensor_footprint
from palpate.sim.plate import BeadConfiguration
from palpate.sim.sensor import DenseTact

if TYPE_CHECKING:
    from palpate.explore.sweeps.summaries import EpisodeSpec

__all__ = ["SimRig", "calibrated_rig", "configuration_key", "press_generator", "sim_rig"]

_POSITION_KEY_PER_MM = 1000  # press positions seed the noise at micrometre resolution


def configuration_key(configuration: BeadConfiguration) -> int:
    """A stable 64-bit digest of which holes hold a bead (the same in every process and run).

    SHA-256 of the occupancy's shape and bits, not Python's ``hash`` (salted per process for
    strings, and free to change between versions).
    """
    occupied = np.ascontiguousarray(configuration.occupied, dtype=np.uint8)
    digest = hashlib.sha256(np.asarray(occupied.shape, dtype="<u4").tobytes())
    digest.update(np.packbits(occupied, axis=None).tobytes())
    return int.from_bytes(digest.digest()[:8], "little")


def press_generator(seed: int, x: float, y: float, configuration: int) -> np.random.Generator:
    """Return the noise generator of a press at (x, y) mm under ``seed`` on a configuration.

    The configuration's key (`configuration_key`) is part of the seed, so that a seed's press
    at one place is not the same draw on every plate (a false detection there would repeat in
    every episode of the seed), while two policies on one plate and seed share it.

    Args:
        seed: The rig's noise seed.
        x: Press x, mm; keyed to the micrometre.
        y: Press y, mm; keyed to the micrometre (negative keys wrap into the unsigned range).
        configuration: `configuration_key` of the plate's beads.
    """
    keys = [round(v * _POSITION_KEY_PER_MM) % 2**64 for v in (x, y)]
    return np.random.default_rng([seed, configuration, *keys])


class SimRig(RigBase):
    """The simulated rig: the sensor on the gantry pressing into foam over a bead configuration.

    Args:
        configuration: The beads, or the path of a plate file.
        seed: Noise seed (a non-negative integer); the same seed and position give the same
            `Touch` from any `SimRig` of the same configuration and parameters, and noise
            independent of it on another configuration (`press_generator`).
        sensor: Sensor parameters.
        plate: Plate geometry (default: the paper's plate).
        workspace: Where presses may go (default: the plate, ``Workspace()``).
        device: A simulated sensor already built for this configuration, plate, sensor and
            workspace, to share (its relief cache) with other rigs; the rig then leaves it open
            on `close`. None builds one of its own.

    Attributes:
        configuration: The beads.
        plate: The plate geometry.
        sensor: The sensor parameters.
        seed: The noise seed.
        workspace: Where presses may go.
    """

    def __init__(
        self,
        configuration: BeadConfiguration | str | PathLike[str],
        *,
        seed: int = 0,
        sensor: SensorParams | None = None,
        plate: PlateGeometry | None = None,
        workspace: Workspace | None = None,
        device: DenseTact | None = None,
    ) -> None:
        self.seed = check_seed(seed)
        self.plate = plate or PlateGeometry()
        if not isinstance(configuration, BeadConfiguration):
            configuration = BeadConfiguration.read(configuration, self.plate)
        configuration.centres_mm(self.plate)  # checks the configuration fits the plate
        self.configuration = configuration
        self._noise_key = configuration_key(configuration)
        self.sensor = sensor or SensorParams()
        self.workspace = workspace or self.plate.workspace()
        self._owns_device = device is None
        self._device: DenseTact | None = device or DenseTact(
            configuration, self.plate, self.sensor, self.workspace
        )

    @property
    def device(self) -> DenseTact:
        """The simulated sensor (raises `RigError` once the rig is closed)."""
        if self._device is None:
            raise RigError("the SimRig is closed")
        return self._device

    def press(self, x: float, y: float) -> Touch:
        """Press at (x, y) mm and return the sensor's depth image.

        Raises:
            WorkspaceError: (x, y) lies outside `workspace`.
            RigError: The rig is closed.
        """
        self.workspace.check(x, y)
        device = self.device
        depth, timings = device.press(x, y, press_generator(self.seed, x, y, self._noise_key))
        return Touch(
            x=x,
            y=y,
            depth=depth,
            reference=device.reference,
            mm_per_px=self.sensor.mm_per_px,
            valid=device.valid,
            press_depth_mm=self.plate.press_depth_mm,
            rotation_deg=0.0,
            meta=timings,
        )

    def ground_truth(self, grid: Grid) -> GroundTruth:
        """Return the beads' presence and height rasters on ``grid``."""
        return self.configuration.ground_truth(grid, self.plate)

    def object_region(self) -> ObjectRegion:
        """The plate's hole field and the bead radius: where a bead can be."""
        return self.plate.object_region()

    def footprint(self) -> SensorFootprint | None:
        """The sensor's calibration's measured curve at the plate's press depth.

        None for a sensor or depth no curve was measured for (`sim.params.sensor_footprint`).
        """
        return sensor_footprint(self.sensor, self.plate.press_depth_mm)

    def describe(self) -> Mapping[str, Any]:
        """Return a JSON-able description of the rig for a run's ``run.json``."""
        identity = {
            "seed": self.seed,
            "configuration": self.configuration.to_text(),
            "plate": asdict(self.plate),
            "sensor": _sensor_identity(self.sensor),
            # The depth passes (rangefinder, OpenGL, computed) are close, not bit for bit the same.
            "renderer": self.device.renderer,
        }
        return {
            "rig": "SimRig",
            # Which contact constants made the touches (`sim.calibration`).
            "calibration": self.sensor.calibration,
            "beads": self.configuration.count,
            "workspace": asdict(self.workspace),
            # What must match for a resumed run to reproduce the same touches.
            "identity": identity,
        }

    def close(self) -> None:
        """Free the simulator; pressing afterwards raises `RigError`."""
        if self._device is not None and self._owns_device:
            self._device.close()
        self._device = None


def _sensor_identity(sensor: SensorParams) -> dict[str, Any]:
    """The sensor's fields, without the default calibration's name.

    Runs recorded before there was a choice carry no name (their constants are there), and must
    still resume.
    """
    fields = asdict(sensor)
    if fields["calibration"] == DEFAULT_CALIBRATION:
        del fields["calibration"]
    return fields


def calibrated_rig(calibration: str = DEFAULT_CALIBRATION) -> Callable[[EpisodeSpec], SimRig]:
    """`sim_rig` under a foam calibration (a picklable rig factory for `run_sweep`).

    Raises:
        ConfigurationError: An unknown calibration.
    """
    check_calibration(calibration)
    if calibration == DEFAULT_CALIBRATION:
        return sim_rig
    return partial(sim_rig, calibration=calibration)


def sim_rig(spec: EpisodeSpec, calibration: str = DEFAULT_CALIBRATION) -> SimRig:
    """The rig of a simulated sweep's episode: its plate text and seed (picklable for workers).

    A sweep runs a configuration's episodes one after the other (every policy, every seed), so
    the worker keeps the last configuration's sensor and its relief cache for the next rig:
    building them costs more than all the presses of a short episode. The relief depends on the
    configuration only, so the touches are the same as with a sensor of the rig's own.
    """
    configuration = BeadConfiguration.parse(spec.plate, path=spec.configuration)
    plate, sensor = PlateGeometry(), SensorParams(calibration=calibration)
    key = (spec.plate, sensor)
    if _SHARED.get("key") != key:
        old = _SHARED.pop("device", None)
        if old is not None:
            old.close()
        _SHARED["device"] = DenseTact(configuration, plate, sensor, plate.workspace())
        _SHARED["key"] = key
    return SimRig(configuration, seed=spec.seed, sensor=sensor, device=_SHARED["device"])


# One sensor per worker process, kept between the episodes of one configuration (see sim_rig).
_SHARED: dict[str, Any] = {}
