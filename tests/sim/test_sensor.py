"""The default sensor shows the paper's physics (ARCHITECTURE.md, Testbed); tests hold it there."""

import numpy as np
import pytest

from palpate.explore.method.perception import observations, perceive
from palpate.explore.rig import Workspace
from palpate.sim import BeadConfiguration, SensorParams, SimRig
from palpate.sim.depth import ReliefCache
from palpate.sim.geometry import PlateGeometry
from palpate.sim.sensor import DenseTact, _clear_of, _depth_pass, reference_image, valid_mask

EPS = 1.55
PLATE = PlateGeometry()
LONE = BeadConfiguration.from_holes([(5, 17)])
BX, BY = LONE.centres_mm(PLATE)[0]


@pytest.fixture(scope="module")
def bare():
    with SimRig(BeadConfiguration.empty(), seed=11) as rig:
        yield rig


@pytest.fixture(scope="module")
def lone():
    with SimRig(LONE, seed=5) as rig:
        yield rig


def test_bare_foam_stays_below_eps_everywhere(bare):
    for x, y in [(150.0, 45.2), (9.75, 6.95), (100.0, 50.0), (0.0, 90.4)]:
        deformation = bare.device.deformation(x, y)
        assert deformation.max() < EPS
        centre = deformation.shape[0] // 2
        assert deformation[centre, centre] == pytest.approx(0.5, abs=0.02)


def test_no_false_cluster_on_bare_foam(bare):
    rng = np.random.default_rng(2024)
    points = rng.uniform([0, 0], [300, 90.4], (40, 2))
    labels = [label for x, y in points for label in observations(bare.press(x, y)).labels]
    assert labels == [0] * 40


def test_bead_under_the_axis_gives_a_centred_two_to_four_mm_bump(lone):
    deformation = lone.device.deformation(BX, BY)
    assert 2.0 <= deformation.max() <= 4.0
    assert deformation.max() == pytest.approx(2.7, abs=0.2)  # the prototype's 2.7 mm
    touch = lone.press(BX, BY)
    v, u = np.unravel_index(np.argmax(deformation), deformation.shape)
    ((x, y),) = touch.pixels_to_workspace(np.array([v]), np.array([u]))
    assert np.hypot(x - BX, y - BY) < 1.0
    (cluster,) = perceive(touch).clusters
    assert np.hypot(cluster.x - BX, cluster.y - BY) < 1.0


def test_image_follows_the_touch_pixel_convention(lone):
    # Press 3 mm left of and 2 mm above the bead; the bump sits where workspace_to_pixels says.
    touch = lone.press(BX - 3.0, BY + 2.0)
    (v,), (u,) = touch.workspace_to_pixels(np.array([[BX, BY]]))
    deformation = lone.device.deformation(BX - 3.0, BY + 2.0)
    peak_v, peak_u = np.unravel_index(np.argmax(deformation), deformation.shape)
    # The gel pulls the peak a little towards the axis, never by more than a mm.
    assert np.hypot(peak_u - u, peak_v - v) * touch.mm_per_px < 1.0
    assert peak_u > touch.shape[1] / 2 and peak_v > touch.shape[0] / 2


@pytest.mark.parametrize(("offset_mm", "seen"), [(0.0, True), (5.0, True), (9.0, False)])
def test_detection_fades_out_off_the_axis(lone, offset_mm, seen):
    touch = lone.press(BX + offset_mm, BY)
    assert observations(touch).labels.tolist() == [1 if seen else 0]


def test_bead_beyond_the_contact_disc_gives_nothing_above_eps(lone):
    for dx, dy in [(18.0, 0.0), (0.0, -17.0), (12.0, 12.0)]:
        deformation = lone.device.deformation(BX + dx, BY + dy)
        assert deformation.max() < EPS
        assert deformation.max() == pytest.approx(0.5, abs=0.02)  # bare foam


