"""The contract (explore.rig): what a Touch checks, Workspace, Grid, the RigBase hooks.

Also tests `explore.errors` (no test file of its own).
"""

import json

import numpy as np
import pytest

from palpate.explore import (
    ConfigurationError,
    DataError,
    Grid,
    GroundTruth,
    Rig,
    SensorFootprint,
    Touch,
    Workspace,
    WorkspaceError,
)
from tests.explore.analytic_rig import DiscRig


def _touch(**overrides):
    image = np.full((8, 10), 5.0, dtype=np.float32)
    fields = dict(
        x=10.0,
        y=20.0,
        depth=image,
        reference=image.copy(),
        mm_per_px=0.5,
        valid=np.ones((8, 10), dtype=bool),
        press_depth_mm=12.0,
    )
    fields.update(overrides)
    return Touch(**fields)


def test_workspace_grids_have_the_papers_sizes():
    ws = Workspace()
    assert ws.grid(2.5).shape == (37, 121)
    assert ws.grid(0.5).shape == (181, 601)
    grid = ws.grid(0.5)
    assert grid.xs[-1] == pytest.approx(300.0) and grid.ys[-1] == pytest.approx(90.0)


def test_workspace_unit_scaling_round_trips():
    ws = Workspace(10, 50, -5, 15)
    points = np.array([[10.0, -5.0], [50.0, 15.0], [30.0, 5.0]])
    np.testing.assert_allclose(ws.to_unit(points), [[0, 0], [1, 1], [0.5, 0.5]])
    np.testing.assert_allclose(ws.from_unit(ws.to_unit(points)), points)


def test_workspace_check_names_the_point_and_bounds():
    ws = Workspace()
    ws.check(0.0, 90.4)
    with pytest.raises(WorkspaceError, match=r"\(300\.100, 10\.000\) mm is outside"):
        ws.check(300.1, 10.0)
    with pytest.raises(WorkspaceError):
        ws.check(float("nan"), 10.0)
    with pytest.raises(WorkspaceError, match="x_max > x_min"):
        Workspace(10, 5, 0, 1)
    with pytest.raises(WorkspaceError, match="positive"):
        ws.grid(0.0)


def test_grid_points_are_row_major_and_index_of_finds_nearest():
    grid = Grid(np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0]))
    np.testing.assert_array_equal(grid.points()[:4], [[0, 0], [1, 0], [2, 0], [0, 10]])
    iy, ix = grid.index_of(np.array([[1.4, 6.0], [-5.0, 100.0]]))
    assert list(iy) == [1, 1] and list(ix) == [1, 0]
    with pytest.raises(DataError, match="increasing"):
        Grid(np.array([0.0, 0.0]), np.array([1.0]))


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"depth": np.full((8, 10), np.nan, dtype=np.float32)}, "Touch.depth has 80 non-finite"),
        ({"reference": np.full((8, 10), np.inf)}, "Touch.reference has 80 non-finite"),
        ({"depth": np.zeros(10)}, r"Touch.depth must be a non-empty \(H, W\) image"),
        ({"reference": np.zeros((8, 9))}, r"Touch.reference has shape \(8, 9\)"),
        ({"valid": np.ones((8, 10))}, "Touch.valid must be a bool array"),
        ({"valid": np.ones((8, 9), dtype=bool)}, r"Touch.valid has shape \(8, 9\)"),
        ({"mm_per_px": 0.0}, "Touch.mm_per_px must be positive"),
        ({"x": float("nan")}, "Touch.x must be finite"),
        ({"press_depth_mm": "12"}, "Touch.press_depth_mm must be a number"),
        ({"depth": np.array([["a"] * 10] * 8)}, "Touch.depth must hold real numbers"),
    ],
)
def test_touch_rejects_bad_fields_by_name(overrides, message):
    with pytest.raises(DataError, match=message):
        _touch(**overrides)


def test_touch_stores_float32_images():
    touch = _touch(depth=np.full((8, 10), 5.0))
    assert touch.depth.dtype == np.float32 and touch.shape == (8, 10)


