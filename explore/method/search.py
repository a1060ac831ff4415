"""Search, then map: coverage-ordered search for new groups, boundary presses, confirmations.

`SearchMapPolicy` presses a fixed cover of the object sites (the raster's guarantee) in the order
of expected new groups per press, maps a found group's boundary while that pays more, and checks
a lone detection with a second press before trusting it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.method.coverage import Coverage, CoverageTracker, greedy_cover
from palpate.explore.method.gp import probit_average
from palpate.explore.method.metrics import RigTimeModel
from palpate.explore.method.policies import PlanningState
from palpate.explore.rig import Workspace

__all__ = ["SearchMapPolicy", "press_options"]

# A press within this of an earlier one repeats it (the simulated noise too): not pressed again.
_SAME_PRESS_MM = 0.5
# How far a confirming or disputing press moves off a point already pressed, mm.
_NUDGE_MM = 1.5
_TIE = 1e-9  # scores this close, relative to the best, are a tie (`_best_first`)


def press_options(sites: np.ndarray, pitch_mm: float) -> np.ndarray:
    """Where a press can go: each site and the midpoint of each close pair, ``(m, 2)`` mm.

    Pairs up to a diagonal of the ``pitch_mm`` lattice apart count, so on a square lattice these
    are the holes, the edges' midpoints (two holes in reach) and the squares' centres (four).
    Sorted by row, then column, so ties break in raster order.
    """
    d = np.hypot(sites[:, None, 0] - sites[None, :, 0], sites[:, None, 1] - sites[None, :, 1])
    i, j = np.nonzero(np.triu(d <= pitch_mm * math.sqrt(2.0) * 1.01, 1))
    points = np.vstack([sites, 0.5 * (sites[i] + sites[j])])
    points = np.unique(np.round(points, 6), axis=0)
    return points[np.lexsort((points[:, 0], points[:, 1]))]


def _best_first(score: np.ndarray, tiebreak: np.ndarray, k: int) -> list[int]:
    """The indices of the ``k`` best scores, best first; near-equal scores go by ``tiebreak``.

    Scores within ``_TIE`` (relative to the best) of the best one left count as equal: equal
    gains reach the options by sums over different sites in different orders, so they differ
    in their last bits, and the tie-break (the cover's tiles first, then a seeded order) must
    decide between them, not the rounding.
    """
    left = np.ones(score.size, dtype=bool)
    order: list[int] = []
    for _ in range(min(k, score.size)):
        best = float(np.max(score[left]))
        tied = np.flatnonzero(left & (score >= best - _TIE * abs(best)))
        pick = int(tied[np.argmin(tiebreak[tied])])
        order.append(pick)
        left[pick] = False
    return order


def _lattice_sites(lo: np.ndarray, hi: np.ndarray, pitch_mm: float) -> np.ndarray:
    """A square lattice of sites over [lo, hi] (a rig that names no object region)."""
    xs = np.arange(lo[0], hi[0] + 1e-9, pitch_mm)
    ys = np.arange(lo[1], hi[1] + 1e-9, pitch_mm)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


@dataclass
class _Plan:
    """One episode's fixed geometry: sites, press options, their reach and the cover."""

    tracker: CoverageTracker
    options: np.ndarray
    reach: np.ndarray
    tiles: np.ndarray
    tiebreak: np.ndarray
    confirm_tried: np.ndarray
    disputes: np.ndarray
    felt: np.ndarray | None = None


@dataclass
class SearchMapPolicy:
    """Coverage search for new groups, boundary mapping by expected gain, lone detections confirmed.

    Every press is one of:

    - a **confirmation**, first: a site felt once with no other detection within
      ``support_pitches`` is pressed on before anything else (a false detection does not
      survive it; a real bead is felt twice); while
      the map still calls some point within the clear radius of a refuted detection present
      (p >= 0.5), a press goes where it is highest, up to ``dispute_presses`` times, so that
      the map forgets it;
    - a **search** press at a tile of a fixed greedy cover of the sites (on the paper's plate the
      85 squares of four holes that a 17 mm raster presses), gaining the expected new objects in
      its reach, sum over open sites of P(an object there that no chain of objects joins to a
      found one) (`Coverage.joined`, from the classifier's probabilities, capped at their far
      field value: near a found group they are that group's pull); no tile is pressed
      twice, so every site is ruled out or felt within as many search presses as the cover has
      tiles;
    - a **mapping** press at any press option reaching a found group's open boundary sites,
      gaining ``map_weight`` times the boundary sites it is expected to resolve (all of them
      when none holds an object, else about one per object). A group is mapped once its
      boundary sites are each felt or cleared: the stopping rule, at the footprint's resolution.

    The larger gain wins (per second of rig time with ``per_second``). When no tile and no
    boundary is left, the straddle score (1.96 sigma - |mu|) over the candidate grid decides.

    Attributes:
        clear_radius_mm: The radius within which a press would have felt a bead (feed it from
            the sensor's measured footprint; about 6 mm in the testbed).
        map_weight: Worth of resolving one boundary site, in new objects found.
        confirm: Confirm lone detections.
        support_pitches: Another detection within this many site pitches supports one, which
            is then not lone (2: the next tile of the cover; a false detection has no such
            neighbour, while the tiles over one group feel it side by side).
        dispute_presses: Most presses beside a refuted detection.
        per_second: Divide each gain by the press cycle's rig time from the last press.
        time_model: The rig-time model of a press cycle.
        name: Policy name used in results and tables.
    """

    clear_radius_mm: float = 6.0
    map_weight: float = 0.35
    confirm: bool = True
    support_pitches: float = 2.0
    dispute_presses: int = 2
    per_second: bool = False
    time_model: RigTimeModel = field(default_factory=RigTimeModel)
    name: str = "search-map"
    _rng: np.random.Generator | None = field(default=None, init=False, repr=False)
    _plan: _Plan | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.clear_radius_mm) and self.clear_radius_mm > 0):
            raise ConfigurationError(
                f"clear radius must be positive mm, got {self.clear_radius_mm}"
            )
        if not (math.isfinite(self.map_weight) and self.map_weight >= 0):
            raise ConfigurationError(f"map weight must be >= 0, got {self.map_weight}")
        if not (math.isfinite(self.support_pitches) and self.support_pitches >= 0):
            raise ConfigurationError(f"support must be >= 0 pitches, got {self.support_pitches}")
        if self.dispute_presses < 0:
            raise ConfigurationError(f"dispute presses must be >= 0, got {self.dispute_presses}")

    def reset(self, workspace: Workspace, n_prior: int, rng: np.random.Generator) -> None:
        """Start a new episode (the cover is laid out at the first press)."""
        self._rng, self._plan = rng, None

    @property
    def coverage(self) -> Coverage | None:
        """The episode's coverage bookkeeping (None before the first press)."""
        return None if self._plan is None else self._plan.tracker.coverage

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """Return the next press (x, y) mm."""
        return self._ranked(state, 1, commit=True)[0]

    def ranked(self, state: PlanningState, k: int) -> list[tuple[float, float]]:
        """The ``k`` best presses, best first, mm (a confirmation, when due, is the only one).

        Changes nothing: `choose` alone counts a confirmation as done.
        """
        return self._ranked(state, k, commit=False)

    def _ranked(self, state: PlanningState, k: int, commit: bool) -> list[tuple[float, float]]:
        plan = self._setup(state)
        plan.tracker.sync(state.presses, state.gp.X, state.gp.y)
        coverage = plan.tracker.coverage
        mean, var = state.gp.latent(coverage.sites)
        p = probit_average(mean, var)
        check = self._confirmation(state, plan, commit)
        if check is not None:
            return [check]
        score = self._scores(state, plan, p)
        eligible = np.flatnonzero(score > 0)
        if eligible.size == 0:
            return self._straddle(state, k)
        order = _best_first(score[eligible], plan.tiebreak[eligible], k)
        return [(float(x), float(y)) for x, y in plan.options[eligible[order]]]

    # ------------------------------------------------------------------ the parts

    def _setup(self, state: PlanningState) -> _Plan:
        if self._plan is not None:
            return self._plan
        if self._rng is None:
            raise DataError("SearchMapPolicy.choose called before reset")
        region = state.candidates.region
        if region is not None:
            sites = np.asarray(region.sites, dtype=float)
        else:  # no object region: sites on a lattice whose squares the footprint just covers
            grid = state.candidates.grid
            iy, ix = np.nonzero(state.candidates.allowed)
            lo = np.array([grid.xs[ix].min(), grid.ys[iy].min()])
            hi = np.array([grid.xs[ix].max(), grid.ys[iy].max()])
            sites = _lattice_sites(lo, hi, self.clear_radius_mm * math.sqrt(2.0))
        coverage = self._coverage_of(sites)
        options = press_options(coverage.sites, coverage.pitch_mm)
        inside = np.array([state.workspace.contains(x, y) for x, y in options])
        options = options[inside]
        reach = coverage.reach(options)
        tiles = np.zeros(options.shape[0], dtype=bool)
        tiles[greedy_cover(reach)] = True
        k = coverage.sites.shape[0]
        self._plan = _Plan(
            CoverageTracker(coverage),
            options,
            reach,
            tiles,
            self._rng.permutation(options.shape[0]),
            np.zeros(k, dtype=bool),
            np.zeros(k, dtype=np.int64),
        )
        return self._plan

    def _coverage_of(self, sites: np.ndarray) -> Coverage:
        """The coverage bookkeeping of an episode's sites (a hard clear radius here)."""
        return Coverage(sites, self.clear_radius_mm)

    def _confirmation(
        self, state: PlanningState, plan: _Plan, commit: bool
    ) -> tuple[float, float] | None:
        """The press that checks a lone or refuted detection, when one is due."""
        if not self.confirm:
            return None
        coverage = plan.tracker.coverage
        support = self.support_pitches * coverage.pitch_mm
        due = np.flatnonzero(coverage.lone(support) & ~plan.confirm_tried)
        if due.size:
            lone = int(due[-1])
            plan.confirm_tried[lone] |= commit
            return self._beside(state, coverage.sites[lone], 0)
        for site in np.flatnonzero(coverage.refuted & (plan.disputes < self.dispute_presses)):
            # The classifier holds the false point, and its p can peak beyond it (away from the
            # press that refuted it): press where the map near it is highest.
            peak, value = self._peak_near(state, coverage.felt_at[site])
            if value >= 0.5:
                turn = int(plan.disputes[site]) + 1
                plan.disputes[site] += int(commit)
                return self._beside(state, peak, turn)
        return None

    def _peak_near(self, state: PlanningState, point: np.ndarray) -> tuple[np.ndarray, float]:
        """The candidate-grid point of highest p within the clear radius of ``point``, and p."""
        grid = state.candidates.grid
        mean, var = state.latent_on_candidates()
        gx, gy = np.meshgrid(grid.xs, grid.ys)
        reach = self.clear_radius_mm + state.candidates.step_mm
        near = np.hypot(gx - point[0], gy - point[1]) <= reach
        p = np.where(near, probit_average(mean, var), -1.0)
        iy, ix = np.unravel_index(int(np.argmax(p)), p.shape)
        return np.array([grid.xs[ix], grid.ys[iy]]), float(p[iy, ix])

    def _beside(self, state: PlanningState, point: np.ndarray, turn: int) -> tuple[float, float]:
        """``point``, or a nudge off it (a new direction each ``turn``) when already pressed."""
        angle = 0.5 * math.pi * turn
        for step in range(8):
            offset = 0.0 if step == 0 and turn == 0 else _NUDGE_MM * (1 + step // 4)
            a = angle + 0.5 * math.pi * step
            x = float(point[0] + offset * math.cos(a))
            y = float(point[1] + offset * math.sin(a))
            if not state.workspace.contains(x, y):
                continue
            if state.presses.shape[0] == 0:
                return x, y
            if np.min(np.hypot(*(state.presses - (x, y)).T)) > _SAME_PRESS_MM:
                return x, y
        return float(point[0]), float(point[1])

    def _scores(self, state: PlanningState, plan: _Plan, p: np.ndarray) -> np.ndarray:
        """Gain of every press option (0: not eligible)."""
        coverage = plan.tracker.coverage
        fresh = _unpressed(plan.options, state.presses)
        search = plan.reach.astype(float) @ _new_objects(coverage, p, _far_probability(state))
        score = np.where(plan.tiles & fresh, search, 0.0)
        if self.map_weight > 0:
            score += self.map_weight * _boundary_gain(plan.reach, coverage.frontier(), p) * fresh
        if self.per_second and state.presses.shape[0]:
            leg = np.hypot(*(plan.options - state.presses[-1]).T)
            score = score / self.time_model.press_time_s(leg)
        return score

    def _straddle(self, state: PlanningState, k: int) -> list[tuple[float, float]]:
        available = np.flatnonzero(state.candidates.available.ravel())
        if available.size == 0:
            raise DataError("no candidate points left to press")
        mean, var = state.latent_on_candidates()
        score = (1.96 * np.sqrt(var) - np.abs(mean)).ravel()[available]
        best = np.argsort(-score, kind="stable")[:k]
        return [state.candidates.point(int(available[i])) for i in best]

    def describe(self) -> dict[str, Any]:
        """A JSON-able description of the policy."""
        return {
            "name": self.name,
            "class": type(self).__name__,
            "clear_radius_mm": self.clear_radius_mm,
            "map_weight": self.map_weight,
            "confirm": self.confirm,
            "support_pitches": self.support_pitches,
            "dispute_presses": self.dispute_presses,
            "per_second": self.per_second,
        }


def _unpressed(options: np.ndarray, presses: np.ndarray) -> np.ndarray:
    """``(m,)`` options no press has gone to yet."""
    if presses.shape[0] == 0:
        return np.ones(options.shape[0], dtype=bool)
    d = np.hypot(
        options[:, None, 0] - presses[None, :, 0], options[:, None, 1] - presses[None, :, 1]
    )
    return d.min(axis=1) > _SAME_PRESS_MM


def _far_probability(state: PlanningState) -> float:
    """The classifier's probability far from every press (its prior q; 0.5 without one)."""
    mean = np.array([state.gp.prior_mean()])
    return float(probit_average(mean, np.array([state.gp.theta[1] ** 2]))[0])


def _new_objects(coverage: Coverage, p: np.ndarray, far: float) -> np.ndarray:
    """``(k,)`` P(an object of a group not found yet) at each open site.

    The classifier's p near a found group is that group's own pull, so a new group's chance is
    at most the far-field one; and it is reduced by the chance that a chain of objects joins
    the site to a found one (``c / p`` from `Coverage.joined`).
    """
    joined = coverage.joined(p)
    apart = 1.0 - np.divide(joined, p, out=np.ones_like(p), where=p > 0)
    return np.where(coverage.open, np.minimum(p, far) * np.clip(apart, 0.0, 1.0), 0.0)


def _boundary_gain(reach: np.ndarray, frontier: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Expected boundary sites each option resolves: all when none holds an object, else one each.

    With n boundary sites in reach and independent presence p_i: prod(1 - p_i) n + sum p_i.
    """
    inside = reach & frontier
    n = inside.sum(axis=1)
    q = np.clip(p, 0.0, 1.0 - 1e-12)
    empty = np.exp(inside.astype(float) @ np.log1p(-q))
    return np.where(n > 0, empty * n + inside.astype(float) @ p, 0.0)
