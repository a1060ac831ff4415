import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest

from palpate.explore.method.footprint import Footprint
from palpate.explore.method.soft_coverage import felt_probability
from palpate.explore.sweeps.bounds import (
    all_felt_chance,
    coverage_bound,
    family_of,
    first_reaching,
    greedy_design,
    hole_shares,
    holes_per_press,
    holes_within,
    presses_to,
    reach,
)

PITCH = 8.5
HALF_DIAGONAL = PITCH / math.sqrt(2)  # 6.01 mm: a press between four holes


def _brute_force(radius: float, samples: int = 20000, seed: int = 0) -> int:
    """Most lattice holes within ``radius`` of random points of one cell (a different method)."""
    points = np.random.default_rng(seed).uniform(0, PITCH, (samples, 2))
    points = np.vstack([points, [[0, 0], [PITCH / 2, 0], [PITCH / 2, PITCH / 2]]])
    ticks = np.arange(-3, 4) * PITCH
    holes = np.array([(x, y) for x in ticks for y in ticks])
    d = np.linalg.norm(points[:, None] - holes[None], axis=-1)
    return int((d <= radius + 1e-9).sum(axis=1).max())


@pytest.mark.parametrize(
    ("radius", "count"),
    [(3.0, 1), (PITCH / 2, 2), (5.9, 2), (HALF_DIAGONAL + 0.01, 4), (8.6, 5), (9.6, 6)],
)
def test_holes_within_a_disc_on_the_hole_lattice(radius, count):
    assert holes_within(radius, PITCH) == count
    assert _brute_force(radius) == count


def test_a_step_footprint_probes_the_holes_inside_it():
    for radius in (3.0, 5.0, 7.0):
        step = Footprint((0.0, radius, radius + 1e-6, 20.0), (1.0, 1.0, 0.0, 0.0), 12.0)
        assert holes_per_press(step, PITCH) == pytest.approx(holes_within(radius, PITCH))
        half = Footprint((0.0, radius, radius + 1e-6, 20.0), (0.5, 0.5, 0.0, 0.0), 12.0)
        assert holes_per_press(half, PITCH) == pytest.approx(holes_within(radius, PITCH) / 2)


def test_the_coverage_bound_of_the_issue():
    # one bead among 340 holes, 24 presses of four holes each: at most 28 %
    assert coverage_bound(24, 340, 4) == pytest.approx(96 / 340)
    assert coverage_bound(24, 340, 4) == pytest.approx(0.282, abs=0.001)
    assert coverage_bound(100, 340, 4) == 1.0
    assert math.isnan(coverage_bound(5, 0, 4))


def _summary(groups, **series):
    return SimpleNamespace(groups=groups, series={k: list(v) for k, v in series.items()})


def test_presses_to_a_level_and_the_reach_of_a_family():
    a = _summary(2, recall_groups=[0, 0.5, 0.5, 1.0, 1.0], iou_clusters=[0, 0.2, 0.6, 0.4, 0.7])
    b = _summary(1, recall_groups=[0, 0, 1.0], iou_clusters=[0, 0.1, 0.3])
    none = _summary(0, recall_groups=[math.nan] * 3)
    assert presses_to(a, "recall_groups", 1.0) == 4 and presses_to(a, "iou_clusters", 0.5) == 3
    assert (
        presses_to(b, "iou_clusters", 0.5) is None and presses_to(none, "recall_groups", 1) is None
    )
    every = reach([a, b, none], lambda s: presses_to(s, "recall_groups", 1.0))
    assert (every.episodes, every.reached, every.median_presses) == (2, 2, 3.5)
    assert every.cell() == "3.5 (2/2)"
    iou = reach([a, b], lambda s: presses_to(s, "iou_clusters", 0.5))
    assert iou.cell() == "3 (1/2)"
    assert reach([b], lambda s: presses_to(s, "iou_clusters", 0.5)).cell() == "- (0/1)"


def test_family_names():
    assert family_of("rings-1") == "rings" and family_of("polyomino-0") == "polyomino"
    assert family_of("c01") == "bundled" and family_of("my-plate") == "bundled"


def _halving_footprint() -> Footprint:
    """P(felt) 0.8 out to 4 mm, 0.5 at 6 mm, nothing past 8 mm."""
    return Footprint((0.0, 4.0, 6.0, 8.0), (0.8, 0.8, 0.5, 0.0), 12.0)


def test_hole_shares_are_what_the_presses_so_far_looked_at():
    holes = np.array([[0.0, 0.0], [6.0, 0.0], [20.0, 0.0]])
    presses = np.array([[0.0, 0.0], [0.0, 0.0], [6.0, 6.0]])
    shares = hole_shares(_halving_footprint(), presses, holes)
    far = np.hypot(6.0, 6.0)  # beyond 8 mm: the third press reaches no hole
    assert far > 8.0
    np.testing.assert_allclose(shares[0], [0.8, 0.5, 0.0])
    np.testing.assert_allclose(shares[1], [1 - 0.2**2, 1 - 0.5**2, 0.0])
    # the third press is 6 mm from the second hole
    np.testing.assert_allclose(shares[2], [1 - 0.2**2, 1 - 0.5**3, 0.0])


def test_all_felt_chance_is_the_mean_product_over_sets_of_distinct_holes():
    rng = np.random.default_rng(4)
    shares = rng.uniform(0, 1, (3, 9))
    for beads in (1, 2, 4, 9):
        brute = [
            np.mean([np.prod(row[list(c)]) for c in itertools.combinations(range(9), beads)])
            for row in shares
        ]
        np.testing.assert_allclose(all_felt_chance(shares, beads), brute, rtol=1e-12)
    np.testing.assert_allclose(all_felt_chance(shares, 1), shares.mean(axis=1))
    assert all_felt_chance(shares, 0).tolist() == [1.0, 1.0, 1.0]
    assert all_felt_chance(np.ones((1, 340)), 8)[0] == pytest.approx(1.0)


def test_first_reaching_a_level():
    assert first_reaching(np.array([0.1, 0.4, 0.5, 0.9])) == 3
    assert first_reaching(np.array([0.1, 0.4]), 0.5) is None
    assert first_reaching(np.array([0.7]), 0.5) == 1


def test_the_greedy_design_presses_between_four_holes_first():
    holes = np.array([[0.0, 0.0], [PITCH, 0.0], [0.0, PITCH], [PITCH, PITCH]])
    reach_four = Footprint((0.0, 6.1, 6.2, 20.0), (0.9, 0.9, 0.0, 0.0), 12.0)
    ticks = np.arange(0.0, PITCH + 1e-9, PITCH / 4)
    candidates = np.stack(np.meshgrid(ticks, ticks), axis=-1).reshape(-1, 2)
    design = greedy_design(reach_four, candidates, holes, 2)
    # 4 x 0.9 at the centre, then 4 x 0.9 x 0.1 there again against 0.09 at a hole
    np.testing.assert_allclose(design, [[PITCH / 2, PITCH / 2]] * 2)


def test_the_greedy_design_matches_a_dense_greedy_search():
    rng = np.random.default_rng(7)
    holes = rng.uniform(0, 40, (25, 2))
    candidates = rng.uniform(0, 40, (300, 2))
    footprint = _halving_footprint()
    felt = felt_probability(footprint, candidates, holes)  # every pair, no neighbour search
    miss, expected = np.ones(len(holes)), []
    for _ in range(12):
        best = int(np.argmax(felt @ miss))
        expected.append(candidates[best])
        miss *= 1 - felt[best]
    np.testing.assert_allclose(greedy_design(footprint, candidates, holes, 12), expected)
