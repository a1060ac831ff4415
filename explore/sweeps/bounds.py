"""What no policy can beat, and how long each took: the coverage bound and presses-until counts.

A press rules out only the holes its footprint reaches, so k presses find a lone bead among N holes
with probability at most k m / N; the benchmark's tables set each policy's counts beside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_array
from scipy.spatial import cKDTree

from palpate.explore.method.footprint import Footprint
from palpate.explore.method.soft_coverage import felt_at, felt_probability
from palpate.explore.sweeps.summaries import EpisodeSummary

__all__ = [
    "FamilyReach",
    "all_felt_chance",
    "coverage_bound",
    "family_of",
    "first_reaching",
    "greedy_design",
    "hole_shares",
    "holes_per_press",
    "holes_within",
    "presses_to",
    "reach",
]

# Offsets of a press from the hole lattice tried per axis over half a cell (symmetry does the rest).
_SAMPLES = 86


def _lattice_offsets(pitch_mm: float, extent_mm: float) -> np.ndarray:
    """``(k, 2)`` holes of an infinite square lattice out to ``extent_mm`` from the origin."""
    n = math.ceil(extent_mm / pitch_mm) + 1
    ticks = np.arange(-n, n + 1) * pitch_mm
    return np.stack(np.meshgrid(ticks, ticks), axis=-1).reshape(-1, 2)


def _press_points(pitch_mm: float) -> np.ndarray:
    """Press positions over the half cell [0, pitch/2]^2, its corners and midpoints included."""
    ticks = np.linspace(0.0, pitch_mm / 2, _SAMPLES)
    return np.stack(np.meshgrid(ticks, ticks), axis=-1).reshape(-1, 2)


def holes_within(radius_mm: float, pitch_mm: float = 8.5) -> int:
    """Most holes of a square lattice a disc of ``radius_mm`` can hold, wherever it is placed.

    1 below half a pitch, 2 up to half a diagonal (6.01 mm at 8.5 mm), then 4, ...
    """
    holes = _lattice_offsets(pitch_mm, radius_mm + pitch_mm)
    points = _press_points(pitch_mm)
    distance = np.hypot(*(points[:, None, :] - holes[None, :, :]).transpose(2, 0, 1))
    return int(np.max(np.sum(distance <= radius_mm + 1e-9, axis=1)))


def holes_per_press(footprint: Footprint, pitch_mm: float = 8.5) -> float:
    """Most holes one press can probe, each weighted by the chance it feels a bead there.

    max over press positions x of sum over holes h of P(felt | |x - h|): by the union bound a
    press finds a bead placed uniformly among N holes with probability at most this over N.
    Holes beyond the footprint's last measured offset count 0 (the curve has reached about the
    false-positive rate there, which finds nothing).
    """
    extent = float(footprint.offsets_mm[-1]) + pitch_mm
    holes = _lattice_offsets(pitch_mm, extent)
    points = _press_points(pitch_mm)
    distance = np.hypot(*(points[:, None, :] - holes[None, :, :]).transpose(2, 0, 1))
    felt = np.where(distance <= footprint.offsets_mm[-1], footprint.probability(distance), 0.0)
    return float(np.max(np.sum(felt, axis=1)))


def coverage_bound(presses: int, holes: int, per_press: float) -> float:
    """The largest chance ``presses`` presses find one bead among ``holes`` equally likely holes.

    ``presses * per_press / holes``, at most 1 (``per_press`` from `holes_per_press`, or
    `holes_within` of the clear radius for the share of holes k presses can rule out).
    """
    if holes <= 0:
        return math.nan
    return min(1.0, presses * per_press / holes)


def hole_shares(footprint: Footprint, presses: np.ndarray, holes: np.ndarray) -> np.ndarray:
    """``(k, N)``: after each of k presses, P(one of them so far felt an object at each hole).

    ``1 - prod (1 - P(felt | d))`` over the presses, from the measured footprint (capped below 1,
    as `soft_coverage` caps it): what the presses looked at, whatever they felt.

    Args:
        footprint: The sensor's measured P(felt | d).
        presses: ``(k, 2)`` press positions in the order pressed, mm.
        holes: ``(N, 2)`` hole centres, mm.
    """
    felt = felt_probability(footprint, presses, holes)
    return 1.0 - np.cumprod(1.0 - felt, axis=0)


def all_felt_chance(shares: np.ndarray, beads: int) -> np.ndarray:
    """``(k,)``: P(``beads`` objects at distinct holes drawn uniformly were all felt), per row.

    The mean over every set of ``beads`` holes of the product of their shares: the elementary
    symmetric polynomial of the row's shares over ``C(N, beads)``. It is what a search order
    is worth on lone beads whose holes it cannot know, free of where one plate's beads happen
    to lie.

    Args:
        shares: ``(k, N)`` per-hole shares after each press (`hole_shares`).
        beads: How many beads the plate holds.
    """
    shares = np.atleast_2d(np.asarray(shares, dtype=float))
    if beads <= 0:
        return np.ones(shares.shape[0])
    sums = np.zeros((shares.shape[0], beads + 1))
    sums[:, 0] = 1.0
    for column in shares.T:
        # The right side is taken before the update, so each hole enters a product once.
        sums[:, 1:] += column[:, None] * sums[:, :-1]
    return sums[:, beads] / math.comb(shares.shape[1], beads)


def greedy_design(
    footprint: Footprint, candidates: np.ndarray, holes: np.ndarray, presses: int
) -> np.ndarray:
    """``(presses, 2)``: each press where it looks at the most of what is still unlooked-at.

    The greedy order of a search that feels nothing: press ``j`` maximizes the sum over holes of
    ``P(felt | d) x P(missed so far)``. A design to set the policies beside, not a bound: the
    coverage it reaches is submodular, so greedy is near the best design, not at it.

    Args:
        footprint: The sensor's measured P(felt | d).
        candidates: ``(C, 2)`` where a press may go, mm.
        holes: ``(N, 2)`` hole centres, mm.
        presses: How many presses.
    """
    reach = float(footprint.offsets_mm[-1])
    near = cKDTree(holes).query_ball_point(candidates, reach)
    rows = np.repeat(np.arange(len(candidates)), [len(n) for n in near])
    columns = np.concatenate([np.asarray(n, dtype=int) for n in near])
    felt = felt_at(footprint, np.hypot(*(candidates[rows] - holes[columns]).T))
    matrix = csr_array((felt, (rows, columns)), shape=(len(candidates), len(holes)))
    miss, chosen = np.ones(len(holes)), []
    for _ in range(presses):
        best = int(np.argmax(matrix @ miss))
        chosen.append(best)
        row = matrix[[best]].toarray()[0]
        miss *= 1.0 - row
    return candidates[chosen]


def first_reaching(values: np.ndarray, level: float = 0.5) -> int | None:
    """The first press count (1-based) at which ``values`` reaches ``level``; None if never."""
    hits = np.flatnonzero(np.asarray(values, dtype=float) >= level)
    return int(hits[0]) + 1 if hits.size else None


def presses_to(summary: EpisodeSummary, metric: str, level: float) -> int | None:
    """The first press count at which ``metric`` reaches ``level`` (None: not within the episode).

    Episodes on plates without a bead group have none either.
    """
    if summary.groups == 0:
        return None
    return first_reaching(np.asarray(summary.series.get(metric, []), dtype=float), level - 1e-12)


def family_of(configuration: str) -> str:
    """A configuration's family from its name (``rings-1`` -> ``rings``; a bundled one's stem)."""
    family, dash, index = configuration.rpartition("-")
    return family if dash and index.isdigit() else "bundled"


@dataclass(frozen=True)
class FamilyReach:
    """How soon a policy got somewhere on a family's plates.

    Attributes:
        episodes: Episodes on plates with a bead group.
        reached: Of these, the ones that got there within their budget.
        median_presses: Median presses of those that got there (NaN if none did).
    """

    episodes: int
    reached: int
    median_presses: float

    def cell(self) -> str:
        """``median (reached/episodes)`` (an even count's median may end in .5), or ``- (0/n)``."""
        median = "-" if math.isnan(self.median_presses) else f"{self.median_presses:g}"
        return f"{median} ({self.reached}/{self.episodes})"


def reach(
    summaries: Sequence[EpisodeSummary], until: Callable[[EpisodeSummary], int | None]
) -> FamilyReach:
    """`FamilyReach` of ``summaries`` (those without a group are left out) under ``until``."""
    counted = [until(s) for s in summaries if s.groups]
    got = [c for c in counted if c is not None]
    median = float(np.median(got)) if got else math.nan
    return FamilyReach(len(counted), len(got), median)
