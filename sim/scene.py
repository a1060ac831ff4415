"""The whole testbed as an MJCF scene: plate, beads, foam, and the sensor dome on a 3-axis gantry.

`build_scene` gives the XML, `load_scene` the compiled `mujoco.MjModel`, `write_scene` a folder
that ``python -m mujoco.viewer --mjcf=DIR/scene.xml`` opens. MuJoCo works in metres here.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import mujoco

from palpate.sim.geometry import PlateGeometry
from palpate.sim.mesh import plate_mesh
from palpate.sim.params import SensorParams
from palpate.sim.plate import BeadConfiguration

__all__ = [
    "CAMERA",
    "DEPTH_SENSOR",
    "FOAM_GROUP",
    "GANTRY_GROUP",
    "JOINTS",
    "MESH_FILE",
    "RELIEF_GROUP",
    "SENSOR_BODY",
    "SENSOR_GROUP",
    "Park",
    "build_scene",
    "load_scene",
    "park_position",
    "scene_assets",
    "write_scene",
]

# Geom groups. The depth pass sees only the rigid relief; MuJoCo's viewer shows groups 0-2 by
# default, so the foam (which hides the beads) is switched on with the group-3 toggle.
RELIEF_GROUP = 0
GANTRY_GROUP = 1
SENSOR_GROUP = 2
FOAM_GROUP = 3

CAMERA = "sensor_camera"
DEPTH_SENSOR = "sensor_depth"
SENSOR_BODY = "sensor"
JOINTS = ("x", "y", "z")
MESH_FILE = "plate.stl"

_MM = 1e-3
_PARK_ABOVE_FOAM_MM = 20.0
_BRIDGE_Z_MM = 110.0
_HOUSING_MM = 30.0
_COLOURS = {
    "bed": "0.25 0.25 0.27 1",
    "plate": "0.75 0.88 1 0.55",
    "bead": "0.8 0.08 0.08 1",
    "foam": "0.93 0.93 0.88 0.4",
    "gel": "0.85 0.85 0.9 1",
    "housing": "0.15 0.15 0.18 1",
    "gantry": "0.55 0.57 0.6 1",
}


@dataclass(frozen=True)
class Park:
    """Where the gantry rests: the sensor tip's workspace position when every joint reads 0, mm.

    Attributes:
        x: Tip x, mm.
        y: Tip y, mm.
        z: Tip height above the plate's top surface, mm.
    """

    x: float
    y: float
    z: float


def park_position(plate: PlateGeometry) -> Park:
    """Return the park pose: above the plate's centre, clear of the foam."""
    return Park(
        plate.width_mm / 2, plate.height_mm / 2, plate.foam_thickness_mm + _PARK_ABOVE_FOAM_MM
    )


def build_scene(
    configuration: BeadConfiguration,
    plate: PlateGeometry | None = None,
    sensor: SensorParams | None = None,
) -> str:
    """Return the MJCF XML of the testbed holding ``configuration``.

    The plate mesh is referenced as the file `MESH_FILE`; `load_scene` and `write_scene` supply
    it. The gantry's slide joints ``x``, ``y``, ``z`` move the sensor tip from `park_position`
    (joint values in metres, as displacements), each with a position actuator for the viewer.
    The sensor body carries an orthographic camera at the dome's base looking down, with a
    ``rangefinder`` depth sensor of ``sensor.depth_px`` squared rays over the image's field.
    """
    plate = plate or PlateGeometry()
    sensor = sensor or SensorParams()
    root = ET.Element("mujoco", model="palpate_testbed")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep="0.002")
    _visual(root, sensor)
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "mesh", name="plate", file=MESH_FILE, scale=_vec(_MM, _MM, _MM))
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", name="top", pos=_mm(plate.width_mm / 2, plate.height_mm / 2, 600))
    _relief(world, configuration, plate, sensor)
    _foam(world, plate)
    _gantry(world, plate, sensor)
    _actuators(root, plate)
    sensors = ET.SubElement(root, "sensor")
    ET.SubElement(sensors, "rangefinder", name=DEPTH_SENSOR, camera=CAMERA, data="depth")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def scene_assets(plate: PlateGeometry) -> dict[str, bytes]:
    """Return the mesh files the scene references, by name (binary STL, mm)."""
    return {MESH_FILE: _plate_stl(plate)}


