import numpy as np
import pytest

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.coverage import Coverage, PressOutcome
from palpate.explore.method.footprint import Footprint
from palpate.explore.method.soft_coverage import (
    SoftCoverage,
    miss_probability,
    posterior_presence,
)

# P(felt | d): 1 to 4 mm, then falling linearly to 0 at 8 mm (0.5 at 6 mm).
RAMP = Footprint((0.0, 4.0, 8.0), (1.0, 1.0, 0.0), 12.0)
SITES = np.array([[0.0, 0.0], [6.0, 0.0], [8.5, 0.0], [20.0, 0.0]])
NOTHING = np.zeros((0, 2))


def _empty(xy):
    return PressOutcome((float(xy[0]), float(xy[1])), NOTHING)


def test_miss_is_the_product_of_the_misses_in_closed_form():
    coverage = SoftCoverage(SITES, 6.0, RAMP, residual=0.05)
    for _ in range(3):
        coverage.absorb(_empty((0.0, 0.0)))
    # site 0 under the press: capped at 0.99 felt; 6 mm: 0.5; 8.5 mm and beyond: never felt.
    np.testing.assert_allclose(coverage.miss, [0.01**3, 0.5**3, 1.0, 1.0])
    np.testing.assert_array_equal(coverage.cleared, [True, False, False, False])
    coverage.absorb(_empty((0.0, 0.0)))
    assert not coverage.cleared[1]  # 0.5^4 = 0.0625 > 0.05
    coverage.absorb(_empty((0.0, 0.0)))
    assert coverage.cleared[1]  # 0.5^5 = 0.031


def test_miss_probability_counts_every_press_felt_or_not_in_closed_form():
    presses = np.array([[0.0, 0.0], [0.0, 0.0], [12.0, 0.0]])
    # site 0: under two presses (0.01 each) and 12 mm from the third; site 1 (6 mm): 0.5 twice,
    # and 6 mm from the third; site 2 (8.5 mm): 3.5 mm from the third, felt there (cap 0.99).
    np.testing.assert_allclose(miss_probability(RAMP, presses, SITES), [0.01**2, 0.5**3, 0.01, 1.0])
    np.testing.assert_array_equal(miss_probability(RAMP, NOTHING, SITES), np.ones(4))


def test_a_hole_at_six_mm_is_not_ruled_out_by_one_press_where_the_hard_radius_rules_it_out():
    soft = SoftCoverage(SITES, 6.0, RAMP, residual=0.05)
    hard = Coverage(SITES, 6.0)
    for coverage in (soft, hard):
        coverage.absorb(_empty((0.0, 0.0)))
    assert hard.cleared[1] and not soft.cleared[1]
    assert soft.open[1]


def test_a_felt_press_marks_its_site_and_clears_nothing():
    coverage = SoftCoverage(SITES, 6.0, RAMP)
    coverage.absorb(PressOutcome((6.0, 0.0), np.array([[6.2, 0.1]])))
    assert coverage.found.tolist() == [False, True, False, False]
    np.testing.assert_array_equal(coverage.miss, 1.0)


def test_a_press_that_felt_nothing_on_a_once_felt_site_refutes_it():
    coverage = SoftCoverage(SITES, 6.0, RAMP)
    coverage.absorb(PressOutcome((8.5, 0.0), np.array([[8.4, 0.0]])))
    coverage.absorb(_empty((8.6, 0.0)))
    assert coverage.refuted[2] and not coverage.found.any()


def test_posterior_presence_matches_a_monte_carlo_of_the_misses():
    rng = np.random.default_rng(5)
    prior, felt = 0.3, np.array([0.8, 0.5, 0.25])  # three presses that felt nothing
    n = 400_000
    present = rng.random(n) < prior
    detected = present[:, None] & (rng.random((n, 3)) < felt[None, :])
    all_missed = ~detected.any(axis=1)
    simulated = present[all_missed].mean()
    miss = np.prod(1.0 - felt)
    expected = posterior_presence(np.array([prior]), np.array([miss]))[0]
    assert simulated == pytest.approx(expected, abs=0.004)
    assert posterior_presence(np.array([1.0, 0.0]), np.array([0.0, 0.5])).tolist() == [0.0, 0.0]


def test_bad_settings_are_refused():
    with pytest.raises(ConfigurationError, match="footprint"):
        SoftCoverage(SITES, 6.0)
    with pytest.raises(ConfigurationError, match="residual"):
        SoftCoverage(SITES, 6.0, RAMP, residual=1.5)
