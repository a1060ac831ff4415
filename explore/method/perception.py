"""Perception: turn one `Touch` into labelled training points and a height point cloud.

Deformation |depth - reference| above eps, then Canny, external contours, convex hulls and moment
centroids (OpenCV, as the paper does); each cluster is one label-1 point, no cluster one label-0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.observations import Observations
from palpate.explore.rig import Touch

__all__ = [
    "Cluster",
    "Perception",
    "PerceptionParams",
    "deformation",
    "observations",
    "perceive",
]

# Canny runs on a 0/255 mask, so any pair of thresholds inside (0, 255] finds the same edges.
_CANNY_LOW, _CANNY_HIGH = 100, 200


@dataclass(frozen=True)
class PerceptionParams:
    """Parameters of perception.

    Attributes:
        eps_mm: Deformation threshold, mm; pixels at or below it are set to 0 (paper: 1.55 mm).
        min_area_mm2: Clusters whose convex hull covers less than this, mm^2, are noise.
    """

    eps_mm: float = 1.55
    min_area_mm2: float = 4.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.eps_mm) and self.eps_mm >= 0):
            raise ConfigurationError(f"eps_mm must be a non-negative number, got {self.eps_mm!r}")
        if not (math.isfinite(self.min_area_mm2) and self.min_area_mm2 >= 0):
            raise ConfigurationError(
                f"min_area_mm2 must be a non-negative number, got {self.min_area_mm2!r}"
            )


@dataclass(frozen=True, eq=False)
class Cluster:
    """One connected indentation seen in a touch.

    Attributes:
        x: Centroid in the workspace, mm.
        y: Centroid in the workspace, mm.
        u: Centroid column in the image, px.
        v: Centroid row in the image, px.
        area_mm2: Area of the cluster's convex hull in the workspace plane, mm^2.
        hull: ``(k, 2)`` hull vertices as (u, v) pixels.
    """

    x: float
    y: float
    u: float
    v: float
    area_mm2: float
    hull: np.ndarray


@dataclass(frozen=True, eq=False)
class Perception:
    """Everything perception extracts from one touch.

    Attributes:
        deformation: ``(H, W)`` float32 thresholded deformation, mm (0 at or below eps).
        clusters: The clusters at least ``min_area_mm2`` large.
        observations: Training points: one label-1 point per cluster, else one label-0 point.
        cloud: ``(k, 3)`` float32 points (x mm, y mm, deformation mm) of the pixels above eps
            inside the accepted clusters' hulls: what the height map fuses. Pixels of rejected
            (too small) clusters are noise and stay out of it.
    """

    deformation: np.ndarray
    clusters: tuple[Cluster, ...]
    observations: Observations
    cloud: np.ndarray


def deformation(touch: Touch, eps_mm: float = 1.55) -> np.ndarray:
    """Return the thresholded deformation of a touch, ``(H, W)`` float32 mm.

    |depth - reference| inside ``valid``; values at or below ``eps_mm`` become 0.
    """
    # OpenCV's absdiff and to-zero threshold give numpy's floats bit for bit in half the time
    # (both compare in float32: values equal to float32(eps) become 0).
    delta = cv2.absdiff(touch.depth, touch.reference)
    cv2.threshold(delta, eps_mm, 0.0, cv2.THRESH_TOZERO, dst=delta)
    delta *= touch.valid  # the depth is finite (a `Touch` checks it), so this zeroes exactly
    return delta


def perceive(touch: Touch, params: PerceptionParams | None = None) -> Perception:
    """Run the whole perception pipeline on one touch (paper steps E.2-E.4)."""
    params = params or PerceptionParams()
    delta = deformation(touch, params.eps_mm)
    clusters = tuple(_clusters(touch, delta, params.min_area_mm2))
    if clusters:
        points = Observations(np.array([(c.x, c.y) for c in clusters]), np.ones(len(clusters)))
    else:
        points = Observations(np.array([(touch.x, touch.y)]), np.array([0]))
    return Perception(delta, clusters, points, _cloud(touch, delta, clusters))


def observations(touch: Touch, eps_mm: float = 1.55, min_area_mm2: float = 4.0) -> Observations:
    """Return the training points one touch yields (see `perceive`)."""
    return perceive(touch, PerceptionParams(eps_mm, min_area_mm2)).observations


def _clusters(touch: Touch, delta: np.ndarray, min_area_mm2: float) -> list[Cluster]:
    # 255 where delta > 0, else 0. cv2's stubs omit the scalar second operand it accepts.
    mask = cv2.compare(delta, 0.0, cv2.CMP_GT)  # type: ignore[call-overload]
    if not cv2.countNonZero(mask):
        return []
    edges = cv2.Canny(mask, _CANNY_LOW, _CANNY_HIGH)
    contours, _ = cv2.findContours(edges, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    mm2_per_px2 = touch.mm_per_px**2
    found = []
    for contour in contours:
        hull = cv2.convexHull(contour)
        moments = cv2.moments(hull)
        area_mm2 = moments["m00"] * mm2_per_px2
        if area_mm2 < min_area_mm2:
            continue
        if moments["m00"] > 0:
            u, v = moments["m10"] / moments["m00"], moments["m01"] / moments["m00"]
        else:
            # A degenerate hull (a point or a segment) has no area: use its vertices' mean.
            u, v = hull.reshape(-1, 2).mean(axis=0)
        ((x, y),) = touch.pixels_to_workspace(np.array([v]), np.array([u]))
        found.append(
            Cluster(
                float(x),
                float(y),
                float(u),
                float(v),
                float(area_mm2),
                hull.reshape(-1, 2).astype(float),
            )
        )
    return found


def _cloud(touch: Touch, delta: np.ndarray, clusters: tuple[Cluster, ...]) -> np.ndarray:
    if not clusters:
        return np.zeros((0, 3), dtype=np.float32)
    hulls = [np.rint(cluster.hull).astype(np.int32) for cluster in clusters]
    accepted = np.zeros(delta.shape, dtype=np.uint8)
    for hull in hulls:
        cv2.fillPoly(accepted, [hull], 1)
    # Only the hulls' bounding box can hold accepted pixels; scanning it alone finds the same
    # pixels in the same (row-major) order as scanning the whole image.
    corners = np.concatenate(hulls)
    (u0, v0), (u1, v1) = np.maximum(corners.min(axis=0), 0), corners.max(axis=0) + 1
    box = (slice(v0, v1), slice(u0, u1))
    v, u = np.nonzero((delta[box] > 0) & (accepted[box] > 0))
    if v.size == 0:
        return np.zeros((0, 3), dtype=np.float32)
    v, u = v + v0, u + u0
    xy = touch.pixels_to_workspace(v, u)
    return np.column_stack([xy, delta[v, u]]).astype(np.float32)