@functools.lru_cache(maxsize=4)
def _plate_stl(plate: PlateGeometry) -> bytes:
    # The mesh depends only on the plate; building it takes a few tenths of a second.
    data = plate_mesh(plate).export(file_type="stl")
    if not isinstance(data, bytes):  # trimesh types every format's export together
        raise TypeError(f"trimesh exported the plate's STL as {type(data).__name__}")
    return data


def load_scene(
    configuration: BeadConfiguration,
    plate: PlateGeometry | None = None,
    sensor: SensorParams | None = None,
) -> mujoco.MjModel:
    """Compile the scene of ``configuration`` into a `mujoco.MjModel`."""
    plate = plate or PlateGeometry()
    xml = build_scene(configuration, plate, sensor)
    return mujoco.MjModel.from_xml_string(xml, scene_assets(plate))


def write_scene(
    configuration: BeadConfiguration,
    directory: str | PathLike[str],
    plate: PlateGeometry | None = None,
    sensor: SensorParams | None = None,
) -> Path:
    """Write ``scene.xml`` and its mesh into ``directory`` (created if needed); return the XML path.

    Open it with ``python -m mujoco.viewer --mjcf=DIR/scene.xml``.
    """
    plate = plate or PlateGeometry()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for name, data in scene_assets(plate).items():
        (directory / name).write_bytes(data)
    path = directory / "scene.xml"
    path.write_text(build_scene(configuration, plate, sensor), encoding="utf-8")
    return path


def _visual(root: ET.Element, sensor: SensorParams) -> None:
    visual = ET.SubElement(root, "visual")
    # znear and zfar are multiples of the model's extent (about 0.2 m here), not metres.
    ET.SubElement(visual, "map", znear="0.001", zfar="3")
    size = str(max(sensor.depth_px, 1024))
    ET.SubElement(visual, "global", offwidth=size, offheight=size)
    ET.SubElement(visual, "quality", shadowsize="4096")


def _element(parent: ET.Element, tag: str, /, **attributes: str) -> ET.Element:
    """``ET.SubElement`` for attributes splatted from dicts (a splat could fill ``attrib``)."""
    return ET.SubElement(parent, tag, attributes)


def _relief(
    world: ET.Element, configuration: BeadConfiguration, plate: PlateGeometry, sensor: SensorParams
) -> None:
    """The rigid relief the sensor feels: CNC bed, perforated plate, beads (group 0)."""
    static = {"group": str(RELIEF_GROUP), "contype": "0", "conaffinity": "0"}
    # The bed reaches past the plate by the sensor's field, so every depth ray hits something.
    margin = sensor.field_mm
    _element(
        world,
        "geom",
        name="bed",
        type="box",
        size=_mm(plate.width_mm / 2 + margin, plate.height_mm / 2 + margin, 5.0),
        pos=_mm(plate.width_mm / 2, plate.height_mm / 2, -plate.thickness_mm - 5.0),
        rgba=_COLOURS["bed"],
        **static,
    )
    _element(
        world, "geom", name="plate", type="mesh", mesh="plate", rgba=_COLOURS["plate"], **static
    )
    for (row, col), (x, y) in zip(
        configuration.holes(), configuration.centres_mm(plate), strict=True
    ):
        _element(
            world,
            "geom",
            name=f"bead_r{row}_c{col}",
            type="sphere",
            size=_mm(plate.bead_radius_mm),
            pos=_mm(x, y, plate.bead_centre_z_mm),
            rgba=_COLOURS["bead"],
            **static,
        )


def _foam(world: ET.Element, plate: PlateGeometry) -> None:
    """The foam sheet on the plate, in a group the depth pass does not see."""
    ET.SubElement(
        world,
        "geom",
        name="foam",
        type="box",
        size=_mm(plate.width_mm / 2, plate.height_mm / 2, plate.foam_thickness_mm / 2),
        pos=_mm(plate.width_mm / 2, plate.height_mm / 2, plate.foam_thickness_mm / 2),
        group=str(FOAM_GROUP),
        rgba=_COLOURS["foam"],
        contype="0",
        conaffinity="0",
    )


