"""A box-bounded BFGS minimizer that starts from the inverse Hessian it is given.

The classifier's refits minimize nearly the same objective press after press: the curvature
carried from one refit to the next makes each one's first step close to Newton's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Minimum", "minimize", "projected_gradient"]

Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]

_ARMIJO = 1e-4  # the sufficient decrease a step must give, as a share of its slope
_MAX_HALVINGS = 6


@dataclass(frozen=True)
class Minimum:
    """Where `minimize` stopped.

    Attributes:
        x: The point, inside the box.
        value: The objective there.
        gradient: Its gradient there.
        inverse_hessian: BFGS's inverse Hessian after the last step, to start the next search.
        evaluations: Objective evaluations taken, the last one at ``x``.
    """

    x: np.ndarray
    value: float
    gradient: np.ndarray
    inverse_hessian: np.ndarray
    evaluations: int


def projected_gradient(x: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """L-BFGS-B's stopping measure: max |clip(x - g) - x| over the box."""
    return float(np.max(np.abs(np.clip(x - g, lower, upper) - x)))


def minimize(
    fun: Objective,
    x0: np.ndarray,
    inverse_hessian: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    gtol: float = 1e-6,
    max_evaluations: int = 20,
    max_step: float = 1.0,
) -> Minimum | None:
    """Minimize ``fun`` from ``x0`` by BFGS steps from ``inverse_hessian``, inside a box.

    A variable on a bound that the gradient pushes outward stays there for the step, and the
    step is Newton's on the others (with the curvature BFGS has).
    It stops where the projected gradient is at most ``gtol`` (L-BFGS-B's own test, with no
    test on the objective's decrease, so it never stops short of that tolerance). A step is
    capped at ``max_step`` (max norm) and halved until it decreases ``fun`` enough (Armijo).

    Args:
        fun: The objective: ``x -> (value, gradient)``.
        x0: The start, inside the box.
        inverse_hessian: A symmetric positive-definite estimate of the inverse Hessian at ``x0``.
        lower: The box's lower corner.
        upper: Its upper corner.
        gtol: The tolerance on the projected gradient.
        max_evaluations: The most evaluations to take.
        max_step: The longest step, in ``x``'s units (max norm).

    Returns:
        The minimum, or None where this method is not the one to use: a step that does not
        descend, or ``max_evaluations`` spent. The caller then runs a general method
        (L-BFGS-B) from ``x0``.
    """
    H = np.array(inverse_hessian, dtype=float)
    if not _positive_definite(H):
        return None
    x = np.array(x0, dtype=float)
    value, g = fun(x)
    evaluations = 1
    while True:
        if projected_gradient(x, g, lower, upper) <= gtol:
            return Minimum(x, value, g, H, evaluations)
        step = _newton_step(H, g, ((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0)))
        step *= min(1.0, max_step / float(np.max(np.abs(step))))
        slope = float(g @ step)
        if not slope < 0:
            return None
        for _ in range(_MAX_HALVINGS + 1):
            if evaluations >= max_evaluations:
                return None
            trial = np.clip(x + step, lower, upper)
            trial_value, trial_g = fun(trial)
            evaluations += 1
            if projected_gradient(trial, trial_g, lower, upper) <= gtol:
                break  # there already: a decrease this small is below the objective's rounding
            if trial_value <= value + _ARMIJO * float(g @ (trial - x)):
                break
            step *= 0.5
        else:
            return None
        H = _bfgs_update(H, trial - x, trial_g - g)
        x, value, g = trial, trial_value, trial_g


def _newton_step(H: np.ndarray, g: np.ndarray, held: np.ndarray) -> np.ndarray:
    """The quasi-Newton step with the variables a bound ``held`` fixed at it.

    On the free variables the step is ``-(B_ff)^-1 g_f`` with ``B = H^-1``: the Newton step of
    the objective restricted to them, not the free block of ``H``.
    """
    if not held.any():
        return -H @ g
    free = ~held
    hessian = np.linalg.inv(H)
    step = np.zeros_like(g)
    step[free] = -np.linalg.solve(hessian[np.ix_(free, free)], g[free])
    return step


def _bfgs_update(H: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """BFGS's inverse-Hessian update, skipped where the step gave no positive curvature."""
    sy = float(s @ y)
    if not sy > 1e-12 * float(np.linalg.norm(s) * np.linalg.norm(y)):
        return H
    rho = 1.0 / sy
    left = np.eye(s.size) - rho * np.outer(s, y)
    return left @ H @ left.T + rho * np.outer(s, s)


def _positive_definite(H: np.ndarray) -> bool:
    if H.ndim != 2 or H.shape[0] != H.shape[1] or not np.all(np.isfinite(H)):
        return False
    try:
        np.linalg.cholesky(0.5 * (H + H.T))
    except np.linalg.LinAlgError:
        return False
    return True
