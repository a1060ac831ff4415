"""Random bead clusters on the hole array: connected shapes grown from a seed, kept apart.

Pure array code on hole indices (no geometry): `sim.plate.generate` wraps it into a configuration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from palpate.explore.errors import ConfigurationError

__all__ = ["grow_clusters"]


def grow_clusters(
    rng: np.random.Generator,
    shape: tuple[int, int],
    sizes: Sequence[int],
    *,
    min_separation: int,
    max_elongation: float,
    max_attempts: int,
) -> np.ndarray:
    """Grow one connected cluster per entry of ``sizes`` on a ``shape`` hole array.

    Each cluster starts at a random free hole and grows one hole at a time onto a free hole that
    shares an edge with it (so it stays 4-connected), chosen with probability proportional to
    how many cluster holes it touches, each touch weighted by a random per-cluster preference for
    growing along rows or along columns: from compact blobs to bars. Holes within
    ``min_separation`` holes (any direction, diagonals included) of an earlier cluster are not
    free, so two clusters always have at least that many empty holes between them.

    Args:
        rng: Random generator.
        shape: ``(rows, cols)`` of the hole array.
        sizes: Number of beads of each cluster.
        min_separation: Empty holes kept between clusters (0 lets clusters touch diagonally).
        max_elongation: Largest row/column growth preference ratio (1 gives blobs only).
        max_attempts: Layouts tried before giving up.

    Returns:
        ``(rows, cols)`` int array: 0 for an empty hole, k for a bead of cluster k (1-based).

    Raises:
        ConfigurationError: No layout fitted in ``max_attempts`` attempts.
    """
    for _ in range(max_attempts):
        labels = _attempt(rng, shape, sizes, min_separation, max_elongation)
        if labels is not None:
            return labels
    raise ConfigurationError(
        f"could not fit {len(sizes)} clusters of {list(sizes)} beads, {min_separation} holes "
        f"apart, on a {shape[0]} x {shape[1]} plate in {max_attempts} attempts; "
        "ask for fewer or smaller clusters or a smaller separation"
    )


def _attempt(
    rng: np.random.Generator,
    shape: tuple[int, int],
    sizes: Sequence[int],
    min_separation: int,
    max_elongation: float,
) -> np.ndarray | None:
    labels = np.zeros(shape, dtype=np.int32)
    blocked = np.zeros(shape, dtype=bool)
    for k, size in enumerate(sizes, start=1):
        # Log-uniform, so that favouring rows and favouring columns are equally likely.
        ratio = math.exp(rng.uniform(-1.0, 1.0) * math.log(max_elongation))
        cluster = _grow(rng, ~blocked, size, along_row=ratio, along_col=1.0)
        if cluster is None:
            return None
        labels[cluster] = k
        blocked |= _dilate(cluster, min_separation)
    return labels


def _grow(
    rng: np.random.Generator, free: np.ndarray, size: int, along_row: float, along_col: float
) -> np.ndarray | None:
    free_holes = np.flatnonzero(free)
    if free_holes.size == 0:
        return None
    cluster = np.zeros(free.shape, dtype=bool)
    cluster.flat[rng.choice(free_holes)] = True
    for _ in range(size - 1):
        weight = _touch_weights(cluster, along_row, along_col) * (free & ~cluster)
        total = weight.sum()
        if total <= 0:
            return None
        cluster.flat[rng.choice(weight.size, p=weight.ravel() / total)] = True
    return cluster


def _touch_weights(cluster: np.ndarray, along_row: float, along_col: float) -> np.ndarray:
    """Per hole: ``along_row`` x (cluster neighbours in its row) + ``along_col`` x (column)."""
    c = cluster.astype(float)
    row_touch = np.zeros_like(c)
    row_touch[:, 1:] += c[:, :-1]
    row_touch[:, :-1] += c[:, 1:]
    col_touch = np.zeros_like(c)
    col_touch[1:, :] += c[:-1, :]
    col_touch[:-1, :] += c[1:, :]
    return along_row * row_touch + along_col * col_touch


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Chebyshev (square) dilation of a boolean array by ``radius`` cells."""
    out = mask.copy()
    rows, cols = mask.shape
    # A shift past the array's edge reaches no cell (and its slices would wrap around).
    reach_r, reach_c = min(radius, rows - 1), min(radius, cols - 1)
    for dr in range(-reach_r, reach_r + 1):
        for dc in range(-reach_c, reach_c + 1):
            src = mask[max(0, -dr) : rows - max(0, dr), max(0, -dc) : cols - max(0, dc)]
            out[max(0, dr) : rows - max(0, -dr), max(0, dc) : cols - max(0, -dc)] |= src
    return out
