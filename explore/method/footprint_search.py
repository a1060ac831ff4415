"""Search, then map, with the measured footprint: expected new objects felt per press.

`FootprintSearchPolicy` is `SearchMapPolicy` with probabilistic clearing (`SoftCoverage`): every
press option's search gain is the expected number of new groups' objects it would feel, and a
found group is also pressed across its likely inside, as the raster's rows run across a block.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.coverage import Coverage
from palpate.explore.method.footprint import Footprint
from palpate.explore.method.policies import PlanningState
from palpate.explore.method.search import (
    SearchMapPolicy,
    _boundary_gain,
    _far_probability,
    _Plan,
    _unpressed,
)
from palpate.explore.method.soft_coverage import SoftCoverage, posterior_presence

__all__ = ["DEFAULT_FOOTPRINT", "FootprintSearchPolicy", "search_gain"]

# The default sensor's footprint at its 12 mm press (benchmarks/footprint.py, 96 presses an
# offset, 0-10 mm in 0.5 mm steps). The method may not import the testbed; a test keeps this
# equal to `palpate.sim.params.measured_footprint(12.0)`.
DEFAULT_FOOTPRINT = Footprint.from_counts(
    [0.5 * k for k in range(21)],
    (96, 96, 96, 95, 96, 96, 96, 96, 95, 94, 92, 86, 75, 58, 41, 19, 12, 0, 0, 0, 0),
    [96] * 21,
    12.0,
)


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


@dataclass
class FootprintSearchPolicy(SearchMapPolicy):
    """`SearchMapPolicy` with probabilistic clearing and mapping across a found group.

    - **search**: any press option not pressed yet, gaining the expected objects of new groups it
      would feel (`search_gain`): the far-field prior times the chance that no chain of objects
      joins the site to a found group, updated by every press that felt nothing through the
      measured P(felt | d). A hole 6 mm from such a press keeps a fifth of its chance (the curve
      feels a bead there 78 % of the time), so it is searched again once fresh ground pays less:
      no hole is written off by a hard radius.
    - **mapping**: ``map_weight`` times the open boundary sites a press resolves (as
      `SearchMapPolicy`; a site is open until its miss chance is at most ``residual``), plus
      ``inside_weight`` times the objects of found groups it would feel at sites not yet
      felt (P(felt | d) times the chance a chain of objects joins the site to a found one): a
      press across a found block's inside, where the boundary terms press its edge hole by hole.

    Attributes:
        footprint: The sensor's measured footprint at the rig's press depth.
        residual: Miss chance at which a site counts as ruled out (the stopping rule's
            resolution: a group is mapped once each boundary site is felt or down to it).
        inside_weight: Worth of feeling one more object of a found group, in new objects found.
    """

    footprint: Footprint = DEFAULT_FOOTPRINT
    residual: float = 0.05
    inside_weight: float = 0.0
    name: str = "search-footprint"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.residual) and 0 < self.residual < 1):
            raise ConfigurationError(f"residual must lie in (0, 1), got {self.residual}")
        if not (math.isfinite(self.inside_weight) and self.inside_weight >= 0):
            raise ConfigurationError(f"inside weight must be >= 0, got {self.inside_weight}")

    def _coverage_of(self, sites: np.ndarray) -> Coverage:
        return SoftCoverage(sites, self.clear_radius_mm, self.footprint, self.residual)

    def _felt(self, plan: _Plan) -> np.ndarray:
        if plan.felt is None:
            coverage = plan.tracker.coverage
            assert isinstance(coverage, SoftCoverage)
            plan.felt = coverage.felt_probability(plan.options)
        return plan.felt

    def _scores(self, state: PlanningState, plan: _Plan, p: np.ndarray) -> np.ndarray:
        """Gain of every press option (0: not eligible)."""
        coverage = plan.tracker.coverage
        assert isinstance(coverage, SoftCoverage)
        felt = self._felt(plan)
        fresh = _unpressed(plan.options, state.presses)
        joined = coverage.joined(p)
        apart = np.clip(1.0 - np.divide(joined, p, out=np.ones_like(p), where=p > 0), 0.0, 1.0)
        prior = _far_probability(state) * apart
        score = search_gain(felt, prior, coverage.miss, ~coverage.found)
        if self.map_weight > 0:
            score += self.map_weight * _boundary_gain(plan.reach, coverage.frontier(), p)
        if self.inside_weight > 0 and coverage.found.any():
            unfelt = ~coverage.found & ~coverage.cleared
            score += self.inside_weight * (felt @ np.where(unfelt, joined, 0.0))
        score = score * fresh
        if self.per_second and state.presses.shape[0]:
            leg = np.hypot(*(plan.options - state.presses[-1]).T)
            score = score / self.time_model.press_time_s(leg)
        return score

    def describe(self) -> dict[str, Any]:
        """A JSON-able description of the policy."""
        return {
            **super().describe(),
            "residual": self.residual,
            "inside_weight": self.inside_weight,
            "footprint_depth_mm": self.footprint.press_depth_mm,
            "footprint_p_felt": list(self.footprint.p_felt),
        }
