import numpy as np
import pytest

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.catalog import METHODS, PolicySpec
from palpate.explore.method.footprint import Footprint
from palpate.explore.method.footprint_search import (
    DEFAULT_FOOTPRINT,
    FootprintSearchPolicy,
    boundary_gain,
    search_gain,
)
from palpate.explore.method.search import SearchMapPolicy
from palpate.explore.method.settings import Budget
from palpate.explore.method.soft_coverage import SoftCoverage
from palpate.explore.rig import SensorFootprint
from palpate.sim.params import measured_footprint
from tests.explore.analytic_rig import hole
from tests.explore.method.test_search import PlateRig, _presses, _run

# A sensor that feels a bead out to 5 mm only: a press between four holes (6.01 mm) misses them.
NARROW = Footprint((0.0, 5.0, 5.5), (1.0, 1.0, 0.0), 12.0)


class NarrowRig(PlateRig):
    """The analytic plate rig with a 5 mm footprint (`NARROW`)."""

    def __init__(self, centres):
        super().__init__(centres)
        self.contact_mm = 5.0


def test_the_default_footprint_is_the_testbeds_measured_one():
    measured = measured_footprint(12.0)
    assert DEFAULT_FOOTPRINT.offsets_mm == measured.offsets_mm
    assert DEFAULT_FOOTPRINT.felt == measured.felt
    assert DEFAULT_FOOTPRINT.presses == measured.presses


def test_search_gain_matches_a_loop_over_options_and_sites():
    rng = np.random.default_rng(2)
    felt, prior = rng.random((5, 7)), rng.random(7) * 0.5
    miss, searchable = rng.random(7), rng.random(7) < 0.7
    expected = [
        sum(
            felt[o, s] * prior[s] * miss[s] / (prior[s] * miss[s] + 1 - prior[s])
            for s in range(7)
            if searchable[s]
        )
        for o in range(5)
    ]
    np.testing.assert_allclose(search_gain(felt, prior, miss, searchable), expected)


def test_a_bead_the_hard_radius_writes_off_is_found_with_the_measured_footprint():
    bead = np.array(hole(1, 2))
    budget = Budget(4, 20, 0)
    hard = SearchMapPolicy(map_weight=0.0, confirm=False)
    _run(NarrowRig([bead]), hard, budget)
    site = int(np.argmin(np.hypot(*(hard.coverage.sites - bead).T)))
    first_pass = hard._plan.tracker.outcomes[:8]
    assert not any(o.felt_anything for o in first_pass)
    assert hard.coverage.cleared[site]  # ruled out by presses that could not feel it
    soft = FootprintSearchPolicy(footprint=NARROW, map_weight=0.0, confirm=False)
    result = _run(NarrowRig([bead]), soft, budget)
    felt = [i for i, s in enumerate(result.steps) if s.observations.felt]
    assert felt and felt[0] < 24
    assert soft.coverage.found[site]


@pytest.mark.parametrize("prior_from_map", [True, False])
def test_a_bare_plate_is_searched_until_every_hole_is_down_to_the_residual(prior_from_map):
    policy = FootprintSearchPolicy(residual=0.05, prior_from_map=prior_from_map)
    _run(PlateRig([]), policy, Budget(4, 40, 0))
    coverage = policy.coverage
    assert isinstance(coverage, SoftCoverage)
    assert coverage.cleared.all() and coverage.miss.max() <= 0.05
    if prior_from_map:
        return  # the classifier's p orders the presses; the cover's tiles go first on ties only
    presses = np.array([o.xy for o in policy._plan.tracker.outcomes])
    # the first eight presses each probe four fresh holes: a cover before any second look
    first = coverage.reach(presses[:8])
    assert first.sum(axis=1).tolist() == [4] * 8 and first.sum(axis=0).max() == 1


def test_mapping_stops_once_the_boundary_is_resolved():
    group = [hole(1, 2), hole(1, 3), hole(2, 2), hole(2, 3)]
    policy = FootprintSearchPolicy(map_weight=2.0)
    _run(PlateRig(group), policy, Budget(4, 30, 0))
    coverage = policy.coverage
    boundary = policy.boundary()
    assert boundary is not None and not boundary.any()
    around = coverage.near_found() & ~coverage.found
    assert around.sum() == 8 and np.all(coverage.miss[around] <= policy.boundary_residual)
    found = {tuple(np.round(coverage.sites[i], 2)) for i in np.flatnonzero(coverage.found)}
    assert found == {tuple(np.round(g, 2)) for g in group}


