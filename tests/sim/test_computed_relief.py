"""The computed relief against the rangefinder (the reference): a bundled and a generated plate."""

import dataclasses

import numpy as np
import pytest

from palpate.assets import asset_path
from palpate.sim.computed_relief import ComputedDepth, relief_at
from palpate.sim.depth import RangefinderDepth, ReliefCache
from palpate.sim.families import generate_family
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.plate import BeadConfiguration
from palpate.sim.scene import load_scene, park_position
from palpate.sim.sensor import DenseTact

PLATE = PlateGeometry()
SENSOR = SensorParams()
# The mesh's holes are 32-gons inscribed in the circles: they depart from them by the sagitta
# r (1 - cos(pi / 32)) = 0.0136 mm; a bead's silhouette and the plate's border are steps too.
SAGITTA_MM = PLATE.hole_radius_mm * (1 - np.cos(np.pi / 32))
MARGIN_MM = 0.02
TOLERANCE_MM = 0.01
PLATES = {
    "c01": BeadConfiguration.read(asset_path("configurations", "c01.txt"), PLATE),
    "mixture-3": generate_family("mixture", 3, PLATE),
}


def _rim_distance(x, y, configuration):
    """Distance of each point from the nearest step of the relief, mm.

    The steps: an empty hole's rim, an occupied hole's bead silhouette, the plate's border.
    """
    col = np.clip(np.rint((x - PLATE.first_hole_x_mm) / PLATE.pitch_mm), 0, PLATE.cols - 1)
    row = np.clip(np.rint((y - PLATE.first_hole_y_mm) / PLATE.pitch_mm), 0, PLATE.rows - 1)
    r = np.hypot(x - PLATE.hole_x_mm(col), y - PLATE.hole_y_mm(row))
    occupied = configuration.occupied[row.astype(int), col.astype(int)]
    rim = np.abs(r - np.where(occupied, PLATE.bead_radius_mm, PLATE.hole_radius_mm))
    border = np.minimum.reduce([np.abs(x), np.abs(x - PLATE.width_mm), np.abs(y)])
    return np.minimum(rim, np.minimum(border, np.abs(y - PLATE.height_mm)))


def _on_radial_edge(x, y):
    """Points on a radial edge of the plate mesh (through a hole centre, at a vertex angle).

    A ray cast exactly along a shared triangle edge hits neither triangle: MuJoCo's ray caster
    then reports the bed through solid plate.
    """
    col = np.clip(np.rint((x - PLATE.first_hole_x_mm) / PLATE.pitch_mm), 0, PLATE.cols - 1)
    row = np.clip(np.rint((y - PLATE.first_hole_y_mm) / PLATE.pitch_mm), 0, PLATE.rows - 1)
    dx, dy = x - PLATE.hole_x_mm(col), y - PLATE.hole_y_mm(row)
    step = 2 * np.pi / 32
    angle = np.arctan2(dy, dx)
    off = np.abs(angle - step * np.rint(angle / step)) * np.hypot(dx, dy)
    return off < 1e-6


def _grid(depth, x, y):
    offsets = (np.arange(depth.size_px) - (depth.size_px - 1) / 2) * depth.mm_per_px
    return np.broadcast_arrays((x + offsets)[None, :], (y - offsets)[:, None])


@pytest.fixture(scope="module", params=sorted(PLATES))
def passes(request):
    configuration = PLATES[request.param]
    model = load_scene(configuration, PLATE, SENSOR)
    reference = RangefinderDepth(model, park_position(PLATE), PLATE.tip_z_mm)
    return configuration, reference, ComputedDepth(configuration, PLATE, SENSOR)


# Presses off the holes' lattice (no ray along a mesh edge), over beads, holes and the borders.
PRESSES = [
    (52.337, 40.113),
    (101.071, 13.309),
    (174.713, 55.031),
    (3.013, 3.037),
    (298.907, 88.771),
]


@pytest.mark.parametrize(("x", "y"), PRESSES)
def test_computed_relief_matches_the_rangefinder_away_from_rims(passes, x, y):
    configuration, reference, computed = passes
    expected, got = reference.relief(x, y), computed.relief(x, y)
    assert got.shape == expected.shape and got.dtype == np.float32
    xs, ys = _grid(computed, x, y)
    far = _rim_distance(xs, ys, configuration) > MARGIN_MM
    assert far.mean() > 0.95
    assert np.abs(got - expected)[far].max() <= TOLERANCE_MM
    # Near the rims the two differ only where the polygon and the circle part.
    near_bad = ~far & (np.abs(got - expected) > TOLERANCE_MM)
    assert (_rim_distance(xs, ys, configuration)[near_bad] <= SAGITTA_MM + 1e-6).all()


def test_the_whole_cache_differs_only_at_rims_and_lost_rays():
    # The relief cache of a run (its lattice happens to run along hole columns): every pixel
    # where the two differ is at a rim, or a ray the ray caster lost along a mesh edge, where
    # the rangefinder reports the bed (-3 mm) through solid plate and the computed relief the
    # plate's top.
    configuration = PLATES["c01"]
    caches = {}
    for renderer in ("rangefinder", "computed"):
        params = dataclasses.replace(SENSOR, renderer=renderer)
        device = DenseTact(configuration, PLATE, params, PLATE.workspace())
        assert device.renderer == renderer
        assert isinstance(device.depth_pass, ReliefCache)
        device.depth_pass.build_all()
        caches[renderer] = device.depth_pass
    reference, computed = caches["rangefinder"], caches["computed"]
    rows, cols = reference._image.shape
    xs, ys = np.broadcast_arrays(
        reference._x0 + reference.mm_per_px * np.arange(cols)[None, :],
        reference._y0 - reference.mm_per_px * np.arange(rows)[:, None],
    )
    diff = np.abs(reference._image - computed._image)
    far = _rim_distance(xs, ys, configuration) > MARGIN_MM
    lost = far & (diff > TOLERANCE_MM)
    assert _on_radial_edge(xs[lost], ys[lost]).all()
    np.testing.assert_allclose(reference._image[lost], -PLATE.thickness_mm)
    np.testing.assert_allclose(computed._image[lost], 0.0)
    assert np.abs(diff[far & ~_on_radial_edge(xs, ys)]).max() <= TOLERANCE_MM


def test_relief_at_closed_form_heights():
    # A bead's top, its cap off the axis, an empty hole's bed, the plate, beside the plate.
    configuration = BeadConfiguration.from_holes([(2, 3)], PLATE)
    cx, cy = float(PLATE.hole_x_mm(3)), float(PLATE.hole_y_mm(2))
    ex, ey = float(PLATE.hole_x_mm(10)), float(PLATE.hole_y_mm(5))
    xs = np.array([cx, cx + 2.0, ex, ex + 4.25, -5.0, -50.0])
    ys = np.array([cy, cy, ey, ey, 10.0, 10.0])
    got = relief_at(xs, ys, configuration, PLATE, bed_margin_mm=SENSOR.field_mm)
    zc, radius = PLATE.bead_centre_z_mm, PLATE.bead_radius_mm
    np.testing.assert_allclose(
        got, [zc + radius, zc + np.sqrt(radius**2 - 4.0), -3.0, 0.0, -3.0, -1e3], atol=1e-12
    )


def test_computed_renderer_is_selectable_and_recorded():
    params = SensorParams(renderer="computed")
    device = DenseTact(PLATES["c01"], PLATE, params, PLATE.workspace())
    assert device.renderer == "computed"
    assert isinstance(device.depth_pass, ReliefCache)
    assert isinstance(device.depth_pass.source, ComputedDepth)
