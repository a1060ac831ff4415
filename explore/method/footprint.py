"""The sensor's footprint: the chance a press feels a bead at a given offset from its axis.

`estimate_footprint` turns (offset, felt) pairs into a `Footprint` with Wilson intervals; the
footprint benchmark (simulated presses) and ``rig calibrate`` (presses around one bead) share it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import binomtest

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.rig import SensorFootprint

__all__ = ["Footprint", "estimate_footprint", "wilson_interval"]


@dataclass(frozen=True)
class Footprint:
    """P(felt | a bead at offset d from the press axis), measured at a set of offsets.

    Between measured offsets the probability is interpolated linearly; outside them it is the
    nearest measured value (beyond the last offset: the far-field rate, about the false-positive
    rate when the offsets reach far enough).

    Attributes:
        offsets_mm: Measured offsets, increasing, mm.
        p_felt: Fraction of presses at each offset that felt the bead.
        press_depth_mm: Press depth the presses were made at, mm.
        presses: Presses at each offset (empty when unknown).
        felt: Of these, how many felt the bead.
        lower: Lower end of each offset's confidence interval (Wilson), empty when unknown.
        upper: Upper end of each offset's confidence interval.
        confidence: Level of the intervals (0.95).
    """

    offsets_mm: tuple[float, ...]
    p_felt: tuple[float, ...]
    press_depth_mm: float
    presses: tuple[int, ...] = ()
    felt: tuple[int, ...] = ()
    lower: tuple[float, ...] = ()
    upper: tuple[float, ...] = ()
    confidence: float = 0.95

    def __post_init__(self) -> None:
        offsets = np.asarray(self.offsets_mm, dtype=float)
        p = np.asarray(self.p_felt, dtype=float)
        if offsets.ndim != 1 or offsets.size == 0 or offsets.shape != p.shape:
            raise ConfigurationError(
                "a footprint needs as many probabilities as offsets, at least one of each"
            )
        if not (np.all(np.isfinite(offsets)) and np.all(offsets >= 0)):
            raise ConfigurationError("footprint offsets must be finite and non-negative mm")
        if np.any(np.diff(offsets) <= 0):
            raise ConfigurationError("footprint offsets must increase")
        if not np.all((p >= 0) & (p <= 1)):
            raise ConfigurationError("footprint probabilities must lie in [0, 1]")
        for name in ("presses", "felt", "lower", "upper"):
            value = getattr(self, name)
            if value and len(value) != offsets.size:
                raise ConfigurationError(f"footprint {name} must have one value per offset")
        if not (math.isfinite(self.press_depth_mm) and self.press_depth_mm > 0):
            raise ConfigurationError(f"press_depth_mm must be positive, got {self.press_depth_mm}")

    @classmethod
    def from_counts(
        cls,
        offsets_mm: Sequence[float],
        felt: Sequence[int],
        presses: Sequence[int],
        press_depth_mm: float,
        confidence: float = 0.95,
    ) -> Footprint:
        """The footprint of ``felt[i]`` of ``presses[i]`` presses felt at ``offsets_mm[i]``.

        Raises:
            ConfigurationError: Mismatched lengths, an offset without presses, or more felt
                than pressed.
        """
        if not (len(offsets_mm) == len(felt) == len(presses)):
            raise ConfigurationError("a footprint needs one felt and one press count per offset")
        if any(n < 1 or not 0 <= k <= n for k, n in zip(felt, presses, strict=True)):
            raise ConfigurationError("every offset needs presses, and at most as many felt")
        intervals = [wilson_interval(k, n, confidence) for k, n in zip(felt, presses, strict=True)]
        return cls(
            tuple(float(d) for d in offsets_mm),
            tuple(k / n for k, n in zip(felt, presses, strict=True)),
            float(press_depth_mm),
            tuple(int(n) for n in presses),
            tuple(int(k) for k in felt),
            tuple(lo for lo, _ in intervals),
            tuple(hi for _, hi in intervals),
            confidence,
        )

    @classmethod
    def of_sensor(cls, curve: SensorFootprint, confidence: float = 0.95) -> Footprint:
        """The footprint of the detection curve a rig reports (`Rig.footprint`)."""
        return cls.from_counts(
            curve.offsets_mm, curve.felt, curve.presses, curve.press_depth_mm, confidence
        )

    def probability(self, d_mm: float | np.ndarray) -> float | np.ndarray:
        """P(felt) of a bead ``d_mm`` off the press axis (linear between measured offsets).

        0 beyond the last measured offset: a press is not taken to look where nobody measured
        it (the curve's last value, a few felt in thousands, would otherwise reach every hole).
        """
        value = np.interp(np.abs(d_mm), self.offsets_mm, self.p_felt, right=0.0)
        return float(value) if np.ndim(value) == 0 else value

    def clear_radius_mm(self, miss: float = 0.05, conservative: bool = False) -> float:
        """The radius inside which a bead is felt with probability at least ``1 - miss``.

        A press that felt nothing then rules out a bead within this radius of its axis (at a
        miss rate of ``miss`` per bead). The radius is where the interpolated curve first drops
        below ``1 - miss``; 0 when it is below already at offset 0, and the last measured offset
        (a lower bound) when it never drops below.

        Args:
            miss: Accepted chance of missing a bead inside the radius (0.05: 95 % detection).
            conservative: Use the lower end of each offset's interval, not the point estimate.

        Raises:
            ConfigurationError: ``miss`` is not in (0, 1), or ``conservative`` without intervals.
        """
        if not 0 < miss < 1:
            raise ConfigurationError(f"miss must lie strictly between 0 and 1, got {miss!r}")
        if conservative and not self.lower:
            raise ConfigurationError("this footprint has no intervals (conservative radius)")
        curve = self.lower if conservative else self.p_felt
        return self._first_crossing(np.asarray(curve, dtype=float), 1.0 - miss)

    def radius_at(self, p: float) -> float:
        """The offset where the curve first drops below ``p`` (0.5: the half-detection radius).

        The last measured offset (a lower bound) when the curve never drops below ``p``.
        """
        if not 0 < p < 1:
            raise ConfigurationError(f"p must lie strictly between 0 and 1, got {p!r}")
        return self._first_crossing(np.asarray(self.p_felt, dtype=float), p)

    def _first_crossing(self, curve: np.ndarray, level: float) -> float:
        offsets = np.asarray(self.offsets_mm, dtype=float)
        below = np.flatnonzero(curve < level)
        if below.size == 0:
            return float(offsets[-1])
        k = int(below[0])
        if k == 0:
            return 0.0  # below already at the first offset: nothing is known to be clear
        d0, d1, p0, p1 = offsets[k - 1], offsets[k], curve[k - 1], curve[k]
        return float(d0 + (p0 - level) / (p0 - p1) * (d1 - d0))

    def to_json(self) -> dict[str, Any]:
        """A JSON-able form."""
        return {
            "offsets_mm": list(self.offsets_mm),
            "p_felt": list(self.p_felt),
            "press_depth_mm": self.press_depth_mm,
            "presses": list(self.presses),
            "felt": list(self.felt),
            "lower": list(self.lower),
            "upper": list(self.upper),
            "confidence": self.confidence,
        }

    @classmethod
    def from_json(cls, value: Mapping[str, Any]) -> Footprint:
        """Rebuild a footprint written by `to_json`.

        Raises:
            DataError: The JSON is not a footprint.
        """
        try:
            return cls(
                tuple(float(v) for v in value["offsets_mm"]),
                tuple(float(v) for v in value["p_felt"]),
                float(value["press_depth_mm"]),
                tuple(int(v) for v in value.get("presses", ())),
                tuple(int(v) for v in value.get("felt", ())),
                tuple(float(v) for v in value.get("lower", ())),
                tuple(float(v) for v in value.get("upper", ())),
                float(value.get("confidence", 0.95)),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise DataError(f"not a footprint ({error})") from None


# Kept: every episode builds its footprint from the same counts, and scipy's binomtest takes 1.5
# ms an interval (a 21-offset curve, twice an episode, was a third of an env reset).
@functools.lru_cache(maxsize=4096)
def wilson_interval(felt: int, presses: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``felt / presses``."""
    interval = binomtest(int(felt), int(presses)).proportion_ci(confidence, method="wilson")
    return float(interval.low), float(interval.high)


def estimate_footprint(
    offsets_mm: Sequence[float] | np.ndarray,
    felt: Sequence[bool] | np.ndarray,
    *,
    press_depth_mm: float,
    step_mm: float = 0.5,
    confidence: float = 0.95,
) -> Footprint:
    """The footprint of presses at known offsets from a bead, felt or not.

    Each offset is rounded to the nearest multiple of ``step_mm`` (the benchmark presses on that
    grid exactly; a rig's presses fall between), and each bin's fraction felt gets a Wilson
    interval. Bins no press fell in are left out.

    Args:
        offsets_mm: Distance from each press's axis to the bead, mm.
        felt: Whether each press felt the bead.
        press_depth_mm: Press depth of the presses, mm.
        step_mm: Bin width, mm.
        confidence: Level of the intervals.

    Raises:
        ConfigurationError: Empty or mismatched inputs, a negative or non-finite offset, or a
            step that is not positive.
    """
    d = np.asarray(offsets_mm, dtype=float).ravel()
    hit = np.asarray(felt, dtype=bool).ravel()
    if d.size == 0 or d.shape != hit.shape:
        raise ConfigurationError("a footprint needs one felt flag per offset, at least one")
    if not (np.all(np.isfinite(d)) and np.all(d >= 0)):
        raise ConfigurationError("offsets must be finite and non-negative mm")
    if not (math.isfinite(step_mm) and step_mm > 0):
        raise ConfigurationError(f"step_mm must be positive, got {step_mm!r}")
    if not 0 < confidence < 1:
        raise ConfigurationError(f"confidence must lie strictly between 0 and 1, got {confidence}")
    bins = np.rint(d / step_mm).astype(int)
    keys = np.unique(bins)
    presses = [int(np.count_nonzero(bins == k)) for k in keys]
    counts = [int(np.count_nonzero(hit[bins == k])) for k in keys]
    offsets = [float(k * step_mm) for k in keys]
    return Footprint.from_counts(offsets, counts, presses, press_depth_mm, confidence)
