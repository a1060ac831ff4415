import math

import numpy as np
import pytest
from scipy import stats

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.method.footprint import Footprint, estimate_footprint, wilson_interval

Z95 = stats.norm.ppf(0.975)


def _wilson(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval in closed form (Wilson 1927)."""
    p = k / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 / (1 + Z95**2 / n) * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n**2))
    return centre - half, centre + half


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (47, 60), (1, 400)])
def test_the_wilson_interval_is_the_closed_form(k, n):
    assert wilson_interval(k, n) == pytest.approx(_wilson(k, n), abs=1e-12)


def test_the_estimate_bins_offsets_and_counts_the_felt_presses():
    rng = np.random.default_rng(0)
    d = rng.uniform(0, 10, 4000)
    truth = 1 / (1 + np.exp(2.0 * (d - 6.0)))  # a logistic footprint, P = 0.5 at 6 mm
    felt = rng.random(d.size) < truth
    fp = estimate_footprint(d, felt, press_depth_mm=12.0, step_mm=0.5)
    bins = np.rint(d / 0.5) * 0.5
    assert fp.offsets_mm == tuple(np.unique(bins))
    for offset, n, k, p, lo, hi in zip(
        fp.offsets_mm, fp.presses, fp.felt, fp.p_felt, fp.lower, fp.upper, strict=True
    ):
        inside = bins == offset
        assert n == inside.sum() and k == felt[inside].sum() and p == k / n
        assert (lo, hi) == pytest.approx(_wilson(k, n), abs=1e-12)
    # the 95 % intervals cover the bins' mean true probability about 95 % of the time
    centres = np.array([truth[bins == o].mean() for o in fp.offsets_mm])
    covered = (np.array(fp.lower) <= centres) & (centres <= np.array(fp.upper))
    assert covered.mean() >= 0.85
    assert fp.radius_at(0.5) == pytest.approx(6.0, abs=0.4)
    assert sum(fp.presses) == d.size and fp.press_depth_mm == 12.0


def test_probability_interpolates_linearly_and_is_zero_past_the_last_offset():
    fp = Footprint((0.0, 2.0, 4.0, 8.0), (1.0, 1.0, 0.6, 0.0), 12.0)
    assert fp.probability(3.0) == pytest.approx(0.8)
    assert fp.probability(6.0) == pytest.approx(0.3)
    assert fp.probability(20.0) == 0.0 and fp.probability(-3.0) == pytest.approx(0.8)
    # a curve still above 0 at its last offset: nothing beyond it (not its last value)
    tail = Footprint((0.0, 4.0, 8.0), (1.0, 0.5, 0.01), 12.0)
    assert tail.probability(8.0) == pytest.approx(0.01) and tail.probability(8.01) == 0.0
    np.testing.assert_allclose(fp.probability(np.array([0.0, 1.0, 5.0])), [1.0, 1.0, 0.45])
    # the curve crosses 0.95 between 2 (1.0) and 4 mm (0.6): 2 + 0.05 / 0.4 * 2
    assert fp.clear_radius_mm(0.05) == pytest.approx(2.25)
    assert fp.clear_radius_mm(0.2) == pytest.approx(3.0)
    assert fp.radius_at(0.5) == pytest.approx(4.0 + 0.1 / 0.6 * 4.0)


def test_the_clear_radius_is_the_first_crossing_and_bounded_by_the_data():
    dip = Footprint((0.0, 1.0, 2.0, 3.0), (1.0, 0.9, 1.0, 0.2), 12.0)
    assert dip.clear_radius_mm(0.05) == pytest.approx(0.5)  # the dip at 1 mm counts
    always = Footprint((0.0, 5.0), (1.0, 0.99), 12.0)
    assert always.clear_radius_mm(0.05) == 5.0  # felt out to the last offset: at least that
    never = Footprint((0.0, 5.0), (0.8, 0.0), 12.0)
    assert never.clear_radius_mm(0.05) == 0.0


def test_the_conservative_radius_uses_the_lower_bounds():
    fp = estimate_footprint([0, 0, 1, 1, 2, 2] * 20, [1, 1, 1, 1, 1, 0] * 20, press_depth_mm=10.0)
    assert fp.clear_radius_mm(0.1, conservative=True) < fp.clear_radius_mm(0.1)
    with pytest.raises(ConfigurationError, match="no intervals"):
        Footprint((0.0, 1.0), (1.0, 0.0), 12.0).clear_radius_mm(conservative=True)


def test_json_round_trip_and_bad_input():
    fp = estimate_footprint([0.0, 0.4, 3.1], [True, True, False], press_depth_mm=11.0)
    assert Footprint.from_json(fp.to_json()) == fp
    with pytest.raises(DataError):
        Footprint.from_json({"offsets_mm": [0.0]})
    with pytest.raises(ConfigurationError, match="increase"):
        Footprint((1.0, 0.0), (1.0, 1.0), 12.0)
    with pytest.raises(ConfigurationError, match=r"\[0, 1\]"):
        Footprint((0.0,), (1.5,), 12.0)
    with pytest.raises(ConfigurationError, match="one felt flag"):
        estimate_footprint([0.0, 1.0], [True], press_depth_mm=12.0)
    with pytest.raises(ConfigurationError, match="non-negative"):
        estimate_footprint([-1.0], [True], press_depth_mm=12.0)
    with pytest.raises(ConfigurationError, match="miss"):
        fp.clear_radius_mm(1.0)
