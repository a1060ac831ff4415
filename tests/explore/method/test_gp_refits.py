"""The refit's guard: on training sets recorded from real episodes, the fitted theta (from a
cold start, and with `carry_curvature` after `add`) is the one the previous refit (L-BFGS-B;
Newton without chord steps; R&W Algorithm 5.1 with R = W^1/2 B^-1 W^1/2 formed and the product
K R) finds, to the optimizer's own tolerance, or nearer the optimum where the previous one stopped
short of that tolerance, and its marginal likelihood no lower.

The data are tests/data/gp-refits.npz (written by tests/data/gp_refits.py from the episodes of
benchmarks/paper.py): each case is an episode's training set at one refit and the theta that
refit started from.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy import optimize

from palpate.explore.method.gp import LaplaceGPC, _sigma

DATA = Path(__file__).resolve().parents[2] / "data" / "gp-refits.npz"
GTOL = 1e-6  # LaplaceGPC's L-BFGS-B tolerance on the projected gradient, in log theta


def _cases():
    data = np.load(DATA)
    return [
        pytest.param(data[f"X_{i}"], data[f"y_{i}"], tuple(data[f"start_{i}"]), id=str(label))
        for i, label in enumerate(data["labels"])
    ]


def _previous_lml_and_gradient(gp, theta):
    """The previous code's evaluation: Newton from the last mode's ``a`` without chord steps, and
    R and K R as matrices (R&W Alg. 5.1)."""
    length, amplitude = theta
    K_rbf = amplitude**2 * np.exp(gp._sq * (-0.5 / length**2))
    K = K_rbf + gp.nu * np.eye(gp.n)
    gp._solves = []  # the previous Newton: from the last mode's a alone, no chord steps
    post = gp._laplace(theta, K=K)
    L_inv = np.linalg.inv(post.chol)
    R = post.sqrt_w[:, None] * (L_inv.T @ L_inv) * post.sqrt_w[None, :]
    KR = K @ R
    pi = _sigma(post.f_hat, post.mean)
    s2 = -0.5 * (np.diag(K) - np.einsum("ij,ij->i", KR, K)) * pi * (1 - pi) * (1 - 2 * pi)
    dlogp = gp.y - pi
    grad = np.empty(2)
    for j, dK in enumerate((K_rbf * (gp._sq / length**2), 2.0 * K_rbf)):
        s1 = 0.5 * post.a @ dK @ post.a - 0.5 * np.sum(R * dK)
        b = dK @ dlogp
        grad[j] = s1 + s2 @ (b - KR @ b)
    return post.log_marginal_likelihood, grad


def _previous_fit(X, y, start):
    """The previous refit: L-BFGS-B from ``start`` with LaplaceGPC's options and bounds."""
    gp = LaplaceGPC(start, optimize=False).fit(X, y)
    lo = np.log([b[0] for b in gp.bounds])
    hi = np.log([b[1] for b in gp.bounds])

    def objective(log_theta):
        value, grad = _previous_lml_and_gradient(gp, tuple(np.exp(log_theta)))
        return -value, -grad

    result = optimize.minimize(
        objective,
        np.clip(np.log(start), lo, hi),
        jac=True,
        method="L-BFGS-B",
        bounds=list(zip(lo, hi, strict=True)),
        options={"maxiter": 100, "gtol": GTOL},
    )
    return tuple(np.exp(result.x))


def _lml(X, y, theta):
    """The Laplace log marginal likelihood at ``theta``, Newton from f = 0."""
    return LaplaceGPC(theta, optimize=False).fit(X, y).log_marginal_likelihood()


def _projected_gradient(X, y, theta):
    """L-BFGS-B's stopping measure at ``theta``: max |projected gradient| in log theta."""
    gp = LaplaceGPC(theta, optimize=False, newton_tol=1e-13).fit(X, y)
    _, grad = gp.log_marginal_likelihood(theta, eval_gradient=True)
    lo = np.log([b[0] for b in gp.bounds])
    hi = np.log([b[1] for b in gp.bounds])
    x = np.log(theta)
    return float(np.max(np.abs(np.clip(x + grad, lo, hi) - x)))


def _assert_at_the_previous_optimum(X, y, theta, previous):
    """``theta`` is the previous refit's optimum ``previous``, or nearer the true one."""
    new_lml, previous_lml = _lml(X, y, theta), _lml(X, y, previous)
    assert new_lml >= previous_lml - 1e-9 * abs(previous_lml)
    # The optimizer stops once the projected gradient in log theta is below GTOL: a point that
    # close to the previous one is the same optimum as far as L-BFGS-B can tell. Where the
    # previous refit stopped short of GTOL (its line search lost in the previous Newton's 1e-10
    # noise in the marginal likelihood: 3 of the 10 cases, projected gradient 5e-6 to 1e-4), the
    # refit must land nearer the optimum instead: a higher marginal likelihood, a smaller gradient.
    close = np.max(np.abs(np.log(theta) - np.log(previous))) <= GTOL
    assert close or (
        new_lml > previous_lml
        and _projected_gradient(X, y, theta) < _projected_gradient(X, y, previous)
    )


@pytest.mark.parametrize("X, y, start", _cases())
def test_the_refit_finds_the_previous_optimum_on_recorded_episodes(X, y, start):
    fitted = LaplaceGPC(start).fit(X, y)
    _assert_at_the_previous_optimum(X, y, fitted.theta, _previous_fit(X, y, start))


@pytest.mark.parametrize("X, y, start", _cases())
def test_a_refit_from_the_carried_curvature_finds_the_previous_optimum(X, y, start):
    """After `add` the search starts from the last fit's curvature (`quasi_newton`), not from
    L-BFGS-B's identity: it must land where L-BFGS-B from the same theta lands, or nearer."""
    gp = LaplaceGPC(start, carry_curvature=True).fit(X[:-1], y[:-1])
    before = gp.theta
    assert gp._inverse_hessian is not None
    gp.add(X[-1:], y[-1:])
    _assert_at_the_previous_optimum(X, y, gp.theta, _previous_fit(X, y, before))


@pytest.mark.parametrize("X, y, start", _cases())
def test_the_gradient_is_the_previous_one_on_recorded_episodes(X, y, start):
    gp = LaplaceGPC(start, optimize=False).fit(X, y)
    for theta in (start, (15.0, 4.0), (40.0, 18.0)):
        value, grad = gp.log_marginal_likelihood(theta, eval_gradient=True)
        previous_value, previous_grad = _previous_lml_and_gradient(gp, theta)
        assert value == pytest.approx(previous_value, rel=1e-9)  # Newton stops within 1e-9
        np.testing.assert_allclose(grad, previous_grad, rtol=1e-7, atol=1e-8)
