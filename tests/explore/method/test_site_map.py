"""The site map (method.site_map): site probabilities drawn as the clusters mask would draw them."""

import numpy as np
import pytest

from palpate.explore import DataError, Grid, Workspace
from palpate.explore.method.gp import LaplaceGPC
from palpate.explore.method.site_map import SiteMap
from palpate.explore.rig import ObjectRegion
from palpate.sim.plate import PlateGeometry
from palpate.sim.truth import ground_truth

PLATE = PlateGeometry()
REGION = PLATE.object_region()
GRID = Workspace().grid(0.5)


@pytest.fixture(scope="module")
def site_map():
    return SiteMap(REGION, GRID)


def _occupancy_at_sites(occupied: np.ndarray) -> np.ndarray:
    rows, cols = PLATE.nearest_hole(REGION.sites[:, 0], REGION.sites[:, 1])
    return occupied[rows, cols].astype(float)


@pytest.mark.parametrize("density", [0.01, 0.05, 0.2, 0.5])
def test_certain_sites_draw_the_ground_truths_clusters(site_map, density):
    """Against the truth's own closing (a distance transform on a 0.1 mm raster)."""
    occupied = np.random.default_rng([3, int(density * 100)]).random(PLATE.shape) < density
    clusters = ground_truth(occupied, GRID, PLATE).clusters
    drawn = site_map.draw(_occupancy_at_sites(occupied)) > 0.5
    assert not np.any(drawn & ~clusters)  # never a cell too many
    assert np.count_nonzero(clusters & ~drawn) <= 0.02 * np.count_nonzero(clusters)
    assert set(np.unique(site_map.draw(_occupancy_at_sites(occupied)))) <= {0.0, 1.0}


def test_a_lone_bead_is_its_disc_and_a_pair_closes_the_gap_between_them(site_map):
    p = np.zeros(len(REGION.sites))
    lone, right = 0, 1  # the first hole and the next one along the row, 8.5 mm away
    assert np.hypot(*(REGION.sites[right] - REGION.sites[lone])) == pytest.approx(8.5)
    p[lone] = 0.9
    drawn = site_map.draw(p)
    centre = REGION.sites[lone]
    gx, gy = np.meshgrid(GRID.xs, GRID.ys)
    r = np.hypot(gx - centre[0], gy - centre[1])
    np.testing.assert_array_equal(drawn > 0, r < REGION.radius_mm)
    p[right] = 0.7
    drawn = site_map.draw(p)
    midpoint = 0.5 * (REGION.sites[lone] + REGION.sites[right])
    iy, ix = GRID.index_of(midpoint[None, :])
    assert drawn[iy[0], ix[0]] == pytest.approx(0.7)  # in the closing of both: the lower p


@pytest.mark.parametrize("threshold", [0.1, 0.35, 0.5, 0.8])
def test_the_map_at_a_threshold_is_the_map_of_the_sites_above_it(site_map, threshold):
    p = np.random.default_rng(5).random(len(REGION.sites)) ** 3
    drawn = site_map.draw(p)
    above = site_map.draw((p >= threshold).astype(float))
    np.testing.assert_array_equal(drawn >= threshold, above > 0.5)


def test_site_probability_is_the_classifiers_at_the_sites(site_map):
    rng = np.random.default_rng(2)
    X = rng.uniform((0, 0), (300, 90), (30, 2))
    y = (X[:, 0] < 100).astype(int)
    gp = LaplaceGPC(optimize=False).fit(X, y)
    np.testing.assert_allclose(site_map.site_probability(gp), gp.proba(REGION.sites), atol=1e-12)
    np.testing.assert_array_equal(site_map.of(gp), site_map.draw(gp.proba(REGION.sites)))


def test_nothing_is_drawn_where_no_site_reaches(site_map):
    drawn = site_map.draw(np.ones(len(REGION.sites)))
    gx, gy = np.meshgrid(GRID.xs, GRID.ys)
    far = np.hypot(gx[..., None] - REGION.sites[:, 0], gy[..., None] - REGION.sites[:, 1])
    beyond = far.min(axis=-1) > REGION.radius_mm + site_map.closing_mm
    assert beyond.any() and np.all(drawn[beyond] == 0.0)
    assert site_map.closing_mm == pytest.approx(PLATE.pitch_mm / 2)


def test_bad_input_is_refused(site_map):
    with pytest.raises(DataError, match="340 sites"):
        site_map.draw(np.zeros(3))
    with pytest.raises(DataError, match=r"\[0, 1\]"):
        site_map.draw(np.full(len(REGION.sites), 1.5))
    uneven = Grid(np.array([0.0, 1.0, 3.0]), np.array([0.0, 1.0, 2.0]))
    with pytest.raises(DataError, match="evenly spaced along x"):
        SiteMap(REGION, uneven)
    with pytest.raises(DataError, match="closing radius"):
        SiteMap(ObjectRegion(REGION.sites, 3.0), GRID, closing_mm=-1.0)
