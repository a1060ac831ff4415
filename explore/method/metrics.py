"""Map metrics on the workspace grid: the paper's (cross-entropy, variance, height MSE) and more.

Beside the paper's cross-entropy: IoU, average precision, Brier score, calibration, false-positive
area and the share of bead groups the map finds. A metric a plate cannot define (recall on an
empty plate) is NaN, never a perfect score.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np
from scipy import ndimage

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.rig import Grid, GroundTruth

__all__ = [
    "BeadGroups",
    "RigTimeModel",
    "average_precision",
    "base_rate_cross_entropy",
    "brier_score",
    "cross_entropy",
    "evaluate_maps",
    "expected_calibration_error",
    "false_positive_area_mm2",
    "height_mse",
    "iou",
    "reliability",
]

PROBABILITY_CLIP = 1e-12


def _check_pair(values: np.ndarray, mask: np.ndarray, what: str) -> None:
    if values.shape != mask.shape:
        raise DataError(f"{what} has shape {values.shape} but the mask has {mask.shape}")
    if values.size == 0:
        raise DataError(f"{what} is empty")


def cross_entropy(probability: np.ndarray, presence: np.ndarray) -> float:
    """Mean binary cross-entropy of ``probability`` against bool ``presence`` (nats).

    Probabilities are clipped to [1e-12, 1 - 1e-12] so that a confident mistake costs about 27.6.
    """
    _check_pair(probability, presence, "probability map")
    p = np.clip(probability, PROBABILITY_CLIP, 1.0 - PROBABILITY_CLIP)
    return float(-np.mean(np.where(presence, np.log(p), np.log1p(-p))))


def base_rate_cross_entropy(presence: np.ndarray) -> float:
    """Cross-entropy of the map that predicts the mask's base rate at every point (nats)."""
    rate = float(np.mean(presence))
    return cross_entropy(np.full(presence.shape, rate), presence)


def iou(probability: np.ndarray, presence: np.ndarray, threshold: float = 0.5) -> float:
    """Intersection over union of ``{probability > threshold}`` with ``presence``.

    Undefined (NaN) when ``presence`` is empty: on an empty plate a map that predicts nothing
    would otherwise score a perfect 1.0 (`false_positive_area_mm2` measures that case).
    """
    _check_pair(probability, presence, "probability map")
    if not presence.any():
        return math.nan
    predicted = probability > threshold
    union = np.count_nonzero(predicted | presence)
    return float(np.count_nonzero(predicted & presence) / union)


def average_precision(probability: np.ndarray, presence: np.ndarray) -> float:
    """Average precision of ``probability`` as a ranking of the cells of ``presence``.

    The area under the precision-recall curve as a step function, sum over thresholds of
    (R_k - R_k-1) P_k, equal to ``sklearn.metrics.average_precision_score``; a map that predicts
    nothing scores the base rate. NaN when ``presence`` is empty.
    """
    _check_pair(probability, presence, "probability map")
    truth = presence.ravel().astype(bool, copy=False)
    positives = int(np.count_nonzero(truth))
    if positives == 0:
        return math.nan
    scores = probability.ravel()
    ranked = np.sort(scores)[::-1]
    # One step per distinct score: tied cells enter the curve together. The true positives at a
    # score are the present cells scoring at least that much, so no cell needs its rank (a sort
    # of the scores alone is twice as fast as the argsort, and the counts are the same integers).
    last_of_tie = np.flatnonzero(np.diff(ranked, append=-np.inf) != 0)
    tp = positives - np.searchsorted(np.sort(scores[truth]), ranked[last_of_tie], side="left")
    precision = tp / (last_of_tie + 1.0)
    gained = np.diff(tp, prepend=0) / positives
    return float(np.sum(gained * precision))


def brier_score(probability: np.ndarray, presence: np.ndarray) -> float:
    """Mean squared difference between ``probability`` and ``presence`` (0 or 1)."""
    _check_pair(probability, presence, "probability map")
    diff = probability.astype(float) - presence
    return float(np.mean(diff * diff))


