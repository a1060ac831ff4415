import numpy as np
import pytest
from scipy import optimize

from palpate.explore.method.quasi_newton import minimize, projected_gradient

LOWER, UPPER = np.array([-5.0, -5.0]), np.array([5.0, 5.0])


def _quadratic(A, b):
    """0.5 x'Ax - b'x and its gradient: the minimum is A^-1 b."""

    def fun(x):
        return 0.5 * float(x @ A @ x) - float(b @ x), A @ x - b

    return fun


def _counted(fun):
    calls = []

    def counted(x):
        calls.append(np.array(x))
        return fun(x)

    return counted, calls


def _rosen(x):
    return float(optimize.rosen(x)), optimize.rosen_der(x)


def test_the_exact_inverse_hessian_of_a_quadratic_takes_one_step():
    A, b = np.array([[3.0, 1.0], [1.0, 2.0]]), np.array([1.0, -0.5])
    fun, calls = _counted(_quadratic(A, b))
    found = minimize(fun, np.zeros(2), np.linalg.inv(A), LOWER, UPPER)
    np.testing.assert_allclose(found.x, np.linalg.solve(A, b), atol=1e-12)
    assert found.evaluations == len(calls) == 2


def test_bfgs_learns_the_curvature_it_was_not_given():
    A, b = np.array([[3.0, 1.0], [1.0, 2.0]]), np.array([1.0, -0.5])
    found = minimize(_quadratic(A, b), np.zeros(2), np.eye(2), LOWER, UPPER, max_step=10.0)
    np.testing.assert_allclose(found.x, np.linalg.solve(A, b), atol=1e-6)
    # BFGS with exact line searches ends with A^-1 on a quadratic in n steps; with Armijo steps
    # its estimate is close, not exact.
    np.testing.assert_allclose(found.inverse_hessian, np.linalg.inv(A), rtol=0.3, atol=0.05)


def test_it_finds_scipys_minimum_of_the_rosenbrock_function():
    start = np.array([-1.2, 1.0])
    found = minimize(_rosen, start, np.eye(2) * 1e-3, LOWER, UPPER, max_evaluations=500)
    reference = optimize.minimize(_rosen, start, jac=True, method="L-BFGS-B", tol=1e-12)
    np.testing.assert_allclose(found.x, reference.x, atol=1e-5)
    assert projected_gradient(found.x, found.gradient, LOWER, UPPER) <= 1e-6


def test_a_bound_holds_its_variable_and_the_other_moves_as_l_bfgs_b_moves_it():
    # The free minimum (2, -1) lies outside x0 <= 1: the bounded one is on that face.
    A = np.array([[2.0, 0.5], [0.5, 1.0]])
    b = A @ np.array([2.0, -1.0])
    upper = np.array([1.0, 5.0])
    found = minimize(_quadratic(A, b), np.zeros(2), np.linalg.inv(A), LOWER, upper)
    reference = optimize.minimize(
        _quadratic(A, b),
        np.zeros(2),
        jac=True,
        method="L-BFGS-B",
        bounds=list(zip(LOWER, upper, strict=True)),
    )
    assert found.x[0] == 1.0
    np.testing.assert_allclose(found.x, reference.x, atol=1e-6)
    assert projected_gradient(found.x, found.gradient, LOWER, upper) <= 1e-6


def test_it_declines_what_it_cannot_do():
    A, b = np.array([[3.0, 1.0], [1.0, 2.0]]), np.array([1.0, -0.5])
    fun = _quadratic(A, b)
    not_definite = np.array([[1.0, 2.0], [2.0, 1.0]])
    assert minimize(fun, np.zeros(2), not_definite, LOWER, UPPER) is None
    assert minimize(fun, np.zeros(2), np.full((2, 2), np.nan), LOWER, UPPER) is None
    assert (
        minimize(_rosen, np.array([-1.2, 1.0]), np.eye(2), LOWER, UPPER, max_evaluations=5) is None
    )


def test_a_start_already_there_costs_one_evaluation():
    A, b = np.array([[3.0, 1.0], [1.0, 2.0]]), np.array([1.0, -0.5])
    fun, calls = _counted(_quadratic(A, b))
    found = minimize(fun, np.linalg.solve(A, b), np.eye(2), LOWER, UPPER)
    assert found.evaluations == len(calls) == 1


@pytest.mark.parametrize("gtol", [1e-3, 1e-8])
def test_it_stops_at_its_tolerance_on_the_projected_gradient(gtol):
    found = minimize(
        _rosen, np.array([0.5, 0.5]), np.eye(2) * 1e-2, LOWER, UPPER, gtol=gtol, max_evaluations=500
    )
    assert projected_gradient(found.x, found.gradient, LOWER, UPPER) <= gtol
