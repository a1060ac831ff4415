"""Choosing the next press: candidate grid, centered discrepancy of X u {c}, and Pareto selection.

Each candidate gets two objectives to minimize (the GP's -Sigma or -p, and the discrepancy the
sample set would have with it); a selection rule picks one, by default the normalized Pareto point
closest to the ideal corner.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.rig import Workspace

__all__ = [
    "ClosestToIdeal",
    "DiscrepancyOnly",
    "ObjectiveOnly",
    "SelectionRule",
    "WeightedSum",
    "candidate_grid",
    "centered_discrepancy",
    "centered_discrepancy_with",
    "centered_discrepancy_with_grid",
    "pareto_front",
    "rule_spec",
    "selection_rule",
]

# Largest (n x m) block of pairwise terms held at once, in elements (8 bytes each).
_BLOCK_ELEMENTS = 4 * 2**20


def candidate_grid(workspace: Workspace, step_mm: float = 2.5) -> np.ndarray:
    """Return the candidate press points: the ``step_mm`` workspace grid, ``(m, 2)`` mm."""
    return workspace.grid(step_mm).points()


def _check_unit(points: np.ndarray, what: str) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim == 1 and points.size == 0:
        points = points.reshape(0, 2)
    if points.ndim != 2 or points.shape[1] != 2:
        raise DataError(f"{what} must be an (n, 2) array, got shape {points.shape}")
    if not np.all(np.isfinite(points)) or np.any(points < 0) or np.any(points > 1):
        raise DataError(f"{what} must lie in the unit square (scale them with Workspace.to_unit)")
    return points


def _one_point_terms(unit: np.ndarray) -> np.ndarray:
    """prod_k (1 + |x_k - 1/2| / 2 - |x_k - 1/2|^2 / 2) for each point."""
    z = np.abs(unit - 0.5)
    return np.prod(1.0 + 0.5 * z - 0.5 * z * z, axis=1)


def centered_discrepancy(unit: np.ndarray) -> float:
    """Centered L2 discrepancy (squared, as `scipy.stats.qmc.discrepancy(method="CD")`)."""
    unit = _check_unit(unit, "sample")
    n, d = unit.shape
    if n == 0:
        raise DataError("the discrepancy of an empty sample is undefined")
    pair_sum = sum(float(_pairs(unit[i : i + 1], unit).sum()) for i in range(n))
    return (13.0 / 12.0) ** d - 2.0 / n * float(_one_point_terms(unit).sum()) + pair_sum / n**2


def _pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    za, zb = np.abs(a - 0.5), np.abs(b - 0.5)
    out = np.ones((a.shape[0], b.shape[0]))
    for k in range(a.shape[1]):
        out *= (
            1.0
            + 0.5 * (za[:, k, None] + zb[None, :, k])
            - 0.5 * np.abs(a[:, k, None] - b[None, :, k])
        )
    return out


def centered_discrepancy_with(X_unit: np.ndarray, C_unit: np.ndarray) -> np.ndarray:
    """Centered discrepancy of ``X u {c}`` for every candidate ``c``, in one O(n m) pass.

    Adding one point changes the discrepancy's single sum by one term and its double sum by the
    ``2 n + 1`` pair terms that involve the new point, so the sums over ``X`` are computed once.

    Args:
        X_unit: ``(n, 2)`` current samples in the unit square (n may be 0).
        C_unit: ``(m, 2)`` candidates in the unit square.

    Returns:
        ``(m,)`` squared centered discrepancies, equal to
        ``scipy.stats.qmc.discrepancy(np.vstack([X_unit, c]), method="CD")`` for each ``c``.
    """
    X = _check_unit(X_unit, "X_unit")
    C = _check_unit(C_unit, "C_unit")
    n, d = X.shape[0], 2
    total = n + 1
    single = float(_one_point_terms(X).sum()) + _one_point_terms(C)
    double = np.full(C.shape[0], _self_pair_sum(X))
    block = max(1, _BLOCK_ELEMENTS // max(n, 1))
    for start in range(0, C.shape[0], block):
        rows = slice(start, start + block)
        if n:
            double[rows] += 2.0 * _pairs(X, C[rows]).sum(axis=0)
    z = np.abs(C - 0.5)
    double += np.prod(1.0 + z, axis=1)  # the pair (c, c)
    return (13.0 / 12.0) ** d - 2.0 / total * single + double / total**2


def centered_discrepancy_with_grid(
    X_unit: np.ndarray,
    xs_unit: np.ndarray,
    ys_unit: np.ndarray,
) -> np.ndarray:
    """`centered_discrepancy_with` for every point of a grid, as an ``(ny, nx)`` raster.

    Every term of the discrepancy is a product over the two axes, so on a grid the sums over
    ``X`` become one ``(nx, n) @ (n, ny)`` matrix product instead of ``n * nx * ny`` terms.

    Args:
        X_unit: ``(n, 2)`` current samples in the unit square.
        xs_unit: ``(nx,)`` grid x coordinates in [0, 1].
        ys_unit: ``(ny,)`` grid y coordinates in [0, 1].
    """
    X = _check_unit(X_unit, "X_unit")
    xs = _check_unit(np.column_stack([xs_unit, xs_unit]), "xs_unit")[:, 0]
    ys = _check_unit(np.column_stack([ys_unit, ys_unit]), "ys_unit")[:, 0]
    total = X.shape[0] + 1
    zx, zy = np.abs(xs - 0.5), np.abs(ys - 0.5)
    single = float(_one_point_terms(X).sum()) + np.outer(
        1.0 + 0.5 * zy - 0.5 * zy * zy, 1.0 + 0.5 * zx - 0.5 * zx * zx
    )
    double = _self_pair_sum(X) + np.outer(1.0 + zy, 1.0 + zx)
    if X.shape[0]:
        double += 2.0 * (_axis_pairs(X[:, 1], ys).T @ _axis_pairs(X[:, 0], xs))
    return (13.0 / 12.0) ** 2 - 2.0 / total * single + double / total**2


def _axis_pairs(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """One axis' factor of the pair terms, ``(len(a), len(c))``."""
    return (
        1.0
        + 0.5 * (np.abs(a[:, None] - 0.5) + np.abs(c[None, :] - 0.5))
        - 0.5 * np.abs(a[:, None] - c[None, :])
    )