def reliability(
    probability: np.ndarray, presence: np.ndarray, bins: int = 10
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reliability curve over ``bins`` equal-width bins of predicted probability.

    Returns:
        ``(predicted, observed, counts)``, each ``(bins,)``: mean predicted probability and the
        observed frequency of presence in each bin (NaN in empty bins), and the cells per bin.
    """
    _check_pair(probability, presence, "probability map")
    p = probability.ravel().astype(float)
    index = np.minimum((p * bins).astype(np.intp), bins - 1)
    counts = np.bincount(index, minlength=bins).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        predicted = np.bincount(index, weights=p, minlength=bins) / counts
        observed = np.bincount(index, weights=presence.ravel(), minlength=bins) / counts
    return predicted, observed, counts.astype(np.int64)


def expected_calibration_error(
    probability: np.ndarray, presence: np.ndarray, bins: int = 10
) -> float:
    """Expected calibration error: |observed - predicted| per bin, weighted by the bin's cells."""
    predicted, observed, counts = reliability(probability, presence, bins)
    used = counts > 0
    return float(np.sum(counts[used] * np.abs(observed[used] - predicted[used])) / counts.sum())


def false_positive_area_mm2(
    probability: np.ndarray, presence: np.ndarray, grid: Grid, threshold: float = 0.5
) -> float:
    """Area the map claims (``probability > threshold``) where nothing is, mm^2."""
    _check_pair(probability, presence, "probability map")
    return float(np.count_nonzero((probability > threshold) & ~presence) * _cell_area_mm2(grid))


def _cell_area_mm2(grid: Grid) -> float:
    step_x = (grid.xs[-1] - grid.xs[0]) / max(grid.xs.size - 1, 1)
    step_y = (grid.ys[-1] - grid.ys[0]) / max(grid.ys.size - 1, 1)
    return float(step_x * step_y)


@dataclass(frozen=True, eq=False)
class BeadGroups:
    """The connected groups of a ground truth's ``clusters`` mask (8-connected), labelled.

    Attributes:
        grid: The truth's grid.
        labels: ``(ny, nx)`` int32, 0 outside every group, else the group's number from 1.
        count: Number of groups.
    """

    grid: Grid
    labels: np.ndarray
    count: int

    @classmethod
    def of(cls, truth: GroundTruth) -> BeadGroups:
        """Label the groups of ``truth.clusters``."""
        labels, count = ndimage.label(truth.clusters, structure=np.ones((3, 3), dtype=bool))
        return cls(truth.grid, labels.astype(np.int32), int(count))

    def __post_init__(self) -> None:
        # The cells of every group, group by group, so that a per-group maximum is one reduceat.
        flat = self.labels.ravel()
        cells = np.flatnonzero(flat)
        cells = cells[np.argsort(flat[cells], kind="stable")]
        starts = np.searchsorted(flat[cells], np.arange(1, self.count + 1))
        object.__setattr__(self, "_cells", cells)
        object.__setattr__(self, "_starts", starts)

    def found(self, probability: np.ndarray, threshold: float = 0.5) -> np.ndarray:
        """``(count,)`` bool: the groups where the map rises above ``threshold`` somewhere."""
        if self.count == 0:
            return np.zeros(0, dtype=bool)
        values = probability.ravel()[self._cells]  # type: ignore[attr-defined]
        return np.maximum.reduceat(values, self._starts) > threshold  # type: ignore[attr-defined]

    def recall(self, probability: np.ndarray, threshold: float = 0.5) -> float:
        """Share of groups the map finds (NaN on a plate without any)."""
        if self.count == 0:
            return math.nan
        return float(np.mean(self.found(probability, threshold)))

    def at(self, points: np.ndarray) -> np.ndarray:
        """The group number at each (x, y) mm point (0 outside every group)."""
        iy, ix = self.grid.index_of(points)
        return self.labels[iy, ix]


def height_mse(height: np.ndarray, truth_height: np.ndarray) -> float:
    """Mean squared error between a fused height map and the true height, mm^2."""
    _check_pair(height, truth_height, "height map")
    diff = height.astype(float) - truth_height
    return float(np.mean(diff * diff))


def evaluate_maps(
    probability: np.ndarray,
    variance: np.ndarray,
    height: np.ndarray,
    truth: GroundTruth,
    groups: BeadGroups | None = None,
    full: bool = True,
) -> dict[str, float]:
    """Map metrics against ``truth``; the rasters live on ``truth.grid``.

    Args:
        probability: Presence probability map.
        variance: Latent variance map.
        height: Fused height map, mm.
        truth: The ground truth.
        groups: ``BeadGroups.of(truth)``, if already made.
        full: Add the ranking and calibration metrics (a sort of the map: the costly part).

    Returns:
        For each mask ``ce_`` and ``iou_<mask>``; ``var_max``, ``var_mean``; ``mse_height``
        (mm^2); ``fp_area_mm2`` (against the clusters mask); ``recall_groups`` (share of bead
        groups found at p > 0.5) and ``groups``. With ``full`` also ``ap_`` and ``brier_<mask>``
        and ``ece_clusters``.
    """
    out: dict[str, float] = {}
    for name in GroundTruth.MASKS:
        mask = truth.mask(name)
        out[f"ce_{name}"] = cross_entropy(probability, mask)
        out[f"iou_{name}"] = iou(probability, mask)
    out["var_max"] = float(np.max(variance))
    out["var_mean"] = float(np.mean(variance))
    out["mse_height"] = height_mse(height, truth.height)
    out["fp_area_mm2"] = false_positive_area_mm2(probability, truth.clusters, truth.grid)
    groups = groups or BeadGroups.of(truth)
    out["recall_groups"] = groups.recall(probability)
    out["groups"] = float(groups.count)
    if full:
        for name in GroundTruth.MASKS:
            mask = truth.mask(name)
            out[f"ap_{name}"] = average_precision(probability, mask)
            out[f"brier_{name}"] = brier_score(probability, mask)
        out["ece_clusters"] = expected_calibration_error(probability, truth.clusters)
    return out


@dataclass(frozen=True)
class RigTimeModel:
    """An estimate of how long the real rig spends on one press, s.

    A press cycle is a travel move at safe height, the descent into the foam, the dwell and the
    capture, and the retract; with accelerations given, each move is GRBL's trapezoid (up to
    speed at the axis's acceleration, cruise, down to rest, as the rig's moves start and end at
    rest), capped at the axis's maximum rate (``$110-$112``, ``$120-$122``), and every move
    waited for costs one ``G4 P0.01``, which GRBL dwells for one 50 ms step. Without them (the
    defaults) moves take distance over feed, the simple model of the simulated runs.

    Attributes:
        travel_feed_mm_min: Feed of the travel move between presses at safe height, mm/min.
        press_feed_mm_min: Feed of the descent (and of the retract, unless given), mm/min.
        stroke_mm: Distance from safe height to press depth, mm.
        dwell_s: Settling time at depth before the capture, s.
        capture_s: Frame capture and depth model, s.
        retract_feed_mm_min: Feed of the retract, mm/min; None: the press feed.
        xy_accel_mm_s2: Acceleration of the travel move (the slower of X and Y, ``$120``,
            ``$121``), mm/s^2; None: moves take distance over feed.
        z_accel_mm_s2: Acceleration of the descent and the retract (``$122``), mm/s^2.
        xy_rate_mm_min: Largest X and Y rate (``$110``, ``$111``), mm/min; None: no cap.
        z_rate_mm_min: Largest Z rate (``$112``), mm/min; None: no cap.
        syncs_per_press: Moves the rig waits for per press (each a ``G4 P0.01``).
        sync_s: What one such wait adds, s (GRBL dwells in 50 ms steps).
        start_xy_mm: Where the rig starts (its park position after homing), workspace mm;
            the first press travels from there. None: as if it started at the first press.
        start_drop_mm: How far above safe height it starts, mm: the first press lowers that
            much at the travel feed after its travel move.
    """

    travel_feed_mm_min: float = 1500.0
    press_feed_mm_min: float = 300.0
    stroke_mm: float = 17.0
    dwell_s: float = 1.0
    capture_s: float = 0.2
    retract_feed_mm_min: float | None = None
    xy_accel_mm_s2: float | None = None
    z_accel_mm_s2: float | None = None
    xy_rate_mm_min: float | None = None
    z_rate_mm_min: float | None = None
    syncs_per_press: int = 0
    sync_s: float = 0.05
    start_xy_mm: tuple[float, float] | None = None
    start_drop_mm: float = 0.0

    def __post_init__(self) -> None:
        positive: tuple[str, ...] = (
            "travel_feed_mm_min",
            "press_feed_mm_min",
            "retract_feed_mm_min",
        )
        positive += ("xy_accel_mm_s2", "z_accel_mm_s2", "xy_rate_mm_min", "z_rate_mm_min")
        for name in positive:
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f"{name} must be positive, got {value!r}")
        if self.start_xy_mm is not None:
            start = tuple(float(v) for v in self.start_xy_mm)
            if len(start) != 2 or not all(math.isfinite(v) for v in start):
                raise ConfigurationError(f"start_xy_mm must be two numbers, got {start!r}")
            object.__setattr__(self, "start_xy_mm", start)  # a JSON list reads back as a pair
        names = ("stroke_mm", "dwell_s", "capture_s", "syncs_per_press", "sync_s", "start_drop_mm")
        for name in names:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigurationError(f"{name} must be non-negative, got {value!r}")

    @overload
    def press_time_s(self, travel_mm: float) -> float: ...
    @overload
    def press_time_s(self, travel_mm: np.ndarray) -> np.ndarray: ...
    def press_time_s(self, travel_mm: float | np.ndarray) -> float | np.ndarray:
        """Time of one press cycle after a travel move of ``travel_mm`` (or of each), s."""
        retract = self.retract_feed_mm_min or self.press_feed_mm_min
        travel = _move_s(
            travel_mm, self.travel_feed_mm_min, self.xy_rate_mm_min, self.xy_accel_mm_s2
        )
        z = (self.z_rate_mm_min, self.z_accel_mm_s2)
        stroke = _move_s(self.stroke_mm, self.press_feed_mm_min, *z)
        stroke += _move_s(self.stroke_mm, retract, *z)
        waits = self.syncs_per_press * self.sync_s
        return travel + stroke + self.dwell_s + self.capture_s + waits

    def first_press_s(self, x: float, y: float) -> float:
        """Time of the first press cycle, at (x, y) mm, from where the rig starts, s."""
        return _first_press_s(self, x, y)


