"""Probabilistic clearing: what presses that felt nothing leave of each site's chance of an object.

`SoftCoverage` keeps, per site, the probability that every press that felt nothing missed an object
there, from the sensor's measured footprint P(felt | offset d), instead of a hard clear radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.coverage import Coverage, PressOutcome
from palpate.explore.method.footprint import Footprint

__all__ = [
    "SoftCoverage",
    "felt_at",
    "felt_probability",
    "miss_probability",
    "posterior_presence",
]

# No press rules an object out for certain: the measured curve's 96 of 96 at the axis is a sample.
_MOST_FELT = 0.99


def felt_probability(footprint: Footprint, points: np.ndarray, sites: np.ndarray) -> np.ndarray:
    """``(m, k)`` P(a press at each point feels an object at each site), capped below 1.

    Args:
        footprint: The sensor's measured P(felt | d).
        points: ``(m, 2)`` press positions, mm.
        sites: ``(k, 2)`` where an object may be, mm.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    sites = np.asarray(sites, dtype=float).reshape(-1, 2)
    d = np.hypot(points[:, None, 0] - sites[None, :, 0], points[:, None, 1] - sites[None, :, 1])
    return felt_at(footprint, d)


def felt_at(footprint: Footprint, distance_mm: np.ndarray) -> np.ndarray:
    """P(a press feels an object ``distance_mm`` away), capped below 1, in its shape."""
    return np.minimum(np.asarray(footprint.probability(distance_mm), dtype=float), _MOST_FELT)


def miss_probability(footprint: Footprint, points: np.ndarray, sites: np.ndarray) -> np.ndarray:
    """``(k,)`` P(presses at all the points miss an object at each site); 1 before any press.

    What the presses left unlooked-at, whatever they felt: the product of ``1 - P(felt | d)``.
    """
    return np.prod(1.0 - felt_probability(footprint, points, sites), axis=0)


def posterior_presence(prior: np.ndarray, miss: np.ndarray) -> np.ndarray:
    """P(object | every press that felt nothing missed it): ``q m / (q m + 1 - q)``.

    Args:
        prior: ``(k,)`` P(object) before those presses.
        miss: ``(k,)`` P(all of them miss an object there), the product of ``1 - P(felt | d)``.
    """
    q = np.clip(prior, 0.0, 1.0)
    num = q * miss
    den = num + 1.0 - q
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


@dataclass
class SoftCoverage(Coverage):
    """`Coverage` whose felt-nothing presses clear by the measured footprint, not a hard radius.

    A press that felt nothing multiplies each site's ``miss`` by ``1 - P(felt | d)`` (d: the
    site's offset from the press, P capped below 1); a site counts as cleared once its ``miss``
    is at most ``residual``. ``clear_radius_mm`` keeps the geometry's reach (press options,
    tiles, a refuted detection's nearness) only.

    Attributes:
        footprint: The sensor's measured P(felt | d) at the rig's press depth.
        residual: A site whose chance that every press missed an object there is at most this
            counts as ruled out (0.05: one object in twenty missed).
        miss: ``(k,)`` P(every press that felt nothing missed an object at the site).
    """

    footprint: Footprint | None = None
    residual: float = 0.05
    miss: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.footprint is None:
            raise ConfigurationError("soft coverage needs the sensor's measured footprint")
        if not (math.isfinite(self.residual) and 0 < self.residual < 1):
            raise ConfigurationError(f"residual must lie in (0, 1), got {self.residual}")
        self.miss = np.ones(self.sites.shape[0])

    def felt_probability(self, points: np.ndarray) -> np.ndarray:
        """``(m, k)`` P(a press at each point feels an object at each site)."""
        assert self.footprint is not None  # checked in __post_init__
        return felt_probability(self.footprint, points, self.sites)

    def absorb(self, outcome: PressOutcome) -> None:
        """Add one press: lower the miss chances of its footprint, or mark what it felt."""
        if outcome.felt_anything:
            super().absorb(outcome)
            return
        self.miss *= 1.0 - self.felt_probability(np.array([outcome.xy]))[0]
        self.cleared |= self.miss <= self.residual
        close = self.reach(np.array([outcome.xy]), 0.5 * self.clear_radius_mm)[0]
        false = close & (self.felt == 1)
        self.felt[false] = 0
        self.refuted |= false
