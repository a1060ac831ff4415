"""Binary Gaussian-process classification with a logistic link and the Laplace approximation.

Rasmussen & Williams Algorithms 3.1, 3.2 and 5.1 with a squared-exponential kernel in mm; the
hyperparameters are fitted by L-BFGS-B on the analytic gradient of the log marginal likelihood.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import linalg, optimize
from scipy.linalg import blas, lapack
from scipy.special import expit, log_expit

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.method import quasi_newton
from palpate.explore.rig import Grid

__all__ = ["DEFAULT_THETA", "THETA_BOUNDS", "GPParams", "LaplaceGPC", "Posterior", "probit_average"]

log = logging.getLogger(__name__)

_DEFAULT_CHUNK_BYTES = 32 * 2**20
# `latent_grid`'s variance product at each precision: the array type and its BLAS trmm.
_GRID_FLOATS = {"double": (np.float64, blas.dtrmm), "single": (np.float32, blas.strmm)}
_GTOL = 1e-6  # the theta search's tolerance on the projected gradient, in log theta
_KERNEL_BLOCK = 128  # rows of the training kernel exponentiated at once (`_kernel_f`)
# The kernel's (length_mm, amplitude) to start from, and the box its fit stays in (ARCHITECTURE.md,
# GP classifier): every default of theta (GPParams, LaplaceGPC, the CLI's --theta) reads these.
DEFAULT_THETA = (30.0, 15.0)
THETA_BOUNDS = ((5.0, 100.0), (0.5, 20.0))


@dataclass(frozen=True)
class GPParams:
    """Settings of the classifier an episode uses (see `LaplaceGPC` for their meaning).

    Attributes:
        theta: Initial (length_mm, amplitude).
        nu: Jitter on the kernel diagonal.
        optimize: Fit theta by maximizing the marginal likelihood at every refit.
        bounds: ((length lo, hi) mm, (amplitude lo, hi)) of the fit.
        prior_probability: The presence probability of a point no press has informed; None
            is the paper's zero prior mean (p = 0.5 there).
        length_prior: (median mm, sd of the log) of a log-normal hyperprior on the length
            scale; with it theta maximizes the marginal likelihood times the prior (MAP-II).
        amplitude_prior: (median, sd of the log) of a log-normal hyperprior on the amplitude.
        refit_every: With ``optimize``, fit theta at every this many refits only (a staged
            refit; in between theta stays and only the Newton mode moves). 1: every refit.
        grid_precision: ``"double"`` (the paper's) or ``"single"``: the float width of the
            grid variance's triangular product (`LaplaceGPC.latent_grid`).
        carry_curvature: Start a refit's theta search from the last search's curvature
            (`LaplaceGPC`); False (the paper's): L-BFGS-B from the identity at every refit.
    """

    theta: tuple[float, float] = DEFAULT_THETA
    nu: float = 1e-5
    optimize: bool = True
    bounds: tuple[tuple[float, float], tuple[float, float]] = THETA_BOUNDS
    prior_probability: float | None = None
    length_prior: tuple[float, float] | None = None
    amplitude_prior: tuple[float, float] | None = None
    refit_every: int = 1
    grid_precision: str = "double"
    carry_curvature: bool = False

    def build(self) -> LaplaceGPC:
        """Return a new, unfitted classifier with these settings."""
        return LaplaceGPC(
            self.theta,
            self.nu,
            self.optimize,
            self.bounds,
            prior_probability=self.prior_probability,
            hyperpriors=(self.length_prior, self.amplitude_prior),
            refit_every=self.refit_every,
            grid_precision=self.grid_precision,
            carry_curvature=self.carry_curvature,
        )


@dataclass(frozen=True, eq=False)
class Posterior:
    """The Laplace posterior at one set of hyperparameters.

    Attributes:
        theta: (length_mm, amplitude) the posterior was computed at.
        f_hat: ``(n,)`` mode of the latent posterior, about the prior mean ``mean``.
        a: ``(n,)`` with ``f_hat = K_f a`` (from the last Newton step).
        sqrt_w: ``(n,)`` square root of the negative log-likelihood Hessian W at the mode.
        chol: ``(n, n)`` lower Cholesky factor of ``B = I + W^1/2 K_f W^1/2``.
        residual: ``(n,)`` ``y - sigma(m + f_hat)``, the weights of the predictive mean.
        mean: The constant prior mean m of the latent function at ``theta`` (0: the paper's).
        log_marginal_likelihood: Laplace approximation of log p(y | X, theta).
        iterations: Newton iterations taken.
        converged: Whether Newton met the tolerance within the iteration limit.
        chol_inverse: ``(n, n)`` ``chol``'s inverse (lower triangular, Fortran order) when the
            marginal likelihood's gradient computed it; None otherwise.
    """

    theta: tuple[float, float]
    f_hat: np.ndarray
    a: np.ndarray
    sqrt_w: np.ndarray
    chol: np.ndarray
    residual: np.ndarray
    log_marginal_likelihood: float
    iterations: int
    converged: bool
    mean: float = 0.0
    chol_inverse: np.ndarray | None = None


class LaplaceGPC:
    """Gaussian-process classifier (logistic link, Laplace approximation) over (x, y) mm points.

    Kernel ``theta2^2 exp(-|d|^2 / (2 theta1^2))`` with ``K_f = K + nu I``. Newton runs from
    ``f = 0`` (`fit`) or from the previous mode (`add`, which appends points) for at most
    ``max_newton`` iterations, stopping when ``max |f_new - f| < newton_tol``. A solve near a
    previous one (the next theta of a refit, or the same theta after `add`) first takes chord
    steps with that solve's factor, which need no factorization; Newton then usually meets its
    tolerance at its first step.

    Args:
        theta: Initial (length_mm, amplitude); also the fixed value when ``optimize`` is False.
        nu: Jitter added to the kernel diagonal.
        optimize: Fit theta by maximizing the log marginal likelihood (L-BFGS-B on log theta,
            warm-started from the last fit).
        bounds: ((length_lo, length_hi) mm, (amplitude_lo, amplitude_hi)) for the fit.
        max_newton: Newton iteration limit.
        newton_tol: Newton stopping tolerance on the latent mode.
        chunk_bytes: Largest kernel block held in memory while predicting, bytes.
        prior_probability: Presence probability where no data informs the map: the latent
            function gets the constant prior mean m = logit(q) sqrt(1 + pi theta2^2 / 8), so
            that the predictive probability far from every press is q at any theta. None is the
            zero mean (q = 0.5).
        hyperpriors: (length, amplitude) log-normal hyperpriors, each None or (median, sd of
            the log); the fit then maximizes log marginal likelihood + log prior (MAP-II).
        refit_every: With ``optimize``, fit theta at the first refit and at every this many
            after it; the refits in between keep theta (a staged refit).
        grid_precision: ``"double"`` or ``"single"``: the float width of `latent_grid`'s
            variance product. Single halves its time and moves the variance by about 1e-5
            relative (the env's defaults for learning, whose observations are float32 anyway);
            everything else, the mean included, stays double.
        carry_curvature: A refit after `add` searches theta by BFGS steps from the inverse
            Hessian the last search ended with (`quasi_newton`; L-BFGS-B when that declines),
            instead of L-BFGS-B from the identity. About a third fewer evaluations, but local:
            L-BFGS-B's first step, a unit probe along the gradient, now and then lands in a
            higher basin of a bimodal marginal likelihood, which the carried search does not
            leave (benchmarks/refit_replay.py). False keeps the paper's refit.
    """

    def __init__(
        self,
        theta: tuple[float, float] = DEFAULT_THETA,
        nu: float = 1e-5,
        optimize: bool = True,
        bounds: tuple[tuple[float, float], tuple[float, float]] = THETA_BOUNDS,
        max_newton: int = 20,
        newton_tol: float = 1e-9,
        chunk_bytes: int = _DEFAULT_CHUNK_BYTES,
        *,
        prior_probability: float | None = None,
        hyperpriors: tuple[tuple[float, float] | None, tuple[float, float] | None] = (None, None),
        refit_every: int = 1,
        grid_precision: str = "double",
        carry_curvature: bool = False,
    ) -> None:
        if grid_precision not in _GRID_FLOATS:
            raise ConfigurationError(
                f"grid_precision must be double or single, got {grid_precision!r}"
            )
        self.grid_precision = grid_precision
        self.carry_curvature = bool(carry_curvature)
        if isinstance(refit_every, bool) or not isinstance(refit_every, int) or refit_every < 1:
            raise ConfigurationError(f"refit_every must be a positive integer, got {refit_every!r}")
        self.refit_every = refit_every
        self._refits = 0
        self._bounds = _check_bounds(bounds)
        self._theta = _check_theta(theta)
        self._logit_q = None if prior_probability is None else _check_logit(prior_probability)
        self._hyperpriors = tuple(_check_hyperprior(h) for h in hyperpriors)
        if not (math.isfinite(nu) and nu >= 0):
            raise ConfigurationError(f"nu must be a non-negative number, got {nu!r}")
        if max_newton < 1:
            raise ConfigurationError(f"max_newton must be at least 1, got {max_newton!r}")
        if chunk_bytes < 1024:
            raise ConfigurationError(f"chunk_bytes must be at least 1024, got {chunk_bytes!r}")
        self.nu = float(nu)
        self.optimize = bool(optimize)
        self.max_newton = int(max_newton)
        self.newton_tol = float(newton_tol)
        self.chunk_bytes = int(chunk_bytes)
        self._X = np.zeros((0, 2))
        self._y = np.zeros(0)
        self._sq = np.zeros((0, 0))
        self._posterior: Posterior | None = None
        self._last_a: np.ndarray | None = None
        self._last_eval: Posterior | None = None
        # The last Newton solves, newest last: the next solve starts from the one nearest its
        # theta and reuses its Jacobian for chord steps (on the same points or, at the same
        # theta, on the first of them).
        self._solves: list[_Solve] = []
        # With carry_curvature, the theta search's inverse Hessian in log theta at the last
        # fit: the next refit's search starts from it (`quasi_newton`), None before the first.
        self._inverse_hessian: np.ndarray | None = None

    # ------------------------------------------------------------------ state

    @property
    def theta(self) -> tuple[float, float]:
        """Current hyperparameters (length_mm, amplitude)."""
        return self._theta

    @property
    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Bounds of the hyperparameter fit ((length mm), (amplitude))."""
        return self._bounds

    @property
    def n(self) -> int:
        """Number of training points."""
        return int(self._y.size)

    @property
    def X(self) -> np.ndarray:
        """Training points, ``(n, 2)`` mm (read-only view)."""
        view = self._X.view()
        view.flags.writeable = False
        return view

    @property
    def y(self) -> np.ndarray:
        """Training labels in {0, 1}, ``(n,)`` (read-only view)."""
        view = self._y.view()
        view.flags.writeable = False
        return view

    @property
    def posterior(self) -> Posterior | None:
        """The Laplace posterior at `theta`, or None before any data."""
        return self._posterior

    # ------------------------------------------------------------------ fitting

    def fit(self, X: np.ndarray, y: np.ndarray) -> LaplaceGPC:
        """Fit the classifier to points ``X`` (n, 2) mm with labels ``y`` (n,) in {0, 1}.

        Newton starts from ``f = 0``; the hyperparameter search from the current `theta`.

        Returns:
            self.
        """
        X, y = _check_data(X, y)
        self._solves, self._inverse_hessian = [], None
        return self._refit(X, y, np.zeros(X.shape[0]))

    def add(self, X: np.ndarray, y: np.ndarray) -> LaplaceGPC:
        """Append points ``X`` (k, 2) mm with labels ``y`` (k,) and refit, warm-started.

        Newton starts from the current mode's weights ``a`` (``f = K a``) at the old points and
        0 at the new ones: at an unchanged theta that is the old mode at the old points and the
        predictive mean at the new ones, and ``f`` and ``a`` agree, so even the first step can be
        line-searched.

        Returns:
            self.
        """
        X, y = _check_data(X, y)
        start = np.zeros(self.n + X.shape[0])
        if self._posterior is not None:
            start[: self.n] = self._posterior.a
        # Only the new rows and columns of the distances are new (the same numbers as a whole
        # recomputation: each entry is the same two products and a sum).
        old, n = self.n, self.n + X.shape[0]
        grown = np.vstack([self._X, X])
        sq = np.empty((n, n))
        sq[:old, :old] = self._sq
        sq[old:, :] = _sqdist(X, grown)
        sq[:old, old:] = sq[old:, :old].T
        return self._refit(grown, np.concatenate([self._y, y]), start, sq)

    def _refit(
        self, X: np.ndarray, y: np.ndarray, start: np.ndarray, sq: np.ndarray | None = None
    ) -> LaplaceGPC:
        self._X, self._y = X, y
        # Every kernel matrix of this fit is a function of the squared distances.
        self._sq = _sqdist(X, X) if sq is None else sq
        if y.size == 0:
            self._posterior, self._last_a = None, None
            return self
        self._last_a = start
        self._last_eval = None
        if self.optimize and self._refits % self.refit_every == 0:
            self._theta = self._fit_theta()
        self._refits += 1
        last = self._last_eval
        # L-BFGS-B's last evaluation is at the theta it returns: its mode is the posterior there
        # (a fresh Newton solve from that mode would take one more factorization to move f by
        # less than newton_tol).
        if last is not None and last.theta == self._theta:
            self._posterior = last
        else:
            self._posterior = self._laplace(self._theta)
        self._last_eval = None
        return self

    def _fit_theta(self) -> tuple[float, float]:
        lo = np.log([self._bounds[0][0], self._bounds[1][0]])
        hi = np.log([self._bounds[0][1], self._bounds[1][1]])
        start = np.clip(np.log(self._theta), lo, hi)

        def objective(log_theta: np.ndarray) -> tuple[float, np.ndarray]:
            value, grad = self._lml_and_gradient(tuple(np.exp(log_theta)))
            prior, prior_grad = self._log_hyperprior(log_theta)
            value, grad = value + prior, grad + prior_grad
            if not np.isfinite(value) or not np.all(np.isfinite(grad)):
                return 1e25, np.zeros(2)
            return -value, -grad

        if self.carry_curvature and self._inverse_hessian is not None:
            found = quasi_newton.minimize(
                objective, start, self._inverse_hessian, lo, hi, _GTOL, max_evaluations=10
            )
            if found is not None:
                self._inverse_hessian = found.inverse_hessian
                return (float(np.exp(found.x[0])), float(np.exp(found.x[1])))
        result = optimize.minimize(
            objective,
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=list(zip(lo, hi, strict=True)),
            options={"maxiter": 100, "gtol": _GTOL},
        )
        if not np.all(np.isfinite(result.x)):
            log.warning("hyperparameter fit failed (%s); keeping theta", result.message)
            self._inverse_hessian = None
            return self._theta
        if self.carry_curvature:  # L-BFGS-B's curvature pairs start the next refit's search
            self._inverse_hessian = np.asarray(result.hess_inv.todense())
        return (float(np.exp(result.x[0])), float(np.exp(result.x[1])))

    def _log_hyperprior(self, log_theta: np.ndarray) -> tuple[float, np.ndarray]:
        """Log density of the hyperpriors in log theta (up to a constant), and its gradient."""
        value, grad = 0.0, np.zeros(2)
        for j, prior in enumerate(self._hyperpriors):
            if prior is not None:
                median, sd = prior
                z = (log_theta[j] - math.log(median)) / sd
                value -= 0.5 * z * z
                grad[j] = -z / sd
        return value, grad

    def prior_mean(self, theta: tuple[float, float] | None = None) -> float:
        """The latent function's constant prior mean m at ``theta`` (0 without a prior q)."""
        if self._logit_q is None:
            return 0.0
        amplitude = (self._theta if theta is None else theta)[1]
        return self._logit_q * math.sqrt(1.0 + (math.pi / 8.0) * amplitude**2)

    def log_marginal_likelihood(
        self, theta: tuple[float, float] | None = None, eval_gradient: bool = False
    ) -> float | tuple[float, np.ndarray]:
        """Laplace approximation of log p(y | X, theta).

        Args:
            theta: (length_mm, amplitude); the fitted theta when None.
            eval_gradient: Also return the gradient with respect to (log length, log amplitude).

        Returns:
            The log marginal likelihood, and its gradient when ``eval_gradient`` is True.
        """
        if self._y.size == 0:
            raise DataError("log marginal likelihood needs training data; call fit first")
        theta = self._theta if theta is None else _check_theta(theta)
        if eval_gradient:
            return self._lml_and_gradient(theta)
        if theta == self._theta and self._posterior is not None:
            return self._posterior.log_marginal_likelihood
        return self._laplace(theta, remember=False).log_marginal_likelihood

    # ------------------------------------------------------------------ Laplace

    def kernel(self, A: np.ndarray, B: np.ndarray, theta: tuple[float, float]) -> np.ndarray:
        """Squared-exponential kernel block ``(len(A), len(B))`` between (x, y) mm points."""
        length, amplitude = theta
        sq = _sqdist(A, B)
        return amplitude**2 * np.exp(sq * (-0.5 / length**2))

    def _kernel_f(self, theta: tuple[float, float]) -> np.ndarray:
        """The training kernel K_f = K + nu I at ``theta``, built in one buffer."""
        length, amplitude = theta
        scale = -0.5 / length**2
        n = self._sq.shape[0]
        if n < 2 * _KERNEL_BLOCK:
            K = np.multiply(self._sq, scale)
            np.exp(K, out=K)
        else:
            # The squared distances are symmetric to the bit, so the exponentials of one side
            # (block rows from the diagonal on) and their mirror are the whole matrix: a quarter
            # of the time less at n = 450, the same floats.
            K = np.empty_like(self._sq)
            for start in range(0, n, _KERNEL_BLOCK):
                stop = min(n, start + _KERNEL_BLOCK)
                rows = K[start:stop, start:]
                np.multiply(self._sq[start:stop, start:], scale, out=rows)
                np.exp(rows, out=rows)
                K[stop:, start:stop] = K[start:stop, stop:].T
        K *= amplitude**2
        K.flat[:: K.shape[0] + 1] += self.nu
        return K

    def _laplace(
        self, theta: tuple[float, float], remember: bool = True, K: np.ndarray | None = None
    ) -> Posterior:
        """Find the posterior mode at ``theta`` by Newton's method (R&W Algorithm 3.1).

        A step that would lower the Laplace objective is halved until it does not (R&W 3.4.1
        suggest this safeguard): a full Newton step can overshoot when the kernel is large and
        nearly singular, and the iterates then run off to |f| in the thousands where W underflows.
        ``K`` is K_f at ``theta`` when the caller has it already.
        """
        if K is None:
            K = self._kernel_f(theta)
        y, m = self._y, self.prior_mean(theta)
        a = self._last_a if self._last_a is not None else np.zeros(y.size)
        near = _nearest(self._solves, theta, y.size)
        if near is not None and near.a.size == y.size:
            a = near.a
        f = K @ a
        objective = _psi(a, f, y, m)
        if near is not None and near.a.size < y.size:
            near = _grown(near, K, _sigma(f, m)) if near.theta == theta else None
        if near is not None:
            a, f, objective = _chord(a, f, objective, K, y, m, near, self.newton_tol)
        converged, iterations = False, 0
        for iterations in range(1, self.max_newton + 1):  # noqa: B007 - used after the loop
            pi = _sigma(f, m)
            w = pi * (1.0 - pi)
            sqrt_w = np.sqrt(w)
            chol = _chol_b(K, sqrt_w)
            b = w * f + (y - pi)
            a_step = b - sqrt_w * _cho_solve(chol, sqrt_w * (K @ b))
            f_step = K @ a_step
            a_new, f_new, new_objective, full = _backtrack(a, f, objective, a_step, f_step, y, m)
            step = float(np.max(np.abs(f_new - f)))
            a, f, objective = a_new, f_new, new_objective
            if full and step < self.newton_tol:
                converged = True
                break
        if not converged:
            # W and its factor belong to the previous iterate; bring them to the last one.
            log.debug("Newton stopped after %d iterations at theta=%s", iterations, theta)
            pi = _sigma(f, m)
            sqrt_w = np.sqrt(pi * (1.0 - pi))
            chol = _chol_b(K, sqrt_w)
        # On convergence W and B are those of the iterate before f_hat, |df| < newton_tol away.
        lml = objective - float(np.sum(np.log(np.diag(chol))))
        if remember:
            self._last_a = a
            self._solves = [*self._solves[-(_SOLVES_KEPT - 1) :], _Solve(theta, K, sqrt_w, chol, a)]
        residual = y - _sigma(f, m)
        return Posterior(theta, f, a, sqrt_w, chol, residual, lml, iterations, converged, m)

    def _lml_and_gradient(self, theta: tuple[float, float]) -> tuple[float, np.ndarray]:
        """Log marginal likelihood and its gradient in log theta (R&W Algorithm 5.1).

        Every term is written with B^-1 (one potri on the mode's factor) rather than with
        R = W^1/2 B^-1 W^1/2 and the product K R, which cost two n^3 matrix products more:
        with S = W^1/2, S K_f S = B - I gives ``(K^-1 + W)^-1 = S^-1 (I - B^-1) S^-1`` and
        ``tr(R K_f) = n - tr(B^-1)``, and the rest are matrix-vector products.
        """
        K = self._kernel_f(theta)  # once: the mode and the gradient share it
        post = self._laplace(theta, K=K)
        inverse = _tri_inverse(post.chol)  # L^-1, kept: the predictions at this theta need it
        post = replace(post, chol_inverse=inverse)
        self._last_eval = post
        length, _ = theta
        n, nu = self._y.size, self.nu
        sqrt_w = post.sqrt_w
        w = sqrt_w * sqrt_w
        lower = _lauum(inverse)  # B^-1 = L^-T L^-1 on and below the diagonal, 0 above
        diagonal = lower.diagonal()
        pi = _sigma(post.f_hat, post.mean)
        dlogp = self._y - pi
        # d log q / d f_hat = -1/2 diag((K^-1 + W)^-1) dW/df with dW/df = W (1 - 2 pi): the W of
        # the inverse cancels, so a W that underflows divides nothing. R&W print eq. 5.23 with
        # the third derivative of log p in place of dW/df = -(that derivative), which flips the
        # sign.
        s2 = -0.5 * (1.0 - diagonal) * (1.0 - 2.0 * pi)
        a = post.a
        # d K / d log length = (K_f o D) / length^2, D the squared distances: 0 on the diagonal,
        # where nu is, so K_f serves.
        G = K * self._sq
        g_a, g_dlogp = (G @ np.column_stack([a, dlogp])).T
        # tr(R G) = sum_ij s_i s_j B^-1_ij G_ij: G's diagonal is 0 and B^-1 is held on one side
        # of it, so the sum is twice that side's (C order: the transpose holds it above).
        G *= lower.T
        trace_length = 2.0 * float(sqrt_w @ (G @ sqrt_w))
        # d K / d log amplitude = 2 (K_f - nu I): tr(R K_f) = n - tr(B^-1), a' K_f a = a' f.
        trace_amplitude = 2.0 * (n - float(np.sum(diagonal)) - nu * float(w @ diagonal))
        quad_amplitude = 2.0 * (float(a @ post.f_hat) - nu * float(a @ a))
        inv_l2 = 1.0 / length**2
        columns = [g_dlogp * inv_l2, 2.0 * (K @ dlogp - nu * dlogp)]  # d K_j / d log theta_j dlogp
        if self._logit_q is not None:
            columns.append(K @ w)
        b = np.column_stack(columns)
        # s3 = b - K R b, R b = S B^-1 S b from B^-1's lower triangle (symm).
        r_b = sqrt_w[:, None] * blas.dsymm(1.0, lower, sqrt_w[:, None] * b, lower=1)
        s3 = b - K @ r_b
        grad = np.array(
            [
                0.5 * (float(a @ g_a) - trace_length) * inv_l2 + float(s2 @ s3[:, 0]),
                0.5 * (quad_amplitude - trace_amplitude) + float(s2 @ s3[:, 1]),
            ]
        )
        if self._logit_q is not None:
            # The mean moves with the amplitude: add dZ/dm dm/dlog(amplitude). At the mode
            # df/dm = -(K^-1 + W)^-1 W 1, so dZ/dm = 1'(y - pi) + s2'(1 - (I - K R) K W 1).
            dz_dm = float(np.sum(dlogp)) + float(s2 @ (1.0 - s3[:, 2]))
            amp2 = theta[1] ** 2
            dm_dlog_amplitude = (
                self._logit_q * (math.pi / 8.0) * amp2 / math.sqrt(1.0 + (math.pi / 8.0) * amp2)
            )
            grad[1] += dz_dm * dm_dlog_amplitude
        return post.log_marginal_likelihood, grad

    # ------------------------------------------------------------------ prediction

    def latent(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predictive latent mean and variance at points ``Xs`` (m, 2) mm.

        Returns:
            ``(mu, Sigma)``, each ``(m,)``; with no data, the prior ``(m, theta2^2)``.
        """
        Xs = _check_points(Xs, "prediction points")
        mean, var = np.empty(Xs.shape[0]), np.empty(Xs.shape[0])
        for rows in self._chunks(Xs.shape[0]):
            mean[rows], var[rows] = self._latent_block(self.kernel(self._X, Xs[rows], self._theta))
        return mean, var

    def latent_grid(self, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
        """Predictive latent mean and variance over a grid, each ``(ny, nx)``.

        Same values as `latent` on ``grid.points()`` (the variance to about 1e-5 relative with
        ``grid_precision="single"``), faster and in little memory: the kernel
        separates along x and y, so the mean is one ``(ny, n) @ (n, nx)`` product and the
        variance of a block of grid rows one triangular product ``L^-1 (W^1/2 k)`` whose right
        side is built from the x and y factors; no block larger than ``chunk_bytes`` is formed.
        """
        length, amplitude = self._theta
        if self._posterior is None:
            return np.full(grid.shape, self.prior_mean()), np.full(grid.shape, amplitude**2)
        post = self._posterior
        amp2 = amplitude**2
        ex = np.exp(-0.5 * ((self._X[:, 0:1] - grid.xs[None, :]) / length) ** 2)
        ey = np.exp(-0.5 * ((self._X[:, 1:2] - grid.ys[None, :]) / length) ** 2)
        mean = amp2 * ((ey * post.residual[:, None]).T @ ex)
        if post.mean:
            mean += post.mean
        # v(x, y) = amp2 L^-1 (W^1/2 ex(x) ey(y)): one lower-triangular product (trmm, half a
        # GEMM's work) per block of grid rows, L^-1 from the posterior (the gradient's potri has
        # it) or one trtri here.
        inverse = post.chol_inverse if post.chol_inverse is not None else _tri_inverse(post.chol)
        floats, trmm = _GRID_FLOATS[self.grid_precision]
        inverse = inverse.astype(floats, order="F", copy=False)
        folded_y = (ey * post.sqrt_w[:, None]).astype(floats, copy=False)
        ex = ex.astype(floats, copy=False)
        ny, nx = grid.shape
        rows = max(1, self._chunk_size() // nx)
        var = np.empty(grid.shape)
        for start in range(0, ny, rows):
            block = slice(start, min(ny, start + rows))
            # (n, rows * nx) in C order, whose transpose is the Fortran array BLAS takes.
            right = (folded_y[:, block, None] * ex[:, None, :]).reshape(self.n, -1)
            v_t = trmm(amp2, inverse, right.T, side=1, lower=1, trans_a=1, overwrite_b=1)
            var[block] = (amp2 - np.einsum("ij,ij->i", v_t, v_t)).reshape(-1, nx)
        return mean, np.maximum(var, 0.0)

    def _latent_block(self, k_star: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        prior_var = self._theta[1] ** 2
        if self._posterior is None:
            m = k_star.shape[1]
            return np.full(m, self.prior_mean()), np.full(m, prior_var)
        post = self._posterior
        mean = k_star.T @ post.residual
        if post.mean:
            mean += post.mean
        v = linalg.solve_triangular(post.chol, post.sqrt_w[:, None] * k_star, lower=True)
        var = prior_var - np.einsum("ij,ij->j", v, v)
        return mean, np.maximum(var, 0.0)

    def proba(self, Xs: np.ndarray) -> np.ndarray:
        """Probability of presence at ``Xs`` (m, 2) mm: sigma(mu / sqrt(1 + pi Sigma / 8))."""
        return probit_average(*self.latent(Xs))

    def _chunk_size(self) -> int:
        return max(1, self.chunk_bytes // (8 * max(self.n, 1)))

    def _chunks(self, m: int) -> list[slice]:
        size = self._chunk_size()
        return [slice(start, min(m, start + size)) for start in range(0, m, size)]


def probit_average(mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Approximate E[sigma(f)] for f ~ N(mean, var): sigma(mean / sqrt(1 + pi var / 8))."""
    return expit(mean / np.sqrt(1.0 + (math.pi / 8.0) * var))


def _sqdist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    # Two coordinates only: explicit differences are exact and as fast as the GEMM expansion.
    dx = A[:, 0:1] - B[None, :, 0]
    dy = A[:, 1:2] - B[None, :, 1]
    return dx * dx + dy * dy


def _sigma(f: np.ndarray, m: float) -> np.ndarray:
    """sigma(m + f): the likelihood's probability at latent f about the prior mean m."""
    return expit(f + m) if m else expit(f)


def _psi(a: np.ndarray, f: np.ndarray, y: np.ndarray, m: float = 0.0) -> float:
    """The Laplace objective -1/2 f^T K^-1 f + log p(y | m + f), with ``f = K a``."""
    g = f + m if m else f
    return -0.5 * float(a @ f) + float(np.sum(log_expit(np.where(y > 0, g, -g))))


_MAX_HALVINGS = 30
_MAX_CHORD_STEPS = 12
_SOLVES_KEPT = 2  # an L-BFGS-B line search that probes far comes back near the one before


@dataclass(frozen=True, eq=False)
class _Solve:
    """A Newton solve's end: theta, K_f, W^1/2 and B's factor there, and the mode's ``a``."""

    theta: tuple[float, float]
    K: np.ndarray
    sqrt_w: np.ndarray
    chol: np.ndarray
    a: np.ndarray


def _nearest(solves: list[_Solve], theta: tuple[float, float], n: int) -> _Solve | None:
    """The kept solve to start a solve on ``n`` points at ``theta`` from.

    The newest when it has fewer points (the data grew since); else the one on ``n`` points
    nearest ``theta`` in log theta, the newest on a tie.
    """
    if solves and solves[-1].a.size < n:
        return solves[-1]
    same = [solve for solve in solves if solve.a.size == n]
    if not same:
        return None
    target = np.log(theta)
    distance = [float(np.max(np.abs(np.log(solve.theta) - target))) for solve in same]
    return same[len(same) - 1 - int(np.argmin(distance[::-1]))]


def _grown(solve: _Solve, K: np.ndarray, pi: np.ndarray) -> _Solve | None:
    """A solve's Jacobian on the points it had, extended to the points added since.

    At the same theta the old K_f is the leading block of the new one, so B's factor grows by
    its new rows alone (one triangular solve and a small factorization, O(n^2 k)), with W at the
    new points from the warm start's ``pi``. None if the new block does not factor (rounding
    on a nearly singular B): the solve then starts without chord steps.
    """
    s_old, chol_old = solve.sqrt_w, solve.chol
    old, n = s_old.size, K.shape[0]
    s_new = np.sqrt(pi[old:] * (1.0 - pi[old:]))
    cross = s_new[:, None] * K[old:, :old] * s_old[None, :]  # B_21, (k, old)
    lower_21 = linalg.solve_triangular(chol_old, cross.T, lower=True, check_finite=False).T
    block = s_new[:, None] * K[old:, old:] * s_new[None, :] - lower_21 @ lower_21.T
    block.flat[:: n - old + 1] += 1.0
    chol = np.zeros((n, n), order="F")
    chol[:old, :old] = chol_old
    chol[old:, :old] = lower_21
    try:
        chol[old:, old:] = np.linalg.cholesky(block)
    except np.linalg.LinAlgError:
        return None
    return _Solve(solve.theta, K, np.concatenate([s_old, s_new]), chol, solve.a)


def _chord(
    a: np.ndarray,
    f: np.ndarray,
    objective: float,
    K: np.ndarray,
    y: np.ndarray,
    m: float,
    jacobian: _Solve,
    tol: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Bring the warm start near the mode at K with the previous solve's Jacobian (chord steps).

    The mode solves ``a = y - sigma(m + K a)``; Newton's Jacobian there is ``I + W K``, whose
    inverse ``I - S B^-1 S K`` (S = W^1/2) the previous solve factored at a nearby theta. Each
    step reuses that factor (matrix-vector work, no factorization) and contracts the error by
    about the relative change of K and W since then, so between the close thetas of one refit a
    few steps leave the mode within a fraction of ``tol``, and Newton's first step then meets
    its tolerance: one factorization instead of three or four. The steps stop when they stop
    contracting; a start they did not improve is returned unchanged.
    """
    K_old, s_old, chol_old = jacobian.K, jacobian.sqrt_w, jacobian.chol
    start = a, f, objective
    previous = math.inf
    for _ in range(_MAX_CHORD_STEPS):
        residual = a - (y - _sigma(f, m))
        delta = residual - s_old * _cho_solve(chol_old, s_old * (K_old @ residual))
        a_new = a - delta
        f_new = K @ a_new
        step = float(np.max(np.abs(f_new - f)))
        if not step < 0.5 * previous:
            break  # not contracting: the thetas are too far apart for the old Jacobian
        a, f = a_new, f_new
        rate = step / previous if previous < math.inf else 0.5
        # A contraction by ``rate`` leaves about step * rate / (1 - rate) to go.
        if step * rate < 0.05 * tol * (1.0 - rate):
            break
        previous = step
    if a is start[0]:
        return start
    objective = _psi(a, f, y, m)
    if not objective >= start[2]:
        return start
    return a, f, objective


def _backtrack(
    a: np.ndarray,
    f: np.ndarray,
    objective: float,
    a_step: np.ndarray,
    f_step: np.ndarray,
    y: np.ndarray,
    m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """Move from (a, f) towards the Newton point, halving until the objective does not drop.

    Returns the new (a, f), its objective, and whether the full Newton step was taken.
    """
    new_objective = _psi(a_step, f_step, y, m)
    # Near the optimum rounding can make a true ascent step look like a tiny drop: tolerate it.
    floor = objective - 1e-10 * (1.0 + abs(objective))
    t = 1.0
    while not new_objective >= floor and t > 2.0**-_MAX_HALVINGS:
        t *= 0.5
        a_step, f_step = 0.5 * (a + a_step), 0.5 * (f + f_step)
        new_objective = _psi(a_step, f_step, y, m)
    return a_step, f_step, new_objective, t == 1.0


def _tri_inverse(chol: np.ndarray) -> np.ndarray:
    """Inverse of a lower Cholesky factor (LAPACK trtri), lower triangular, 0 above.

    ``chol``'s upper triangle must be zero, as `_chol_b` leaves it.
    """
    inverse, info = lapack.dtrtri(chol, lower=1)
    if info != 0:
        raise DataError(f"singular Cholesky factor (trtri info {info})")
    return inverse


def _lauum(inverse: np.ndarray) -> np.ndarray:
    """``inverse.T @ inverse`` for a lower-triangular ``inverse`` (LAPACK lauum), lower half.

    With ``inverse = L^-1`` that is ``(L L^T)^-1``, as potri computes it (trtri then lauum):
    Fortran order, on and below the diagonal, 0 above.
    """
    product, info = lapack.dlauum(inverse, lower=1)
    if info != 0:
        raise DataError(f"bad argument {-info} to lauum")
    return product


def _chol_b(K: np.ndarray, sqrt_w: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of ``B = I + W^1/2 K W^1/2`` for a symmetric ``K``."""
    # (s_i K_ij) s_j with s = sqrt_w, in Fortran order: potrf then factors it in place, no copy.
    # K is symmetric, so the transpose of (K_ij s_j) s_i in C order is that matrix, built with
    # the same products and read in memory order (writing C into Fortran order costs as much).
    B = np.multiply(K, sqrt_w[None, :])
    B *= sqrt_w[:, None]
    B = B.T
    B.flat[:: B.shape[0] + 1] += 1.0
    # LAPACK's potrf as scipy.linalg.cholesky calls it (the same factor), without the wrapper's
    # checks, which cost as much as the factorization at the sizes of an episode.
    chol, info = lapack.dpotrf(B, lower=1, clean=1, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError(
            f"B = I + W^1/2 K W^1/2 is not positive definite (potrf {info})"
        )
    return chol


def _cho_solve(chol: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``chol @ chol.T x = b`` (LAPACK potrs, as scipy.linalg.cho_solve calls it)."""
    x, info = lapack.dpotrs(chol, b, lower=1)
    if info != 0:
        raise DataError(f"bad argument {-info} to potrs")
    return x


def _check_points(X: np.ndarray, what: str) -> np.ndarray:
    try:
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as error:
        raise DataError(f"{what} must be numbers: {error}") from None
    if X.ndim == 1 and X.size == 0:
        X = X.reshape(0, 2)
    if X.ndim != 2 or X.shape[1] != 2:
        raise DataError(f"{what} must be an (n, 2) array of (x, y) mm, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise DataError(f"{what} contain NaN or inf")
    return X


def _check_data(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X = _check_points(X, "training points")
    labels = np.asarray(y)
    if labels.ndim != 1 or labels.shape[0] != X.shape[0]:
        raise DataError(
            f"labels must be a 1-D array with one label per point: {labels.shape} labels "
            f"for {X.shape[0]} points"
        )
    if labels.size and not np.all((labels == 0) | (labels == 1)):
        bad = sorted({str(v) for v in labels[(labels != 0) & (labels != 1)].tolist()})[:5]
        raise DataError(f"labels must be 0 or 1, got {', '.join(bad)}")
    return X.copy(), labels.astype(float)


def _check_theta(theta: tuple[float, float]) -> tuple[float, float]:
    values = tuple(float(v) for v in theta)
    if len(values) != 2 or not all(math.isfinite(v) and v > 0 for v in values):
        raise ConfigurationError(f"theta must be (length_mm, amplitude) > 0, got {theta!r}")
    return values[0], values[1]


def _check_bounds(
    bounds: tuple[tuple[float, float], tuple[float, float]],
) -> tuple[tuple[float, float], tuple[float, float]]:
    try:
        (l_lo, l_hi), (a_lo, a_hi) = ((float(lo), float(hi)) for lo, hi in bounds)
    except (TypeError, ValueError):
        raise ConfigurationError(f"bounds must be ((lo, hi), (lo, hi)), got {bounds!r}") from None
    for name, lo, hi in (("length", l_lo, l_hi), ("amplitude", a_lo, a_hi)):
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ConfigurationError(f"{name} bounds must satisfy 0 < lo <= hi, got ({lo}, {hi})")
    return (l_lo, l_hi), (a_lo, a_hi)


def _check_logit(probability: float) -> float:
    if not (isinstance(probability, int | float) and 0.0 < probability < 1.0):
        raise ConfigurationError(
            f"prior_probability must be a number strictly between 0 and 1, got {probability!r}"
        )
    return math.log(probability / (1.0 - probability))


def _check_hyperprior(prior: tuple[float, float] | None) -> tuple[float, float] | None:
    if prior is None:
        return None
    try:
        median, sd = (float(v) for v in prior)
    except (TypeError, ValueError):
        raise ConfigurationError(
            f"a hyperprior is (median, sd of the log), got {prior!r}"
        ) from None
    if not (math.isfinite(median) and median > 0 and math.isfinite(sd) and sd > 0):
        raise ConfigurationError(f"a hyperprior needs median > 0 and sd > 0, got {prior!r}")
    return median, sd