def _first_press_s(model: RigTimeModel, x: float, y: float) -> float:
    """`RigTimeModel.first_press_s`: travel from the start, lower to safe height, press."""
    if model.start_xy_mm is None:
        return float(model.press_time_s(0.0))
    leg = math.hypot(x - model.start_xy_mm[0], y - model.start_xy_mm[1])
    lower = _move_s(
        model.start_drop_mm, model.travel_feed_mm_min, model.z_rate_mm_min, model.z_accel_mm_s2
    )
    return float(model.press_time_s(leg)) + float(lower)


def _move_s(
    length_mm: float | np.ndarray,
    feed_mm_min: float,
    rate_mm_min: float | None,
    accel_mm_s2: float | None,
) -> float | np.ndarray:
    """A rest-to-rest move's time, s: GRBL's trapezoid at min(feed, rate), or length / feed."""
    length = np.maximum(np.asarray(length_mm, dtype=float), 0.0)
    feed = min(feed_mm_min, rate_mm_min or math.inf)
    speed = feed / 60.0
    if accel_mm_s2 is None:
        time = 60.0 * length / feed
    else:
        triangle = 2.0 * np.sqrt(length / accel_mm_s2)  # never reaches speed
        trapezoid = length / speed + speed / accel_mm_s2
        time = np.where(speed * speed / accel_mm_s2 >= length, triangle, trapezoid)
    return float(time) if time.ndim == 0 else time