def test_pressing_across_a_found_block_goes_inside_it_first():
    block = [hole(r, c) for r in (0, 1, 2, 3) for c in (1, 2, 3, 4, 5)]
    lo, hi = np.min(block, axis=0), np.max(block, axis=0)

    def inside_after_first_felt(weight):
        policy = FootprintSearchPolicy(inside_weight=weight, map_weight=0.0, confirm=False)
        result = _run(PlateRig(block), policy, Budget(4, 12, 0))
        presses = _presses(result)
        felt = next(i for i, s in enumerate(result.steps) if s.observations.felt)
        after = presses[felt + 1 : felt + 5]
        return int(np.all((after >= lo - 1.0) & (after <= hi + 1.0), axis=1).sum())

    counts = {w: inside_after_first_felt(w) for w in (0.0, 5.0)}
    assert counts[5.0] >= 3 and counts[5.0] > counts[0.0], counts


def test_boundary_gain_matches_its_two_outcomes_written_out():
    felt = np.array([[0.9, 0.5, 0.0], [0.2, 0.0, 0.95]])
    frontier = np.array([True, True, True])
    p, miss = np.array([0.3, 0.6, 0.1]), np.array([1.0, 0.4, 1.0])
    residual = 0.25
    expected = []
    for o in range(2):
        nothing = np.prod([1 - p[s] * felt[o, s] for s in range(3)])
        resolved = sum(felt[o, s] > 0 and miss[s] * (1 - felt[o, s]) <= residual for s in range(3))
        expected.append(nothing * resolved + sum(p[s] * felt[o, s] for s in range(3)))
    np.testing.assert_allclose(boundary_gain(felt, frontier, p, miss, residual), expected)
    # option 0 resolves site 0 (0.1) and site 1 (0.4 * 0.5 = 0.2); option 1 only site 2
    assert boundary_gain(felt, ~frontier, p, miss, residual).tolist() == [0.0, 0.0]
    # a residual per site: site 1 resolved at 0.1 only, which option 0's 0.2 does not reach
    per_site = np.array([0.25, 0.1, 0.25])
    counted = boundary_gain(felt, frontier, p, miss, per_site) - felt @ p
    nothing = np.prod(1 - p[None, :] * felt, axis=1)
    np.testing.assert_allclose(counted, nothing * np.array([1, 1]))


def test_named_methods_carry_their_settings():
    plain = PolicySpec("search-footprint").build()
    inside = PolicySpec("search-footprint-inside").build()
    assert METHODS["search-footprint"].fixed and METHODS["search-footprint-inside"].fixed
    assert plain.describe()["inside_weight"] == 0.0
    assert inside.describe()["inside_weight"] > 0.0
    assert plain.describe()["method"] == "search-footprint"
    assert PolicySpec("search-map").build().describe()["class"] == "SearchMapPolicy"


def test_bad_parameters_are_refused():
    with pytest.raises(ConfigurationError, match="residual"):
        FootprintSearchPolicy(residual=0.0)
    with pytest.raises(ConfigurationError, match="boundary residual"):
        FootprintSearchPolicy(boundary_residual=1.0)
    with pytest.raises(ConfigurationError, match="inside"):
        FootprintSearchPolicy(inside_weight=-1.0)


def test_cover_first_presses_every_tile_before_a_second_look():
    policy = FootprintSearchPolicy(cover_first=True, map_weight=0.0, confirm=False)
    result = _run(PlateRig([]), policy, Budget(4, 8, 0))
    plan = policy._plan
    chosen = _presses(result)[:8]  # the prior presses are the policy's too
    tiles = plan.options[plan.tiles]
    assert len(tiles) == 8  # the 4 x 8 plate's cover: eight squares of four
    nearest = [int(np.argmin(np.hypot(*(tiles - xy).T))) for xy in chosen]
    assert all(np.min(np.hypot(*(tiles - xy).T)) < 1e-6 for xy in chosen)
    assert sorted(nearest) == list(range(8))  # each tile once
    assert PolicySpec("search-footprint-cover").build().describe()["cover_first"] is True


# ------------------------------------------------------------- the footprint travels with the rig