def _self_pair_sum(X: np.ndarray) -> float:
    if X.shape[0] == 0:
        return 0.0
    block = max(1, _BLOCK_ELEMENTS // X.shape[0])
    return float(sum(_pairs(X[i : i + block], X).sum() for i in range(0, X.shape[0], block)))


def pareto_front(objectives: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``objectives`` (m, 2), both minimized, ascending.

    A row is dominated when another is no worse in both objectives and better in one. Among
    identical rows, all are kept.
    """
    objectives = np.asarray(objectives, dtype=float)
    if objectives.ndim != 2 or objectives.shape[1] != 2:
        raise DataError(f"objectives must be (m, 2), got {objectives.shape}")
    if objectives.shape[0] == 0:
        return np.zeros(0, dtype=np.intp)
    a, b = objectives[:, 0], objectives[:, 1]
    order = np.lexsort((b, a))  # by a, then by b
    sorted_a, sorted_b = a[order], b[order]
    first_of_group = np.concatenate([[True], sorted_a[1:] != sorted_a[:-1]])
    group = np.cumsum(first_of_group) - 1
    group_min_b = sorted_b[first_of_group]  # rows are sorted by b inside a group of equal a
    before = np.concatenate([[np.inf], np.minimum.accumulate(group_min_b)[:-1]])
    # On the front: the best b of its group, and better than every b at a strictly smaller a.
    keep = (sorted_b == group_min_b[group]) & (sorted_b < before[group])
    return np.sort(order[keep])


def _normalize(values: np.ndarray) -> np.ndarray:
    lo, hi = float(values.min()), float(values.max())
    if hi - lo <= 0:
        return np.zeros_like(values)
    return (values - lo) / (hi - lo)


class SelectionRule(Protocol):
    """Picks one candidate from its two objectives (both minimized)."""

    @property
    def name(self) -> str:
        """The rule's name in results and tables."""
        ...

    def select(self, objectives: np.ndarray) -> int:
        """Return the index of the chosen row of ``objectives`` (m, 2)."""
        ...


@dataclass(frozen=True)
class ClosestToIdeal:
    """The paper's choice: the Pareto point closest to the ideal corner after normalizing.

    Each objective is scaled to [0, 1] over the Pareto set; ties go to the lowest index.
    """

    name: str = "pareto"

    def select(self, objectives: np.ndarray) -> int:
        """Return the chosen candidate's index."""
        front = pareto_front(objectives)
        if front.size == 0:
            raise DataError("no candidates to choose from")
        scaled = np.column_stack([_normalize(objectives[front, k]) for k in range(2)])
        return int(front[np.argmin(np.hypot(scaled[:, 0], scaled[:, 1]))])


@dataclass(frozen=True)
class WeightedSum:
    """Ablation: minimize ``w * objective + (1 - w) * discrepancy``, both scaled over candidates."""

    weight: float = 0.5
    name: str = "weighted"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.weight) and 0.0 <= self.weight <= 1.0):
            raise ConfigurationError(f"weighted-sum weight must be in [0, 1], got {self.weight!r}")

    def select(self, objectives: np.ndarray) -> int:
        """Return the chosen candidate's index."""
        _require_rows(objectives)
        score = self.weight * _normalize(objectives[:, 0])
        score += (1.0 - self.weight) * _normalize(objectives[:, 1])
        return int(np.argmin(score))