@pytest.mark.parametrize("rotation", [0.0, 30.0, -90.0, 180.0])
def test_pixel_mapping_round_trips_and_follows_the_convention(rotation):
    touch = _touch(rotation_deg=rotation)
    v, u = np.array([0.0, 3.5, 7.0]), np.array([0.0, 4.5, 9.0])
    xy = touch.pixels_to_workspace(v, u)
    back_v, back_u = touch.workspace_to_pixels(xy)
    np.testing.assert_allclose(back_v, v, atol=1e-12)
    np.testing.assert_allclose(back_u, u, atol=1e-12)
    np.testing.assert_allclose(xy[1], [10.0, 20.0])  # the image centre is the sensor axis
    # One column to the right is mm_per_px along the image's u axis.
    right = touch.pixels_to_workspace(np.array([3.5]), np.array([5.5]))[0] - xy[1]
    angle = np.radians(rotation)
    np.testing.assert_allclose(right, 0.5 * np.array([np.cos(angle), np.sin(angle)]), atol=1e-12)
    down = touch.pixels_to_workspace(np.array([4.5]), np.array([4.5]))[0] - xy[1]
    np.testing.assert_allclose(down, 0.5 * np.array([np.sin(angle), -np.cos(angle)]), atol=1e-12)


def test_ground_truth_checks_shapes_and_masks():
    grid = Grid(np.arange(3.0), np.arange(2.0))
    mask = np.zeros((2, 3), dtype=bool)
    truth = GroundTruth(grid, mask, mask, np.zeros((2, 3)))
    assert truth.mask("beads") is truth.beads
    with pytest.raises(DataError, match="unknown ground-truth mask"):
        truth.mask("holes")
    with pytest.raises(DataError, match=r"GroundTruth.height has shape \(3, 2\)"):
        GroundTruth(grid, mask, mask, np.zeros((3, 2)))
    with pytest.raises(DataError, match="must be bool"):
        GroundTruth(grid, mask.astype(int), mask, np.zeros((2, 3)))


def test_a_rig_is_a_context_manager_that_closes():
    rig = DiscRig(np.array([[50.0, 50.0]]))
    assert isinstance(rig, Rig)
    with rig as entered:
        assert entered is rig
    assert rig.closed


def test_configuration_error_names_file_line_and_column():
    error = ConfigurationError("unknown character 'x'", path="plate.txt", line=3, column=7)
    assert str(error) == "plate.txt:3:7: unknown character 'x'"
    keyed = ConfigurationError("must be positive", path="rig.toml", line=4, key="feed")
    assert str(keyed) == "rig.toml:4: feed: must be positive"
    assert str(ConfigurationError("plain")) == "plain"


def test_object_region_is_the_hull_of_its_sites_grown_by_the_radius():
    from scipy.spatial import Delaunay

    from palpate.explore.rig import ObjectRegion

    rng = np.random.default_rng(3)
    sites = rng.uniform(20, 80, (12, 2))
    points = rng.uniform(0, 100, (2000, 2))
    inside = Delaunay(sites).find_simplex(points) >= 0
    np.testing.assert_array_equal(ObjectRegion(sites, 0.0).covers(points), inside)
    grown = ObjectRegion(sites, 3.0).covers(points)
    assert np.all(grown[inside]) and grown.sum() > inside.sum()
    # Grown by moving the faces out: a point 2.9 mm outside a face is in, 3.1 mm is out.
    square = ObjectRegion(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]), 3.0)
    assert square.covers(np.array([[5.0, -2.9], [5.0, -3.1], [12.9, 12.9]])).tolist() == [
        True,
        False,
        True,
    ]


def test_object_region_needs_a_real_area():
    from palpate.explore.rig import ObjectRegion

    with pytest.raises(DataError, match="one line"):
        ObjectRegion(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]), 1.0)
    with pytest.raises(DataError, match="three"):
        ObjectRegion(np.array([[0.0, 0.0], [1.0, 1.0]]), 1.0)


def test_a_sensor_footprint_checks_its_counts_and_round_trips_through_json():
    curve = SensorFootprint((0.0, 0.5, 1.0), (9, 8, 1), (10, 10, 10), 12, "bench")
    assert curve.press_depth_mm == 12.0 and curve.felt == (9, 8, 1)
    assert SensorFootprint.from_json(json.loads(json.dumps(curve.to_json()))) == curve
    for bad, message in [
        (((0.0, 1.0), (1,), (1, 1)), "one felt and one press count"),
        (((1.0, 0.5), (1, 1), (1, 1)), "must increase"),
        (((-1.0,), (1,), (1,)), "non-negative"),
        (((0.0,), (2,), (1,)), "at most as many felt"),
        (((0.0,), (0,), (0,)), "needs presses"),
    ]:
        with pytest.raises(DataError, match=message):
            SensorFootprint(*bad, 12.0)
    with pytest.raises(DataError, match="press_depth_mm"):
        SensorFootprint((0.0,), (1,), (1,), 0.0)
    with pytest.raises(DataError, match="malformed sensor footprint"):
        SensorFootprint.from_json({"offsets_mm": [0.0]})


def test_a_rig_reports_no_footprint_unless_it_has_one():
    assert DiscRig(np.array([[50.0, 50.0]])).footprint() is None
