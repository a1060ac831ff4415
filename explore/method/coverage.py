"""Coverage bookkeeping: which object sites (the plate's holes) each press has ruled out or felt.

A press that felt nothing clears the sites within the sensor's clear radius; a press that felt
something marks the site nearest each felt point. `CoverageTracker` keeps this in step with an
episode's presses and the classifier's training points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.rig import ObjectRegion

__all__ = ["Coverage", "CoverageTracker", "PressOutcome", "attribute_rows", "greedy_cover"]

# The measured footprint is "about 6 mm"; a press midway between four holes of the 8.5 mm plate
# sits 6.01 mm from each, and the raster that a user presses relies on feeling them, so distances
# are compared with this slack rather than exactly.
_SLACK_MM = 0.05
# Sites closer than this (in pitches) are neighbours: the 4 next to a hole of a square lattice.
# Beads diagonally apart are two groups in the metrics (their closed footprints do not touch).
_NEIGHBOUR_PITCHES = 1.01


@dataclass(frozen=True)
class PressOutcome:
    """What one press told the coverage.

    Attributes:
        xy: Where the press went, mm.
        felt: ``(k, 2)`` the felt points it gave (cluster centroids), mm; empty: felt nothing.
    """

    xy: tuple[float, float]
    felt: np.ndarray

    @property
    def felt_anything(self) -> bool:
        """Whether the press felt an object."""
        return self.felt.shape[0] > 0


def attribute_rows(
    presses: np.ndarray, X: np.ndarray, y: np.ndarray, tolerance_mm: float = 1e-6
) -> list[PressOutcome]:
    """Split the training points that ``presses`` gave into one outcome per press.

    Perception gives each press either one label-0 point at the press itself (felt nothing) or
    label-1 points at what it felt. A label-0 point belongs to the press it sits on; a label-1
    point to the nearest press that did not feel nothing.

    Args:
        presses: ``(n, 2)`` the presses in order, mm.
        X: ``(m, 2)`` the training points they gave, mm.
        y: ``(m,)`` their labels.
        tolerance_mm: How far a label-0 point may sit from its press.

    Raises:
        DataError: A label-0 point is on no press, or label-1 points but every press felt nothing.
    """
    presses = np.asarray(presses, dtype=float).reshape(-1, 2)
    X, y = np.asarray(X, dtype=float).reshape(-1, 2), np.asarray(y).reshape(-1)
    nothing = np.zeros(presses.shape[0], dtype=bool)
    for point in X[y == 0]:
        d = np.hypot(*(presses - point).T)
        hits = np.flatnonzero((d <= tolerance_mm) & ~nothing)
        if hits.size == 0:
            raise DataError(f"a felt-nothing point at {tuple(point)} lies on no new press")
        nothing[hits[0]] = True
    felt: list[list[np.ndarray]] = [[] for _ in range(presses.shape[0])]
    open_presses = np.flatnonzero(~nothing)
    for point in X[y == 1]:
        if open_presses.size == 0:
            raise DataError("felt points but every new press felt nothing")
        d = np.hypot(*(presses[open_presses] - point).T)
        felt[int(open_presses[np.argmin(d)])].append(point)
    return [
        PressOutcome((float(p[0]), float(p[1])), np.array(f).reshape(-1, 2))
        for p, f in zip(presses, felt, strict=True)
    ]


def greedy_cover(covers: np.ndarray) -> np.ndarray:
    """Options that cover every coverable site, chosen greedily (most new sites, lowest index).

    Args:
        covers: ``(options, sites)`` bool, which sites each option's press would clear.

    Returns:
        Indices of the chosen options, in the order chosen.
    """
    left = covers.any(axis=0)
    chosen: list[int] = []
    while left.any():
        gain = (covers & left).sum(axis=1)
        best = int(np.argmax(gain))
        chosen.append(best)
        left &= ~covers[best]
    return np.array(chosen, dtype=np.intp)


@dataclass
class Coverage:
    """Per site: cleared by a press that felt nothing, or felt (and by how many presses).

    Attributes:
        sites: ``(k, 2)`` where objects can be centred, mm (the hole centres).
        clear_radius_mm: The radius within which a press would have felt an object (the
            sensor's measured footprint); a press that felt nothing clears the sites within it.
        cleared: ``(k,)`` a press that felt nothing was within the clear radius.
        felt: ``(k,)`` how many presses felt an object at the site (nearest site to a felt point).
        refuted: ``(k,)`` felt once, then a press on it felt nothing (a false detection).
        felt_at: ``(k, 2)`` the last point felt at each site, mm (NaN where none was).
    """

    sites: np.ndarray
    clear_radius_mm: float = 6.0
    cleared: np.ndarray = field(init=False)
    felt: np.ndarray = field(init=False)
    refuted: np.ndarray = field(init=False)
    felt_at: np.ndarray = field(init=False, repr=False)
    pitch_mm: float = field(init=False)
    neighbours: np.ndarray = field(init=False, repr=False)
    _distances: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        sites = np.array(self.sites, dtype=float).reshape(-1, 2)
        if sites.shape[0] < 2 or not np.all(np.isfinite(sites)):
            raise ConfigurationError("coverage needs at least two finite sites (x, y mm)")
        if not (math.isfinite(self.clear_radius_mm) and self.clear_radius_mm > 0):
            raise ConfigurationError(
                f"clear radius must be positive mm, got {self.clear_radius_mm}"
            )
        self.sites = sites
        k = sites.shape[0]
        self.cleared = np.zeros(k, dtype=bool)
        self.felt = np.zeros(k, dtype=np.int64)
        self.refuted = np.zeros(k, dtype=bool)
        self.felt_at = np.full((k, 2), np.nan)
        d = np.hypot(*(sites[:, None, :] - sites[None, :, :]).transpose(2, 0, 1))
        self._distances = d.copy()
        np.fill_diagonal(d, np.inf)
        self.pitch_mm = float(np.median(d.min(axis=1)))
        self.neighbours = d <= self.pitch_mm * _NEIGHBOUR_PITCHES

    @classmethod
    def of_region(cls, region: ObjectRegion, clear_radius_mm: float = 6.0) -> Coverage:
        """Coverage of a rig's object region (its sites)."""
        return cls(np.asarray(region.sites), clear_radius_mm)

    def reach(self, points: np.ndarray, radius_mm: float | None = None) -> np.ndarray:
        """``(m, k)`` bool: the sites within ``radius_mm`` (default: clear radius) of each point."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        radius = self.clear_radius_mm if radius_mm is None else radius_mm
        d = np.hypot(
            points[:, None, 0] - self.sites[None, :, 0], points[:, None, 1] - self.sites[None, :, 1]
        )
        return d <= radius + _SLACK_MM

    def nearest(self, points: np.ndarray) -> np.ndarray:
        """Index of the nearest site to each point, ``(m,)``."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        d = np.hypot(
            points[:, None, 0] - self.sites[None, :, 0], points[:, None, 1] - self.sites[None, :, 1]
        )
        return np.argmin(d, axis=1)

    def absorb(self, outcome: PressOutcome) -> None:
        """Add one press: clear its footprint, or mark what it felt."""
        press = np.array([outcome.xy])
        if not outcome.felt_anything:
            self.cleared |= self.reach(press)[0]
            # A once-felt site right under a press that felt nothing was a false detection; a
            # site at the footprint's edge may just have been missed, so only close ones count.
            close = self.reach(press, 0.5 * self.clear_radius_mm)[0]
            false = close & (self.felt == 1)
            self.felt[false] = 0
            self.refuted |= false
            return
        for site, point in zip(self.nearest(outcome.felt), outcome.felt, strict=True):
            self.felt[site] += 1
            self.refuted[site] = False
            self.felt_at[site] = point

    @property
    def found(self) -> np.ndarray:
        """``(k,)`` sites currently believed to hold an object."""
        return self.felt > 0

    @property
    def open(self) -> np.ndarray:
        """``(k,)`` sites neither cleared nor felt."""
        return ~self.cleared & ~self.found

    def near_found(self) -> np.ndarray:
        """``(k,)`` sites next to a found one (a new object there would join a known group)."""
        if not self.found.any():
            return self.found.copy()
        return np.asarray(self.neighbours[:, self.found].any(axis=1))

    def frontier(self) -> np.ndarray:
        """``(k,)`` open sites next to a found one: a found group's unresolved boundary."""
        return self.open & self.near_found()

    def joined(self, presence: np.ndarray, sweeps: int = 64) -> np.ndarray:
        """``(k,)`` how likely each site holds an object joined to a found one, by a chain.

        The best chain of neighbouring sites from a found one, each link holding an object
        with its ``presence`` probability (cleared sites break chains): ``c = 1`` on found
        sites, else ``c_h = p_h max_n c_n`` over the neighbours n, solved by sweeping to the
        fixed point. ``p_h - c_h`` then bounds the chance of a new group's object at h.

        Args:
            presence: ``(k,)`` P(object at the site), e.g. the classifier's probability.
            sweeps: Most relaxation sweeps (a chain longer than this counts as broken).
        """
        p = np.where(self.cleared & ~self.found, 0.0, np.clip(presence, 0.0, 1.0))
        c = self.found.astype(float)
        if not self.found.any():
            return c
        for _ in range(sweeps):
            best = np.where(self.neighbours, c[None, :], 0.0).max(axis=1)
            new = np.where(self.found, 1.0, p * best)
            if np.array_equal(new, c):
                break
            c = new
        return c

    def lone(self, support_mm: float | None = None) -> np.ndarray:
        """``(k,)`` found sites felt by one press only, with no other found site to support them.

        Args:
            support_mm: Another found site within this supports a detection; None: only a
                found neighbour does.
        """
        if support_mm is None:
            near = self.neighbours
        else:
            d = self._distances
            near = (d <= support_mm + _SLACK_MM) & (d > 0)
        return (self.felt == 1) & ~near[:, self.found].any(axis=1)


@dataclass
class CoverageTracker:
    """A `Coverage` kept in step with an episode: new presses and the training points they gave.

    Attributes:
        coverage: The bookkeeping.
        presses_seen: Presses absorbed so far.
        rows_seen: Training points absorbed so far.
        outcomes: Every press's outcome, in order.
    """

    coverage: Coverage
    presses_seen: int = 0
    rows_seen: int = 0
    outcomes: list[PressOutcome] = field(default_factory=list)

    def sync(self, presses: np.ndarray, X: np.ndarray, y: np.ndarray) -> list[PressOutcome]:
        """Absorb the presses and training points not seen yet; return their outcomes.

        Raises:
            DataError: Fewer presses or points than already absorbed (another episode's state).
        """
        presses = np.asarray(presses, dtype=float).reshape(-1, 2)
        if presses.shape[0] < self.presses_seen or len(y) < self.rows_seen:
            raise DataError("the episode has fewer presses than the coverage saw; reset it")
        new = attribute_rows(presses[self.presses_seen :], X[self.rows_seen :], y[self.rows_seen :])
        for outcome in new:
            self.coverage.absorb(outcome)
        self.outcomes.extend(new)
        self.presses_seen, self.rows_seen = presses.shape[0], len(y)
        return new
