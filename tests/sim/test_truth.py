import math

import numpy as np
import pytest

from palpate.explore import Grid, Workspace
from palpate.sim.geometry import PlateGeometry
from palpate.sim.plate import BeadConfiguration, generate

PLATE = PlateGeometry()
A, B = 3.0, 4.25  # bead radius, closing radius (half the pitch)


def _brute_force_beads(config, points):
    centres = config.centres_mm(PLATE)
    d = np.hypot(points[:, None, 0] - centres[None, :, 0], points[:, None, 1] - centres[None, :, 1])
    beads = (d < A).any(axis=1)
    cap = PLATE.bead_centre_z_mm + np.sqrt(np.clip(A**2 - d**2, 0, None))
    height = np.where(d < A, cap, 0.0).max(axis=1)
    return beads, height


def _closing_by_definition(centres, p, radius):
    """p is in the closing unless some disc of `radius` holding p misses every bead disc."""
    r = np.linspace(0, radius, 41)[:, None]
    theta = np.linspace(0, 2 * np.pi, 181)[None, :]
    z = np.stack([p[0] + r * np.cos(theta), p[1] + r * np.sin(theta)], -1).reshape(-1, 2)
    d = np.hypot(z[:, None, 0] - centres[None, :, 0], z[:, None, 1] - centres[None, :, 1])
    return bool((d.min(axis=1) <= A + radius).all())


def test_beads_and_height_match_a_brute_force_over_every_bead():
    config = generate(4)
    grid = Workspace().grid(0.5)
    truth = config.ground_truth(grid)
    beads, height = _brute_force_beads(config, grid.points())
    np.testing.assert_array_equal(truth.beads.ravel(), beads)
    np.testing.assert_allclose(truth.height.ravel(), height, atol=1e-12)
    assert truth.height.max() == pytest.approx(PLATE.bead_top_z_mm, abs=0.02)
    assert grid.shape == (181, 601) == truth.clusters.shape


@pytest.mark.slow
def test_clusters_match_the_definition_of_the_closing():
    config = generate(9)
    centres = config.centres_mm(PLATE)
    rng = np.random.default_rng(0)
    # Points near the beads, where the closing's boundary lies.
    points = centres[rng.integers(len(centres), size=150)] + rng.uniform(-8, 8, (150, 2))
    xs, ys = np.unique(points[:, 0]), np.unique(points[:, 1])
    clusters = config.ground_truth(Grid(xs, ys)).clusters
    checked = 0
    for x, y in points:
        p = np.array([x, y])
        # Skip points within 0.15 mm of the boundary, where raster resolution decides.
        inner = _closing_by_definition(centres, p, B - 0.15)
        outer = _closing_by_definition(centres, p, B + 0.15)
        if inner != outer:
            continue
        checked += 1
        assert bool(clusters[np.searchsorted(ys, y), np.searchsorted(xs, x)]) == inner, (x, y)
    assert checked > 100


def test_closing_fills_gaps_inside_a_cluster_but_not_a_lone_bead():
    config = BeadConfiguration.from_holes([(2, 2), (2, 3), (3, 2), (3, 3), (7, 20)])
    x0, y0 = float(PLATE.hole_x_mm(2)), float(PLATE.hole_y_mm(2))
    square_centre = (x0 + PLATE.pitch_mm / 2, y0 + PLATE.pitch_mm / 2)
    between = (x0 + PLATE.pitch_mm / 2, y0)
    lone = float(PLATE.hole_x_mm(20)), float(PLATE.hole_y_mm(7))
    xs = np.array(sorted({square_centre[0], lone[0] + 3.2, lone[0] + 2.9}))
    ys = np.array(sorted({y0, square_centre[1], lone[1]}))
    truth = config.ground_truth(Grid(xs, ys))

    def at(x, y):
        return truth.clusters[np.searchsorted(ys, y), np.searchsorted(xs, x)]

    assert at(*square_centre) and at(*between)
    assert not truth.beads[np.searchsorted(ys, between[1]), np.searchsorted(xs, between[0])]
    # Closing a disc with a smaller disc gives the disc back.
    assert at(lone[0] + 2.9, lone[1]) and not at(lone[0] + 3.2, lone[1])


def test_works_on_any_grid_and_on_an_empty_plate():
    grid = Grid(np.array([-5.0, 9.75, 100.0, 400.0]), np.array([6.95, 200.0]))
    config = BeadConfiguration.from_holes([(0, 0)])
    truth = config.ground_truth(grid)
    assert truth.beads.tolist() == [[False, True, False, False], [False] * 4]
    assert truth.height[0, 1] == pytest.approx(PLATE.bead_top_z_mm)
    empty = BeadConfiguration.empty().ground_truth(Workspace().grid(2.5))
    assert not empty.clusters.any() and not empty.beads.any() and not empty.height.any()


def test_cluster_area_is_between_the_discs_and_their_dilation():
    config = generate(2)
    truth = config.ground_truth(Workspace().grid(0.5))
    cell = 0.25
    area_beads = truth.beads.sum() * cell
    assert area_beads == pytest.approx(config.count * math.pi * A**2, rel=0.03)
    assert truth.clusters.sum() * cell > area_beads
    assert truth.clusters.sum() * cell < config.count * PLATE.pitch_mm**2 * 1.5


def test_the_kept_closing_raster_serves_each_plate_its_own_truth():
    """The closing's raster is kept per occupancy: no plate or grid gets another's truth."""
    from palpate.sim import truth as truth_module

    rng = np.random.default_rng(11)
    plates = [generate(rng, clusters=3, beads_mean=5) for _ in range(6)]
    fine, coarse = Workspace().grid(0.5), Workspace().grid(2.5)
    truth_module._free_distance.cache_clear()
    fresh = []
    for config in plates:
        fresh.append([config.ground_truth(g).clusters for g in (fine, coarse)])
        truth_module._free_distance.cache_clear()
    for config, expected in zip(plates + plates[::-1], fresh + fresh[::-1], strict=True):
        for g, clusters in zip((fine, coarse), expected, strict=True):
            np.testing.assert_array_equal(config.ground_truth(g).clusters, clusters)
    assert truth_module._free_distance.cache_info().hits > 0
    assert len({c[1].tobytes() for c in fresh}) == len(plates)  # the plates do differ
    raster = truth_module._free_distance.__wrapped__  # the kept arrays cannot be written to
    occupied = plates[0].occupied
    distance, _, _ = raster(occupied.tobytes(), occupied.shape, PLATE)
    assert not distance.flags.writeable