def _gantry(world: ET.Element, plate: PlateGeometry, sensor: SensorParams) -> None:
    """Bridge (x), carriage (y) and the sensor's z slide, like the desktop CNC's axes."""
    park = park_position(plate)
    visual = {"group": str(GANTRY_GROUP), "contype": "0", "conaffinity": "0"}
    bridge_z = _BRIDGE_Z_MM - park.z
    bridge = _slide_body(world, "gantry_x", JOINTS[0], (1, 0, 0), _mm(park.x, 0, park.z))
    _element(
        bridge,
        "geom",
        name="bridge",
        type="box",
        size=_mm(8, plate.height_mm / 2 + 40, 8),
        pos=_mm(-25, plate.height_mm / 2, bridge_z),
        rgba=_COLOURS["gantry"],
        **visual,
    )
    carriage = _slide_body(bridge, "gantry_y", JOINTS[1], (0, 1, 0), _mm(0, park.y, 0))
    _element(
        carriage,
        "geom",
        name="carriage",
        type="box",
        size=_mm(12, 15, 20),
        pos=_mm(-5, 0, bridge_z),
        rgba=_COLOURS["gantry"],
        **visual,
    )
    _sensor(_slide_body(carriage, SENSOR_BODY, JOINTS[2], (0, 0, 1), _mm(0, 0, 0)), sensor)


def _sensor(body: ET.Element, sensor: SensorParams) -> None:
    """The dome (its tip at the body origin), housing, spindle and the downward depth camera."""
    radius = sensor.dome_radius_mm
    visual = {"group": str(SENSOR_GROUP), "contype": "0", "conaffinity": "0"}
    # A full sphere whose upper half hides inside the housing looks like the gel dome.
    _element(
        body,
        "geom",
        name="dome",
        type="sphere",
        size=_mm(radius),
        pos=_mm(0, 0, radius),
        rgba=_COLOURS["gel"],
        **visual,
    )
    _element(
        body,
        "geom",
        name="housing",
        type="cylinder",
        size=_mm(radius + 2, _HOUSING_MM / 2),
        pos=_mm(0, 0, radius + _HOUSING_MM / 2),
        rgba=_COLOURS["housing"],
        **visual,
    )
    _element(
        body,
        "geom",
        name="spindle",
        type="cylinder",
        size=_mm(6, 50),
        pos=_mm(0, 0, radius + _HOUSING_MM + 50),
        rgba=_COLOURS["gantry"],
        **visual,
    )
    # Cameras look along their -z axis with image x along +x and image y along +y: a view from
    # above in the Touch convention (column u along +x, row v along -y).
    ET.SubElement(
        body,
        "camera",
        name=CAMERA,
        projection="orthographic",
        fovy=f"{sensor.field_mm * _MM:.9g}",
        resolution=f"{sensor.depth_px} {sensor.depth_px}",
        pos=_mm(0, 0, radius),
    )


def _slide_body(
    parent: ET.Element, name: str, joint: str, axis: tuple[int, int, int], pos: str
) -> ET.Element:
    body = ET.SubElement(parent, "body", name=name, pos=pos, gravcomp="1")
    ET.SubElement(body, "inertial", pos="0 0 0", mass="1", diaginertia="0.01 0.01 0.01")
    ET.SubElement(body, "joint", name=joint, type="slide", axis=_vec(*axis), damping="200")
    return body


def _actuators(root: ET.Element, plate: PlateGeometry) -> None:
    """Position servos on the three axes, ranged to the plate, so the viewer can drive the rig."""
    park = park_position(plate)
    actuator = ET.SubElement(root, "actuator")
    ranges = {
        "x": (-park.x, plate.width_mm - park.x),
        "y": (-park.y, plate.height_mm - park.y),
        "z": (-park.z, _PARK_ABOVE_FOAM_MM),
    }
    for joint, (low, high) in ranges.items():
        ET.SubElement(
            actuator, "position", name=joint, joint=joint, kp="5000", ctrlrange=_mm(low, high)
        )


def _mm(*values_mm: float) -> str:
    """Format lengths given in mm as an MJCF vector in metres."""
    return _vec(*(v * _MM for v in values_mm))


def _vec(*values: float) -> str:
    return " ".join(f"{v:.9g}" for v in values)