# search-footprint's first 24 presses on `lone_heavy_set(7, 1, 4)["clusters-0"]`, rig seed 0,
# policy seed 0, recorded when the footprint was measured around nine holes (6,912 presses an
# offset), near-equal gains became ties (`search._best_first`) and the curve stopped at its last
# offset (`Footprint.probability`); the rig's curve and the method's copy, `DEFAULT_FOOTPRINT`,
# give the same presses.
PAPER_PRESSES = [
    (167.0, 28.2), (184.0, 28.2), (14.0, 62.2), (286.0, 79.2), (99.0, 79.2), (90.5, 11.2),
    (260.5, 11.2), (141.5, 79.2), (209.5, 79.2), (213.75, 83.45), (107.5, 11.2), (111.75, 6.95),
    (99.0, 53.7), (184.0, 32.45), (158.5, 79.2), (175.5, 45.2), (184.0, 11.2), (201.0, 19.7),
    (14.0, 11.2), (243.5, 11.2), (167.0, 11.2), (154.25, 19.7), (145.75, 19.7), (150.0, 6.95),
]  # fmt: skip


def _sim_episode(calibration, budget):
    from palpate.explore.episode import run_episode
    from palpate.explore.method.settings import EpisodeSettings
    from palpate.sim import SensorParams, SimRig
    from palpate.sim.families import lone_heavy_set

    plate = lone_heavy_set(7, 1, 4)["clusters-0"]
    policy = PolicySpec("search-footprint").build()
    with SimRig(plate, seed=0, sensor=SensorParams(calibration=calibration)) as rig:
        settings = EpisodeSettings(save_images=False)
        result = run_episode(rig, policy, seed=0, budget=budget, settings=settings)
    return result, policy.policy


def test_under_the_paper_calibration_search_footprint_presses_as_recorded():
    result, policy = _sim_episode("paper", Budget(8, 16, 0))
    assert _presses(result).tolist() == [list(p) for p in PAPER_PRESSES]
    assert policy.episode_footprint == DEFAULT_FOOTPRINT


def test_under_the_reference_calibration_the_policy_gets_the_reference_curve():
    _, policy = _sim_episode("reference", Budget(1, 0, 0))
    reference = measured_footprint(12.0, "reference")
    assert policy.episode_footprint == reference != DEFAULT_FOOTPRINT
    assert policy.coverage.footprint == reference  # the clearing reads the reference curve
    assert policy.describe()["footprint"] == "rig"


def test_a_rig_without_a_footprint_gets_the_default_said_in_the_log(caplog):
    policy = FootprintSearchPolicy()
    with caplog.at_level("WARNING", logger="palpate.explore.method.footprint_search"):
        _run(PlateRig([]), policy, Budget(2, 0, 0))
    assert policy.episode_footprint is DEFAULT_FOOTPRINT
    assert "reports no sensor footprint" in caplog.text


def test_a_footprint_given_to_the_policy_wins_over_the_rigs():
    class Reporting(PlateRig):
        def footprint(self):
            return SensorFootprint((0.0, 9.0), (10, 0), (10, 10), 12.0, "test")

    reported = FootprintSearchPolicy()
    _run(Reporting([]), reported, Budget(2, 0, 0))
    assert reported.episode_footprint.offsets_mm == (0.0, 9.0)
    given = FootprintSearchPolicy(footprint=NARROW)
    _run(Reporting([]), given, Budget(2, 0, 0))
    assert given.episode_footprint is NARROW
    assert given.describe()["footprint_p_felt"] == [1.0, 1.0, 0.0]


def test_the_pace_presses_a_tile_whenever_the_search_falls_behind():
    # Two beads side by side: mapping them would outbid the search; at pace 1 no press may.
    beads = [hole(1, 2), hole(1, 3)]
    paced = FootprintSearchPolicy(cover_pace=1.0, confirm=False)
    result = _run(PlateRig(beads), paced, Budget(4, 6, 0))
    plan = paced._plan
    tiles = plan.options[plan.tiles]
    presses = _presses(result)
    at_tile = [np.min(np.hypot(*(tiles - p).T)) < 0.5 for p in presses]
    assert all(at_tile[: len(tiles)])  # the cover's 8 tiles first, ordered by the search gain
    free = FootprintSearchPolicy(confirm=False)
    loose = _presses(_run(PlateRig(beads), free, Budget(4, 6, 0)))
    assert not all(np.min(np.hypot(*(tiles - p).T)) < 0.5 for p in loose[:8])
    with pytest.raises(ConfigurationError, match="cover pace"):
        FootprintSearchPolicy(cover_pace=1.5)
    with pytest.raises(ConfigurationError, match="cover slack"):
        FootprintSearchPolicy(cover_slack=-1.0)
    assert "cover_pace" not in FootprintSearchPolicy().describe()
    assert (
        METHODS["search-footprint-paced"]
        .make(PolicySpec("search-footprint-paced"))
        .describe()["cover_pace"]
        == 0.875
    )


