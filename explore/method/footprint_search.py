"""Search, then map, with the measured footprint: expected new objects felt per press.

`FootprintSearchPolicy` is `SearchMapPolicy` with probabilistic clearing (`SoftCoverage`): every
press option's search gain is the expected number of new groups' objects it would feel, and a
found group is also pressed across its likely inside, as the raster's rows run across a block.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.coverage import Coverage
from palpate.explore.method.footprint import Footprint
from palpate.explore.method.policies import PlanningState
from palpate.explore.method.search import (
    SearchMapPolicy,
    _far_probability,
    _Plan,
    _unpressed,
)
from palpate.explore.method.soft_coverage import SoftCoverage, posterior_presence
from palpate.explore.rig import Workspace

__all__ = ["DEFAULT_FOOTPRINT", "FootprintSearchPolicy", "boundary_gain", "search_gain"]

log = logging.getLogger(__name__)

# The footprint a policy falls back on when the rig reports none (`Rig.footprint` is None: a
# live rig that `rig calibrate` has not measured, a rig of one's own): the testbed's `paper`
# calibration at its 12 mm press (benchmarks/footprint.py --around, nine holes x eight directions
# x 96 seeds: 6,912 presses an offset, 0-10 mm in 0.5 mm steps). The method may not import the
# testbed; a test keeps this equal to `palpate.sim.params.measured_footprint(12.0)`.
# fmt: off
DEFAULT_FOOTPRINT = Footprint.from_counts(
    [0.5 * k for k in range(21)],
    (6912, 6912, 6912, 6911, 6911, 6909, 6910, 6901, 6885, 6820, 6681, 6376, 5579, 4396, 2904,
     1524, 587, 186, 59, 15, 5),
    [6912] * 21,
    12.0,
)
# fmt: on


def search_gain(
    felt: np.ndarray, prior: np.ndarray, miss: np.ndarray, searchable: np.ndarray
) -> np.ndarray:
    """``(m,)`` expected objects of new groups each option's press would feel.

    ``sum_s P(felt | d_os) P(object at s | the presses that missed it)`` over the searchable
    sites s (not found yet).

    Args:
        felt: ``(m, k)`` P(a press at option o feels an object at site s).
        prior: ``(k,)`` P(an object of a group not found yet at s) before the misses.
        miss: ``(k,)`` P(every press that felt nothing missed an object at s).
        searchable: ``(k,)`` sites that count (not found).
    """
    return felt @ np.where(searchable, posterior_presence(prior, miss), 0.0)


def boundary_gain(
    felt: np.ndarray,
    frontier: np.ndarray,
    p: np.ndarray,
    miss: np.ndarray,
    residual: float | np.ndarray,
) -> np.ndarray:
    """``(m,)`` expected boundary sites each option's press resolves, through the footprint.

    A press that feels nothing (chance ``prod_s (1 - p_s P_os)`` over the boundary sites s)
    resolves the sites it brings down to ``residual`` (``miss_s (1 - P_os) <= residual``); one
    that feels an object resolves about one site per object it feels (``sum_s p_s P_os``).

    Args:
        felt: ``(m, k)`` P(a press at option o feels an object at site s).
        frontier: ``(k,)`` a found group's open boundary sites.
        p: ``(k,)`` P(object at s).
        miss: ``(k,)`` P(every press that felt nothing missed an object at s).
        residual: Miss chance at which a boundary site counts as resolved: one for all, or
            ``(k,)`` per site.
    """
    columns = np.flatnonzero(frontier)
    if columns.size == 0:
        return np.zeros(felt.shape[0])
    f = felt[:, columns]
    q = np.clip(p[columns], 0.0, 1.0)
    nothing = np.exp(np.log1p(-np.clip(f * q[None, :], 0.0, 1.0 - 1e-12)).sum(axis=1))
    target = np.broadcast_to(np.asarray(residual, dtype=float), miss.shape)[columns]
    resolved = (f > 0) & (miss[columns][None, :] * (1.0 - f) <= target[None, :])
    return nothing * resolved.sum(axis=1) + f @ q


@dataclass
class FootprintSearchPolicy(SearchMapPolicy):
    """`SearchMapPolicy` with probabilistic clearing and mapping across a found group.

    - **search**: any press option not pressed yet, gaining the expected objects of new groups
      it would feel (`search_gain`): the classifier's p capped at its far field times the
      chance that no chain of objects joins the site to a found group, updated by every press
      that felt nothing through the measured P(felt | d). A hole 6 mm from such a press keeps
      a fifth of its chance (the curve feels a bead there 78 % of the time), so it is searched
      again once fresh ground pays less: no hole is written off by a hard radius.
    - **mapping**: ``map_weight`` times the boundary sites a press is expected to resolve
      (`boundary_gain`; a boundary site is open until its miss chance is at most
      ``boundary_residual``), plus
      ``inside_weight`` times the objects of found groups it would feel at sites not yet
      felt (P(felt | d) times the chance a chain of objects joins the site to a found one): a
      press across a found block's inside, where the boundary terms press its edge hole by hole.

    Attributes:
        footprint: The sensor's measured footprint at the rig's press depth; None (the
            default): the one the rig reports (`PlanningState.footprint`, from `Rig.footprint`),
            or `DEFAULT_FOOTPRINT` when it reports none (logged as a warning).
        residual: Miss chance at which a site counts as ruled out for the search.
        boundary_residual: Miss chance at which a found group's boundary site counts as
            resolved: the stopping rule (a group is mapped once each boundary site is felt or
            down to it; 0.25: one press 6 mm off, where the curve feels a bead 78 % of the time).
        inside_weight: Worth of feeling one more object of a found group, in new objects found.
        prior_from_map: A site's chance before the misses is the classifier's p capped at its
            far-field value (False: the far-field value everywhere, the misses alone lower it).
        cover_first: Search only on the cover's tiles until each is pressed (every hole gets
            its first look, as `SearchMapPolicy` guarantees), the footprint's second looks after.
        cover_pace: The raster's guarantee at a pace (0: off): while fewer of the cover's tiles
            are pressed than ``cover_pace`` times the presses so far (this one included) less
            ``cover_slack``, the press goes to the unpressed tile of the highest search gain,
            before any mapping or second look (confirmations still come first). At 0.875 and
            6 the 85 tiles of the paper's plate are all pressed by press 104 at the latest.
        cover_slack: Presses the search may fall behind that pace (mapping a group found early).
        map_in_slack: Map in the pace's slack: while a found group's boundary is open and
            the search is not behind the pace, the press goes to the best mapping option,
            whatever a fresh tile would gain (False: the two gains compete, and a fresh
            tile's, about the footprint's holes a press times the far-field chance, mostly
            outbids the mapping during the cover).
        map_in_slack_from: With ``map_in_slack``, take the slack for the mapping only once
            this many presses are made (the prior's included); before that the two gains
            compete as without it. 0: from the first press.
        site_stop: Also keep a hole next to a found group open while the classifier's p there
            is at least 0.5 and its miss chance above ``residual``: what the map drawn on the
            holes (`SiteMap`) calls present though no press felt it. Mapping then goes on until
            that map agrees with the presses, not only until the footprint has looked.
    """

    footprint: Footprint | None = None
    residual: float = 0.05
    boundary_residual: float = 0.25
    inside_weight: float = 0.0
    prior_from_map: bool = True
    cover_first: bool = False
    cover_pace: float = 0.0
    cover_slack: float = 0.0
    map_in_slack: bool = False
    map_in_slack_from: int = 0
    site_stop: bool = False
    name: str = "search-footprint"
    _episode_footprint: Footprint | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.residual) and 0 < self.residual < 1):
            raise ConfigurationError(f"residual must lie in (0, 1), got {self.residual}")
        if not (math.isfinite(self.boundary_residual) and 0 < self.boundary_residual < 1):
            raise ConfigurationError(
                f"boundary residual must lie in (0, 1), got {self.boundary_residual}"
            )
        if not (math.isfinite(self.inside_weight) and self.inside_weight >= 0):
            raise ConfigurationError(f"inside weight must be >= 0, got {self.inside_weight}")
        if not (math.isfinite(self.cover_pace) and 0 <= self.cover_pace <= 1):
            raise ConfigurationError(f"cover pace must lie in [0, 1], got {self.cover_pace}")
        if not (math.isfinite(self.cover_slack) and self.cover_slack >= 0):
            raise ConfigurationError(f"cover slack must be >= 0 presses, got {self.cover_slack}")
        start = self.map_in_slack_from
        if isinstance(start, bool) or not isinstance(start, int) or start < 0:
            raise ConfigurationError(
                f"map_in_slack_from must be a whole number of presses >= 0, got {start!r}"
            )

    def reset(self, workspace: Workspace, n_prior: int, rng: np.random.Generator) -> None:
        """Start a new episode (the footprint is taken at the first press)."""
        super().reset(workspace, n_prior, rng)
        self._episode_footprint = None

    @property
    def episode_footprint(self) -> Footprint | None:
        """The footprint this episode presses with (None before its first press)."""
        return self._episode_footprint

    def _footprint_for(self, state: PlanningState) -> Footprint:
        """The given footprint, else the rig's, else `DEFAULT_FOOTPRINT` (said in the log)."""
        if self.footprint is not None:
            return self.footprint
        if state.footprint is not None:
            return state.footprint
        log.warning(
            "%s: the rig reports no sensor footprint; using the default (the testbed's paper "
            "calibration at a 12 mm press). Measure it with `palpate rig calibrate`.",
            self.name,
        )
        return DEFAULT_FOOTPRINT

    def _coverage_of(self, sites: np.ndarray) -> Coverage:
        assert self._episode_footprint is not None  # taken in _setup, before the layout
        return SoftCoverage(sites, self.clear_radius_mm, self._episode_footprint, self.residual)

    def _setup(self, state: PlanningState) -> _Plan:
        if self._plan is None:
            self._episode_footprint = self._footprint_for(state)
        plan = super()._setup(state)
        if plan.felt is None:  # just laid out
            coverage = plan.tracker.coverage
            assert isinstance(coverage, SoftCoverage)
            plan.felt = coverage.felt_probability(plan.options)
            # Equal gains go to the greedy cover's tiles first: the first pass is the cover's.
            plan.tiebreak = np.where(plan.tiles, 0, plan.options.shape[0]) + plan.tiebreak
        return plan

    def boundary(self) -> np.ndarray | None:
        """``(k,)`` the found groups' boundary sites not resolved yet (None before a press).

        Mapping stops when this is empty: every site next to a found one is felt or down to
        ``boundary_residual``.
        """
        coverage = self.coverage
        return None if coverage is None else self._boundary(coverage)

    def _boundary(self, coverage: Coverage) -> np.ndarray:
        assert isinstance(coverage, SoftCoverage)
        return coverage.near_found() & ~coverage.found & (coverage.miss > self.boundary_residual)

    def _felt(self, plan: _Plan) -> np.ndarray:
        assert plan.felt is not None  # set by _setup
        return plan.felt

    def _scores(self, state: PlanningState, plan: _Plan, p: np.ndarray) -> np.ndarray:
        """Gain of every press option (0: not eligible)."""
        coverage = plan.tracker.coverage
        assert isinstance(coverage, SoftCoverage)
        felt = self._felt(plan)
        fresh = _unpressed(plan.options, state.presses)
        joined = coverage.joined(p)
        apart = np.clip(1.0 - np.divide(joined, p, out=np.ones_like(p), where=p > 0), 0.0, 1.0)
        far = _far_probability(state)
        # The classifier's p, capped at its far field, spreads the search as `SearchMapPolicy`'s
        # (low near presses that felt nothing, at its length scale); the misses then refine it
        # at the footprint's scale.
        prior = (np.minimum(p, far) if self.prior_from_map else far) * apart
        score = search_gain(felt, prior, coverage.miss, ~coverage.found)
        if self.cover_first and np.any(plan.tiles & fresh):
            score = np.where(plan.tiles, score, 0.0)  # the cover first: search-map's guarantee
        if self._behind_the_pace(state, plan, fresh):
            paced = np.where(plan.tiles & fresh, score, 0.0)
            if np.any(paced > 0):  # the raster's guarantee: a tile now, the best one
                return self._per_second(state, plan, paced)
        terms = self._mapping(coverage, felt, p, joined)
        if self.map_in_slack and terms and state.presses.shape[0] >= self.map_in_slack_from:
            mapping = sum(terms[1:], terms[0]) * fresh
            if np.any(mapping > 0):  # the pace's slack goes to the mapping
                return self._per_second(state, plan, mapping)
        for term in terms:  # added one by one: the same floats as before the slack's option
            score = score + term
        return self._per_second(state, plan, score * fresh)

    def _mapping(
        self, coverage: SoftCoverage, felt: np.ndarray, p: np.ndarray, joined: np.ndarray
    ) -> list[np.ndarray]:
        """Every option's mapping gains, ``(m,)`` each: the found groups' boundary, inside."""
        terms = []
        if self.map_weight > 0:
            frontier = self._boundary(coverage)
            residual: float | np.ndarray = self.boundary_residual
            if self.site_stop:
                # A hole the map draws as present is resolved at the search's residual: the
                # boundary's would count it resolved already, and nothing would press it.
                drawn = coverage.near_found() & ~coverage.found & (p >= 0.5)
                drawn &= ~frontier & (coverage.miss > self.residual)
                residual = np.where(drawn, self.residual, self.boundary_residual)
                frontier = frontier | drawn
            terms.append(
                self.map_weight * boundary_gain(felt, frontier, p, coverage.miss, residual)
            )
        if self.inside_weight > 0 and coverage.found.any():
            unfelt = ~coverage.found & ~coverage.cleared
            terms.append(self.inside_weight * (felt @ np.where(unfelt, joined, 0.0)))
        return terms

    def _behind_the_pace(self, state: PlanningState, plan: _Plan, fresh: np.ndarray) -> bool:
        """Whether fewer tiles are pressed than the pace asks of the next press (`cover_pace`)."""
        if self.cover_pace <= 0 or not np.any(plan.tiles & fresh):
            return False
        pressed = int(np.count_nonzero(plan.tiles & ~fresh))
        return pressed < self.cover_pace * (state.presses.shape[0] + 1) - self.cover_slack

    def _per_second(self, state: PlanningState, plan: _Plan, score: np.ndarray) -> np.ndarray:
        if self.per_second and state.presses.shape[0]:
            leg = np.hypot(*(plan.options - state.presses[-1]).T)
            score = score / self.time_model.press_time_s(leg)
        return score

    def describe(self) -> dict[str, Any]:
        """A JSON-able description of the policy."""
        return {
            **super().describe(),
            "residual": self.residual,
            "boundary_residual": self.boundary_residual,
            "inside_weight": self.inside_weight,
            "prior_from_map": self.prior_from_map,
            "cover_first": self.cover_first,
            **(
                {"cover_pace": self.cover_pace, "cover_slack": self.cover_slack}
                if self.cover_pace > 0
                else {}  # a run recorded before the pace existed still resumes
            ),
            **({"site_stop": True} if self.site_stop else {}),
            **({"map_in_slack": True} if self.map_in_slack else {}),
            **({"map_in_slack_from": self.map_in_slack_from} if self.map_in_slack_from else {}),
            **self._footprint_description(),
        }

    def _footprint_description(self) -> dict[str, Any]:
        if self.footprint is None:
            return {"footprint": "rig"}  # the run's "footprint" (run.json) holds the rig's
        return {
            "footprint_depth_mm": self.footprint.press_depth_mm,
            "footprint_p_felt": list(self.footprint.p_felt),
        }