@dataclass(frozen=True)
class ObjectiveOnly:
    """Ablation: the GP objective alone (variance in exploration, probability in mapping)."""

    name: str = "objective"

    def select(self, objectives: np.ndarray) -> int:
        """Return the chosen candidate's index (ties broken by lower discrepancy)."""
        _require_rows(objectives)
        return int(np.lexsort((objectives[:, 1], objectives[:, 0]))[0])


@dataclass(frozen=True)
class DiscrepancyOnly:
    """Ablation: the discrepancy alone (a greedy space-filling design)."""

    name: str = "discrepancy"

    def select(self, objectives: np.ndarray) -> int:
        """Return the chosen candidate's index (ties broken by the GP objective)."""
        _require_rows(objectives)
        return int(np.lexsort((objectives[:, 0], objectives[:, 1]))[0])


def _require_rows(objectives: np.ndarray) -> None:
    if objectives.ndim != 2 or objectives.shape[1] != 2 or objectives.shape[0] == 0:
        raise DataError(f"objectives must be a non-empty (m, 2) array, got {objectives.shape}")


def selection_rule(spec: str) -> SelectionRule:
    """Parse a rule name: ``pareto``, ``weighted[:W]``, ``objective`` or ``discrepancy``."""
    name, _, arg = spec.partition(":")
    if name == "weighted":
        try:
            return WeightedSum(float(arg) if arg else 0.5)
        except ValueError:
            raise ConfigurationError(f"weighted rule takes a number, got {spec!r}") from None
    rules: dict[str, Callable[[], SelectionRule]] = {
        "pareto": ClosestToIdeal,
        "objective": ObjectiveOnly,
        "discrepancy": DiscrepancyOnly,
    }
    if name not in rules or arg:
        raise ConfigurationError(
            f"unknown selection rule {spec!r}; use pareto, weighted[:W], objective or discrepancy"
        )
    return rules[name]()


def rule_spec(description: dict[str, Any]) -> str:
    """The `selection_rule` spec of a rule's description (``{"name": ..., params}``)."""
    if description.get("name") == "weighted":
        return f"weighted:{float(description.get('weight', 0.5))!r}"
    return str(description.get("name"))