def test_mapping_in_the_slack_maps_a_found_group_at_once_and_keeps_the_pace():
    beads = [hole(1, 2), hole(1, 3)]
    paced = dict(cover_first=True, cover_pace=0.875, cover_slack=2.0, confirm=False)
    runs = {}
    for in_slack in (False, True):
        policy = FootprintSearchPolicy(map_in_slack=in_slack, **paced)
        result = _run(PlateRig(beads), policy, Budget(4, 8, 0))
        tiles = policy._plan.options[policy._plan.tiles]
        at_tile = np.array([np.min(np.hypot(*(tiles - p).T)) < 0.5 for p in _presses(result)])
        felt = [i for i, s in enumerate(result.steps) if s.observations.felt]
        runs[in_slack] = at_tile, felt[0]
    competing, first = runs[False]
    # a fresh tile outbids the mapping during most of the cover: right after the detection too
    assert competing[first + 1 : first + 5].all() and competing[:8].sum() >= 7
    in_slack, first = runs[True]
    assert not in_slack[first + 1]  # the press after the first detection maps
    pressed = np.cumsum(in_slack)
    for n in range(1, in_slack.size + 1):  # the pace: each press leaves at most one tile owed
        assert pressed[n - 1] >= min(8, 0.875 * n - 2.0 - 1.0)
    bare = [
        _presses(
            _run(PlateRig([]), FootprintSearchPolicy(map_in_slack=m, **paced), Budget(4, 8, 0))
        )
        for m in (False, True)
    ]
    np.testing.assert_array_equal(*bare)  # nothing found, nothing to map: the same presses
    assert FootprintSearchPolicy(map_in_slack=True).describe()["map_in_slack"] is True
    assert "map_in_slack" not in FootprintSearchPolicy().describe()  # old runs still resume


def test_mapping_in_the_slack_from_a_press_on_presses_as_competing_until_then():
    beads = [hole(1, 2), hole(1, 3)]
    paced = dict(cover_first=True, cover_pace=0.875, cover_slack=2.0, confirm=False)
    runs = {}
    for start in (None, 6):
        policy = FootprintSearchPolicy(
            map_in_slack=start is not None, map_in_slack_from=start or 0, **paced
        )
        result = _run(PlateRig(beads), policy, Budget(4, 8, 0))
        tiles = policy._plan.options[policy._plan.tiles]
        presses = _presses(result)
        at_tile = np.array([np.min(np.hypot(*(tiles - p).T)) < 0.5 for p in presses])
        runs[start] = presses, at_tile
    (competing, _), (late, late_at_tile) = runs[None], runs[6]
    np.testing.assert_array_equal(late[:6], competing[:6])  # the same presses until press 6
    assert competing[6].tolist() != late[6].tolist() and not late_at_tile[6]  # then it maps
    assert FootprintSearchPolicy(map_in_slack_from=40).describe()["map_in_slack_from"] == 40
    assert "map_in_slack_from" not in FootprintSearchPolicy().describe()
    with pytest.raises(ConfigurationError, match="map_in_slack_from"):
        FootprintSearchPolicy(map_in_slack_from=-1)
    late_method = PolicySpec("search-footprint-late").build().describe()
    assert late_method["map_in_slack"] is True and late_method["map_in_slack_from"] == 40


def _classifier_after(result, settings):
    """The episode's last classifier, rebuilt at its recorded theta from its observations."""
    import dataclasses

    from palpate.explore.method.observations import Observations

    points = Observations.concat([s.observations for s in result.steps])
    params = dataclasses.replace(settings.gp, theta=result.steps[-1].theta, optimize=False)
    return params.build().fit(points.xy, points.labels)


@pytest.mark.parametrize("site_stop", [False, True])
def test_the_site_stop_maps_until_no_unfelt_hole_beside_a_group_is_drawn(site_stop):
    """A diagonal pair: the square's other two holes, next to both beads, are drawn as present.

    Without the site stop the footprint has looked at them and mapping stops with the
    classifier's p still above 0.5 there; with it, mapping presses beside them until it is not.
    """
    from palpate.explore.method.settings import EpisodeSettings

    pair = [hole(1, 2), hole(2, 3)]
    policy = FootprintSearchPolicy(map_weight=2.0, site_stop=site_stop)
    settings = PolicySpec("search-map").settings(EpisodeSettings(save_images=False))
    result = _run(PlateRig(pair), policy, Budget(4, 30, 0))
    coverage = policy.coverage
    p = _classifier_after(result, settings).proba(coverage.sites)
    beside = coverage.near_found() & ~coverage.found
    drawn_unfelt = beside & (p >= 0.5) & (coverage.miss > policy.residual)
    assert drawn_unfelt.any() != site_stop
