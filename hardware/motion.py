"""Straight moves with trapezoidal speed profiles, as the GRBL emulator's steppers execute them.

Each move starts and ends at rest (no junction blending); a feed hold decelerates the running
move at its acceleration and keeps the rest of it for the resume. Units: mm, mm/s, mm/s^2, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Move", "Profile", "axis_limited"]


def axis_limited(direction: np.ndarray, per_axis: np.ndarray) -> float:
    """Return the largest rate along ``direction`` that keeps every axis within ``per_axis``.

    This is GRBL's ``limit_value_by_axis_maximum``: the limit on each axis divided by that axis's
    share of the unit direction, minimised over the moving axes.
    """
    shares = np.abs(np.asarray(direction, dtype=float))
    moving = shares > 1e-12
    if not np.any(moving):
        return float(np.min(per_axis))
    return float(np.min(np.asarray(per_axis, dtype=float)[moving] / shares[moving]))


@dataclass(frozen=True)
class Profile:
    """Distance travelled against time along one move.

    Attributes:
        length: Distance to cover, mm.
        v0: Speed at the start, mm/s.
        v_max: Cruise speed, mm/s.
        accel: Acceleration and deceleration, mm/s^2.
        stop_only: Decelerate from ``v0`` to rest (a feed hold) instead of a full trapezoid.
    """

    length: float
    v0: float
    v_max: float
    accel: float
    stop_only: bool = False

    @property
    def final_distance(self) -> float:
        """Distance covered when the profile ends, mm (a hold may stop short of ``length``)."""
        if self.stop_only and self.accel > 0:
            return min(self.length, self.v0**2 / (2 * self.accel))
        return max(self.length, 0.0)

    @property
    def duration(self) -> float:
        """Time the profile takes, s."""
        if self.length <= 0:
            return 0.0
        if self.stop_only:
            return self._stop_time()
        t_acc, t_cruise, v_peak = self._trapezoid()
        return 2 * t_acc + t_cruise if v_peak > 0 else 0.0

    def distance(self, t: float) -> float:
        """Distance covered after ``t`` seconds, mm (clipped to ``length``)."""
        if t <= 0 or self.length <= 0:
            return 0.0
        if t >= self.duration:
            return self.final_distance
        if self.stop_only:
            return min(self.final_distance, self.v0 * t - 0.5 * self.accel * t * t)
        t_acc, t_cruise, v_peak = self._trapezoid()
        if t < t_acc:
            return 0.5 * self.accel * t * t
        s_acc = 0.5 * self.accel * t_acc * t_acc
        if t < t_acc + t_cruise:
            return s_acc + v_peak * (t - t_acc)
        t_dec = t - t_acc - t_cruise
        s_dec = v_peak * t_dec - 0.5 * self.accel * t_dec**2
        return min(self.length, s_acc + v_peak * t_cruise + s_dec)

    def speed(self, t: float) -> float:
        """Speed after ``t`` seconds, mm/s."""
        if t <= 0 and not self.stop_only:
            return 0.0
        if t >= self.duration:
            return 0.0
        if self.stop_only:
            return max(0.0, self.v0 - self.accel * t)
        t_acc, t_cruise, v_peak = self._trapezoid()
        if t < t_acc:
            return self.accel * t
        if t < t_acc + t_cruise:
            return v_peak
        return max(0.0, v_peak - self.accel * (t - t_acc - t_cruise))

    def _stop_time(self) -> float:
        if self.v0 <= 0:
            return 0.0
        stop_distance = self.v0**2 / (2 * self.accel)
        if stop_distance <= self.length:
            return self.v0 / self.accel
        # The move ends before the axes come to rest: time to cover `length` while slowing down.
        disc = self.v0**2 - 2 * self.accel * self.length
        return (self.v0 - math.sqrt(max(disc, 0.0))) / self.accel

    def _trapezoid(self) -> tuple[float, float, float]:
        """Return (acceleration time, cruise time, peak speed) of a rest-to-rest move."""
        v = self.v_max
        if v <= 0 or self.accel <= 0:
            return 0.0, 0.0, 0.0
        if v * v / self.accel >= self.length:
            v_peak = math.sqrt(self.length * self.accel)
            return v_peak / self.accel, 0.0, v_peak
        t_acc = v / self.accel
        return t_acc, (self.length - v * v / self.accel) / v, v


@dataclass
class Move:
    """One planned straight move in machine coordinates, mm.

    Attributes:
        start: Where the move starts, mm.
        target: Where it ends, mm.
        rate: Cruise speed, mm/s (already limited by the axes' maximum rates).
        accel: Acceleration along the move, mm/s^2 (limited by the axes' accelerations).
        line: The emulator's number of the line that planned the move (for fault injection).
        jog: Whether the move is a ``$J=`` jog.
    """

    start: np.ndarray
    target: np.ndarray
    rate: float
    accel: float
    line: int = 0
    jog: bool = False

    def __post_init__(self) -> None:
        self.start = np.asarray(self.start, dtype=float)
        self.target = np.asarray(self.target, dtype=float)

    @property
    def length(self) -> float:
        """Straight-line length, mm."""
        return float(np.linalg.norm(self.target - self.start))

    @property
    def direction(self) -> np.ndarray:
        """Unit vector from start to target (zeros for an empty move)."""
        length = self.length
        return (self.target - self.start) / length if length > 0 else np.zeros(3)

    def profile(self) -> Profile:
        """The rest-to-rest profile of the whole move."""
        return Profile(self.length, 0.0, self.rate, self.accel)

    def point(self, distance: float) -> np.ndarray:
        """The point ``distance`` mm along the move."""
        return self.start + self.direction * min(max(distance, 0.0), self.length)

    def remainder(self, distance: float) -> Move:
        """The rest of the move after ``distance`` mm, starting from rest."""
        start = self.point(distance)
        return Move(start, self.target.copy(), self.rate, self.accel, self.line, self.jog)