def test_neighbouring_presses_differ_smoothly(lone):
    for x, y in [(BX, BY), (BX + 3.0, BY - 1.0), (BX + 5.5, BY + 2.0)]:
        base = lone.device.deformation(x, y)
        steps = (0.05, 0.1, 0.25, 0.5)
        changes = [np.abs(lone.device.deformation(x + s, y) - base).max() for s in steps]
        # At most about 1 mm of deformation per mm of travel, and growing with the travel.
        assert all(c <= s + 0.01 for c, s in zip(changes, steps, strict=True))
        assert changes == sorted(changes)


def test_reference_and_valid_mask():
    params = SensorParams()
    reference, valid = reference_image(params), valid_mask(params)
    assert reference.shape == valid.shape == (640, 640)
    centre = reference[319:321, 319:321]
    assert centre.max() < 1e-3
    assert reference.max() == pytest.approx(params.dome_radius_mm, abs=1e-4)
    expected = np.pi * params.dome_radius_mm**2 / params.mm_per_px**2
    assert valid.sum() == pytest.approx(expected, rel=0.01)


def test_outside_the_gel_the_image_is_the_reference(lone):
    touch = lone.press(BX, BY)
    np.testing.assert_array_equal(touch.depth[~touch.valid], touch.reference[~touch.valid])


def test_the_image_is_the_resized_contact_inside_the_gel_and_plus_zero_outside(lone):
    """The masked copy gives np.where's floats bit for bit, noise of either sign included."""
    import cv2

    device = lone.device
    n = device.params.contact_px
    contact = np.random.default_rng(3).normal(0.0, 2.0, (n, n)).astype(np.float32)
    image = device._to_image(contact)
    side = device.physical.image_px
    resized = cv2.resize(contact, (side, side), interpolation=cv2.INTER_LINEAR)
    expected = np.where(valid_mask(device.physical), resized, np.float32(0))
    assert image.dtype == np.float32 and image.tobytes() == expected.tobytes()  # +0, never -0
    assert (image[~device.valid] == 0).all() and (resized[~device.valid] < 0).any()


def test_quantization_option():
    params = SensorParams(quantization_mm=0.05, relief="direct")
    with SimRig(LONE, sensor=params) as rig:
        touch = rig.press(BX + 1.0, BY)
    steps = touch.depth / 0.05
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
    assert (np.abs(touch.depth - touch.reference) > EPS).any()


def test_clear_of_measures_the_distance_to_the_rectangle():
    extent = Workspace(0.0, 10.0, 0.0, 10.0)
    assert _clear_of(extent, np.array([[13.0, 5.0]]), 2.9)
    assert not _clear_of(extent, np.array([[13.0, 5.0]]), 3.0)  # exactly 3 mm from the edge
    assert _clear_of(extent, np.array([[13.0, 14.0]]), 4.9)  # 5 mm from the corner
    assert not _clear_of(extent, np.array([[13.0, 14.0]]), 5.1)
    assert not _clear_of(extent, np.array([[50.0, 50.0], [5.0, 5.0]]), 0.1)  # one inside


def test_shared_blank_tiles_give_the_scene_s_own_relief_bit_for_bit():
    # Beads in every hole of the plate's outer rows and columns cross many tile edges.
    rows, cols = PLATE.shape
    edge = [(r, c) for r in range(rows) for c in range(cols) if r in (0, rows - 1) or c == 7]
    config = BeadConfiguration.from_holes(edge)
    device = DenseTact(config, PLATE, SensorParams(), PLATE.workspace())
    shared = device.depth_pass
    shared.build_all()
    own = ReliefCache(_depth_pass(config, PLATE, SensorParams()), shared.workspace)
    own.build_all()
    assert 0 < shared._free.sum() < shared.tile_count
    np.testing.assert_array_equal(shared._image.view(np.uint32), own._image.view(np.uint32))
    # The comparison can tell: taking every tile from the blank loses the beads.
    wrong = ReliefCache(own.source, own.workspace, blank=shared._blank, free=np.ones(own.tiles))
    wrong.build_all()
    assert not np.array_equal(wrong._image, own._image)
    other = DenseTact(LONE, PLATE, SensorParams(), PLATE.workspace())
    assert other.depth_pass._blank is shared._blank  # one bead-free plate for the process
