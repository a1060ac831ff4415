import math

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.special import expit
from sklearn.gaussian_process import GaussianProcessClassifier
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from palpate.explore import ConfigurationError, DataError, Workspace
from palpate.explore.method.gp import GPParams, LaplaceGPC, probit_average

THETA = (20.0, 3.0)


def _data(seed=1, n=40):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 100, (n, 2))
    y = (np.hypot(X[:, 0] - 50, X[:, 1] - 50) < 25).astype(int)
    return X, y


def _sklearn(X, y, theta, fixed=True, optimize=False):
    """sklearn's GPC with our kernel: theta2^2 * RBF(theta1) + nu (fixed)."""
    bounds = "fixed" if fixed else None
    kernel = ConstantKernel(theta[1] ** 2, bounds or (0.25, 400.0)) * RBF(
        theta[0], bounds or (5.0, 100.0)
    ) + WhiteKernel(1e-5, "fixed")
    return GaussianProcessClassifier(kernel=kernel, optimizer="fmin_l_bfgs_b" if optimize else None)


def test_mode_and_log_marginal_likelihood_match_sklearn():
    X, y = _data()
    ours = LaplaceGPC(theta=THETA, optimize=False).fit(X, y)
    ref = _sklearn(X, y, THETA).fit(X, y).base_estimator_
    np.testing.assert_allclose(ours.posterior.f_hat, ref.f_cached, atol=1e-8)
    assert ours.log_marginal_likelihood() == pytest.approx(
        ref.log_marginal_likelihood_value_, abs=1e-8
    )


def test_latent_mean_and_variance_match_sklearn():
    X, y = _data()
    ours = LaplaceGPC(theta=THETA, optimize=False).fit(X, y)
    ref = _sklearn(X, y, THETA).fit(X, y).base_estimator_
    Xs = np.random.default_rng(2).uniform(-20, 120, (300, 2))
    k_star = ref.kernel_(ref.X_train_, Xs)
    mean_ref = k_star.T @ (ref.y_train_ - ref.pi_)
    v = np.linalg.solve(ref.L_, ref.W_sr_[:, None] * k_star)
    # sklearn's test-point variance includes the WhiteKernel's nu; ours is theta2^2 there.
    var_ref = ref.kernel_.diag(Xs) - 1e-5 - np.einsum("ij,ij->j", v, v)
    mean, var = ours.latent(Xs)
    np.testing.assert_allclose(mean, mean_ref, atol=1e-9)
    np.testing.assert_allclose(var, var_ref, atol=1e-9)


def test_gradient_matches_finite_differences_and_sklearn():
    X, y = _data(seed=4, n=30)
    gp = LaplaceGPC(theta=THETA, optimize=False).fit(X, y)
    for theta in [(20.0, 3.0), (8.0, 12.0), (60.0, 0.8)]:
        value, grad = gp.log_marginal_likelihood(theta, eval_gradient=True)
        h = 1e-5
        fd = []
        for j in range(2):
            step = np.zeros(2)
            step[j] = h
            up = gp.log_marginal_likelihood(tuple(np.exp(np.log(theta) + step)))
            down = gp.log_marginal_likelihood(tuple(np.exp(np.log(theta) - step)))
            fd.append((up - down) / (2 * h))
        np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6)
        ref = _sklearn(X, y, theta, fixed=False).fit(X, y).base_estimator_
        ref_value, ref_grad = ref.log_marginal_likelihood(
            np.log([theta[1] ** 2, theta[0]]), eval_gradient=True
        )
        assert value == pytest.approx(ref_value, abs=1e-7)
        # sklearn differentiates in (log theta2^2, log theta1).
        np.testing.assert_allclose([grad[1] / 2, grad[0]], ref_grad, rtol=1e-6, atol=1e-8)


def test_fitted_theta_maximizes_the_bounded_marginal_likelihood_like_sklearn():
    rng = np.random.default_rng(7)
    X = rng.uniform(0, 100, (80, 2))
    y = (np.sin(X[:, 0] / 15) + rng.normal(0, 0.8, 80) > 0).astype(int)  # overlapping classes
    ours = LaplaceGPC(theta=(30.0, 2.0)).fit(X, y)
    ref = _sklearn(X, y, (30.0, 2.0), fixed=False, optimize=True).fit(X, y).base_estimator_
    assert 5.0 < ours.theta[0] < 100.0 and 0.5 < ours.theta[1] < 20.0  # an interior optimum
    assert ours.log_marginal_likelihood() == pytest.approx(
        ref.log_marginal_likelihood_value_, abs=1e-4
    )
    (lo_l, hi_l), (lo_a, hi_a) = ours.bounds
    assert lo_l <= ours.theta[0] <= hi_l and lo_a <= ours.theta[1] <= hi_a


def test_amplitude_stays_inside_its_bound_on_separable_data():
    X, y = _data()
    gp = LaplaceGPC().fit(X, y)
    assert gp.theta[1] <= 20.0 + 1e-9


def test_probit_average_approximates_the_logistic_gaussian_integral():
    for mean, var in [(0.0, 1.0), (1.5, 4.0), (-3.0, 9.0), (4.0, 0.1), (0.7, 225.0)]:
        sd = math.sqrt(var)
        density = stats.norm(mean, sd).pdf
        exact, _ = integrate.quad(
            lambda f, pdf=density: expit(f) * pdf(f), mean - 12 * sd, mean + 12 * sd
        )
        # The probit approximation of the logistic is good to about 0.02 in probability.
        assert probit_average(np.array([mean]), np.array([var]))[0] == pytest.approx(
            exact, abs=0.02
        )


def test_no_data_gives_the_prior():
    gp = LaplaceGPC(theta=(30.0, 15.0)).fit(np.zeros((0, 2)), np.zeros(0))
    mean, var = gp.latent(np.array([[10.0, 10.0], [50.0, 20.0]]))
    np.testing.assert_array_equal(mean, 0.0)
    np.testing.assert_array_equal(var, 225.0)
    np.testing.assert_array_equal(gp.proba(np.array([[1.0, 2.0]])), 0.5)
    grid = Workspace().grid(10.0)
    p_mean, p_var = gp.latent_grid(grid)
    assert p_mean.shape == grid.shape and np.all(p_var == 225.0)


@pytest.mark.parametrize(
    "X, y",
    [
        (np.array([[10.0, 10.0]]), np.array([1])),
        (np.array([[10.0, 10.0]]), np.array([0])),
        (np.array([[10.0, 10.0], [30.0, 40.0], [60.0, 20.0]]), np.array([0, 0, 0])),
        (np.array([[10.0, 10.0], [30.0, 40.0], [60.0, 20.0]]), np.array([1, 1, 1])),
        (
            np.array([[10.0, 10.0], [10.0, 10.0], [10.0, 10.0], [50.0, 50.0]]),
            np.array([1, 1, 0, 0]),
        ),
    ],
    ids=["n1-positive", "n1-negative", "all-zero", "all-one", "duplicates"],
)
def test_edge_cases_fit_and_predict_finite(X, y):
    gp = LaplaceGPC().fit(X, y)
    p = gp.proba(np.array([[10.0, 10.0], [200.0, 80.0]]))
    _, var = gp.latent(np.array([[10.0, 10.0], [200.0, 80.0]]))
    assert np.all(np.isfinite(p)) and np.all((p > 0) & (p < 1))
    assert np.all(var >= 0) and var[0] < var[1]
    if y.min() == y.max() == 1:
        assert p[0] > 0.5
    if y.max() == 0:
        assert p[0] < 0.5


def test_duplicates_match_sklearn():
    X = np.array([[10.0, 10.0], [10.0, 10.0], [12.0, 11.0], [50.0, 50.0], [52.0, 49.0]])
    y = np.array([1, 1, 1, 0, 0])
    ours = LaplaceGPC(theta=THETA, optimize=False).fit(X, y)
    ref = _sklearn(X, y, THETA).fit(X, y).base_estimator_
    assert ours.log_marginal_likelihood() == pytest.approx(
        ref.log_marginal_likelihood_value_, abs=1e-7
    )


def test_warm_started_refit_matches_a_cold_fit():
    X, y = _data(seed=3, n=50)
    warm = LaplaceGPC().fit(X[:10], y[:10])
    for lo, hi in ((10, 20), (20, 35), (35, 50)):
        warm.add(X[lo:hi], y[lo:hi])
    np.testing.assert_array_equal(warm.X, X)
    cold = LaplaceGPC(theta=warm.theta, optimize=False).fit(X, y)
    np.testing.assert_allclose(warm.posterior.f_hat, cold.posterior.f_hat, atol=1e-7)


def test_add_starts_newton_from_the_previous_mode_and_fit_from_zero():
    X, y = _data(seed=3, n=40)
    warm = LaplaceGPC(theta=THETA, optimize=False).fit(X[:39], y[:39]).add(X[39:], y[39:])
    cold = LaplaceGPC(theta=THETA, optimize=False).fit(X[:39], y[:39]).fit(X, y)
    # One new point barely moves the mode: the warm start needs fewer Newton steps.
    assert warm.posterior.iterations < cold.posterior.iterations
    np.testing.assert_allclose(warm.posterior.f_hat, cold.posterior.f_hat, atol=1e-7)


def test_chunked_and_grid_predictions_equal_the_direct_ones():
    X, y = _data(seed=5, n=30)
    big = LaplaceGPC(theta=THETA, optimize=False).fit(X, y)
    small = LaplaceGPC(theta=THETA, optimize=False, chunk_bytes=4096).fit(X, y)
    grid = Workspace(0, 120, 0, 100).grid(3.0)
    points = grid.points()
    mean, var = big.latent(points)
    mean_c, var_c = small.latent(points)
    np.testing.assert_allclose(mean_c, mean, atol=1e-12)
    np.testing.assert_allclose(var_c, var, atol=1e-12)
    g_mean, g_var = small.latent_grid(grid)
    np.testing.assert_allclose(g_mean.ravel(), mean, atol=1e-10)
    np.testing.assert_allclose(g_var.ravel(), var, atol=1e-10)


@pytest.mark.parametrize("chunk_bytes", [4096, 2**25])
def test_single_precision_grid_variance_stays_within_float32_of_the_double(chunk_bytes):
    X, y = _data(seed=6, n=60)
    double = LaplaceGPC(theta=THETA, optimize=False).fit(X, y)
    single = LaplaceGPC(
        theta=THETA, optimize=False, chunk_bytes=chunk_bytes, grid_precision="single"
    ).fit(X, y)
    grid = Workspace(0, 120, 0, 100).grid(2.5)
    mean, var = double.latent_grid(grid)
    s_mean, s_var = single.latent_grid(grid)
    np.testing.assert_array_equal(s_mean, mean)  # the mean stays double
    np.testing.assert_allclose(s_var, var, rtol=1e-4, atol=1e-5 * THETA[1] ** 2)
    assert not np.array_equal(s_var, var)  # the product did run in single precision
    assert s_var.dtype == np.float64


def test_grid_precision_must_be_double_or_single():
    with pytest.raises(ConfigurationError, match="grid_precision"):
        LaplaceGPC(grid_precision="half")
    assert GPParams(grid_precision="single").build().grid_precision == "single"


def test_chunk_size_bounds_the_kernel_block():
    gp = LaplaceGPC(chunk_bytes=2**20)
    X, y = _data(n=64)
    gp.fit(X, y)
    assert gp._chunk_size() * 8 * gp.n <= 2**20


@pytest.mark.parametrize(
    "X, y, message",
    [
        (np.array([[np.nan, 1.0]]), np.array([1]), "NaN or inf"),
        (np.array([[np.inf, 1.0]]), np.array([1]), "NaN or inf"),
        (np.array([1.0, 2.0, 3.0]), np.array([1, 0, 1]), r"\(n, 2\)"),
        (np.array([[1.0, 2.0]]), np.array([2]), "labels must be 0 or 1"),
        (np.array([[1.0, 2.0]]), np.array([0.5]), "labels must be 0 or 1"),
        (np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([1]), "one label per point"),
    ],
)
def test_bad_training_data_is_a_data_error(X, y, message):
    with pytest.raises(DataError, match=message):
        LaplaceGPC().fit(X, y)


def test_bad_prediction_points_and_settings():
    gp = LaplaceGPC().fit(*_data(n=10))
    with pytest.raises(DataError, match="prediction points"):
        gp.latent(np.array([[1.0, np.nan]]))
    with pytest.raises(ConfigurationError, match="theta"):
        LaplaceGPC(theta=(0.0, 1.0))
    with pytest.raises(ConfigurationError, match="bounds"):
        LaplaceGPC(bounds=((10.0, 5.0), (1.0, 2.0)))
    with pytest.raises(DataError, match="call fit"):
        LaplaceGPC().log_marginal_likelihood()


def test_gp_params_build():
    gp = GPParams(theta=(10.0, 2.0), optimize=False).build()
    assert gp.theta == (10.0, 2.0) and not gp.optimize
    assert not GPParams().build().carry_curvature  # the paper's refit: L-BFGS-B every time
    X, y = _data(seed=2, n=30)
    carried = GPParams(carry_curvature=True).build().fit(X[:29], y[:29])
    assert carried.carry_curvature and carried._inverse_hessian is not None
    assert GPParams().build().fit(X, y)._inverse_hessian is None  # nothing kept without it


# An episode's training set at which an undamped warm-started Newton ran off to |f| ~ 2700
# (theta at its bounds, a large and nearly singular kernel): the step must be line-searched.
HARD_X = np.array(
    [
        [238.602, 48.916],
        [230.486, 49.229],
        [83.524, 17.807],
        [158.524, 78.074],
        [8.524, 57.985],
        [273.782, 25.389],
        [272.976, 32.653],
        [121.024, 88.118],
        [196.024, 37.896],
        [46.024, 7.763],
        [300.0, 82.5],
        [132.5, 0.0],
        [90.0, 72.5],
        [77.5, 42.5],
        [102.951, 23.849],
    ]
)
HARD_Y = np.array([1, 1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 1])


def test_warm_started_newton_does_not_run_away_on_a_large_kernel():
    theta = (81.58, 20.0)
    warm = LaplaceGPC(theta=theta, optimize=False).fit(HARD_X[:14], HARD_Y[:14])
    warm.add(HARD_X[14:], HARD_Y[14:])
    cold = LaplaceGPC(theta=theta, optimize=False).fit(HARD_X, HARD_Y)
    assert warm.posterior.converged and cold.posterior.converged
    np.testing.assert_allclose(warm.posterior.f_hat, cold.posterior.f_hat, atol=1e-7)
    fitted = LaplaceGPC().fit(HARD_X[:14], HARD_Y[:14]).add(HARD_X[14:], HARD_Y[14:])
    assert fitted.posterior.converged and np.abs(fitted.posterior.f_hat).max() < 50


def test_the_mode_maximizes_the_laplace_objective_like_scipy():
    from scipy.optimize import minimize
    from scipy.special import log_expit

    theta = (81.58, 20.0)
    gp = LaplaceGPC(theta=theta, optimize=False).fit(HARD_X, HARD_Y)
    K = gp.kernel(HARD_X, HARD_X, theta) + 1e-5 * np.eye(len(HARD_Y))
    signs = np.where(HARD_Y > 0, 1.0, -1.0)

    def negative_psi(a):  # in f = K a, so no K^-1 is needed
        f = K @ a
        return 0.5 * a @ f - np.sum(log_expit(signs * f)), K @ (a - (HARD_Y - expit(f)))

    reference = minimize(
        negative_psi,
        np.zeros(len(HARD_Y)),
        jac=True,
        method="BFGS",
        options={"gtol": 1e-10, "maxiter": 10000},
    )
    ours = gp.posterior
    assert -negative_psi(ours.a)[0] >= -reference.fun - 1e-6
    np.testing.assert_allclose(ours.f_hat, K @ reference.x, atol=1e-3)


def test_a_prior_probability_is_what_the_map_says_far_from_every_press():
    X, y = _data(seed=4, n=25)
    for q in (0.05, 0.2, 0.7):
        blank = LaplaceGPC(theta=(15.0, 4.0), prior_probability=q)
        assert blank.proba(np.array([[0.0, 0.0]]))[0] == pytest.approx(q, rel=1e-12)
        fitted = LaplaceGPC(theta=(15.0, 4.0), optimize=False, prior_probability=q).fit(X, y)
        assert fitted.proba(np.array([[1e4, 1e4]]))[0] == pytest.approx(q, rel=1e-9)
        grid = Workspace(0, 60, 0, 40).grid(5.0)
        mean, var = fitted.latent_grid(grid)
        ref_mean, ref_var = fitted.latent(grid.points())
        np.testing.assert_allclose(mean.ravel(), ref_mean, rtol=0, atol=1e-10)
        np.testing.assert_allclose(var.ravel(), ref_var, rtol=0, atol=1e-10)


@pytest.mark.parametrize("q", [0.1, 0.6])
def test_gradient_with_a_prior_mean_matches_finite_differences(q):
    X, y = _data(seed=6, n=30)
    gp = LaplaceGPC(theta=(12.0, 3.0), optimize=False, prior_probability=q).fit(X, y)
    theta = (14.0, 2.5)
    _, grad = gp.log_marginal_likelihood(theta, eval_gradient=True)
    for j in range(2):
        step = np.zeros(2)
        step[j] = 1e-5
        up = gp.log_marginal_likelihood(tuple(np.exp(np.log(theta) + step)))
        down = gp.log_marginal_likelihood(tuple(np.exp(np.log(theta) - step)))
        assert grad[j] == pytest.approx((up - down) / 2e-5, rel=1e-5, abs=1e-7)


def test_the_mode_with_a_prior_mean_maximizes_the_laplace_objective_like_scipy():
    from scipy.optimize import minimize
    from scipy.special import log_expit

    X, y = _data(seed=7, n=20)
    gp = LaplaceGPC(theta=(10.0, 2.0), optimize=False, prior_probability=0.25).fit(X, y)
    K = gp.kernel(X, X, gp.theta) + gp.nu * np.eye(len(y))
    m = gp.prior_mean()
    assert m == pytest.approx(np.log(0.25 / 0.75) * np.sqrt(1 + np.pi * 4 / 8))

    def negative(f):  # f is the latent function itself, mean included
        g = f - m
        return 0.5 * g @ np.linalg.solve(K, g) - np.sum(log_expit(np.where(y > 0, f, -f)))

    best = minimize(negative, np.full(len(y), m), method="BFGS", options={"gtol": 1e-10})
    np.testing.assert_allclose(gp.posterior.f_hat + m, best.x, atol=1e-5)


def test_hyperpriors_pull_theta_off_the_bounds_and_maximize_the_posterior():
    X, y = _data(seed=8, n=30)
    free = LaplaceGPC().fit(X, y)
    priors = ((15.0, 0.5), (3.0, 0.5))
    gp = LaplaceGPC(hyperpriors=priors).fit(X, y)
    (l_lo, l_hi), (a_lo, a_hi) = gp.bounds
    assert l_lo < gp.theta[0] < l_hi and a_lo < gp.theta[1] < a_hi
    assert free.theta[1] == pytest.approx(a_hi)  # without them the amplitude runs to its bound

    def log_posterior(theta):
        prior = sum(
            -0.5 * ((np.log(t) - np.log(m)) / s) ** 2
            for t, (m, s) in zip(theta, priors, strict=True)
        )
        return gp.log_marginal_likelihood(theta) + prior

    best = log_posterior(gp.theta)
    for dl in (0.97, 1.03):
        for da in (0.97, 1.03):
            assert log_posterior((gp.theta[0] * dl, gp.theta[1] * da)) <= best + 1e-9


def test_bad_prior_settings_are_configuration_errors():
    with pytest.raises(ConfigurationError, match="prior_probability"):
        LaplaceGPC(prior_probability=1.0)
    with pytest.raises(ConfigurationError, match="hyperprior"):
        LaplaceGPC(hyperpriors=((0.0, 1.0), None))


def test_a_staged_refit_fits_theta_every_k_refits_only():
    X, y = _data(seed=9, n=12)
    staged = LaplaceGPC(refit_every=3).fit(X[:2], y[:2])
    thetas = [staged.theta]
    for i in range(2, 12):
        staged.add(X[i : i + 1], y[i : i + 1])
        thetas.append(staged.theta)
    # Refits 0, 3, 6 and 9 fit theta (presses 2, 5, 8, 11 here); the others keep it.
    changes = [i for i in range(1, len(thetas)) if thetas[i] != thetas[i - 1]]
    assert set(changes) <= {3, 6, 9} and changes
    with pytest.raises(ConfigurationError, match="refit_every"):
        LaplaceGPC(refit_every=0)


def test_factor_and_inverse_are_scipys_bit_for_bit():
    from scipy import linalg

    from palpate.explore.method.gp import _chol_b, _lauum, _tri_inverse

    X, y = _data(n=30)
    gp = LaplaceGPC(THETA, optimize=False).fit(X, y)
    K = gp._kernel_f(THETA)
    sqrt_w = gp.posterior.sqrt_w
    B = sqrt_w[:, None] * K * sqrt_w[None, :] + np.eye(len(y))
    chol = _chol_b(K, sqrt_w)
    assert np.array_equal(chol, linalg.cholesky(B, lower=True))
    # trtri then lauum is potri: B's inverse below the diagonal, zeros above.
    inverse = _tri_inverse(chol)
    np.testing.assert_allclose(inverse, linalg.inv(chol), rtol=1e-10, atol=1e-12)
    lower = _lauum(inverse)
    assert np.array_equal(lower, linalg.lapack.dpotri(chol, lower=1)[0])
    assert np.array_equal(np.triu(lower, 1), np.zeros_like(lower))
    full = np.tril(lower) + np.tril(lower, -1).T
    np.testing.assert_allclose(full, np.linalg.inv(B), rtol=1e-9, atol=1e-12)


def test_a_fitted_posterior_keeps_the_factor_inverse_of_its_last_evaluation():
    X, y = _data(n=30)
    fitted = LaplaceGPC(THETA).fit(X, y)
    post = fitted.posterior
    assert post.theta == fitted.theta and post.chol_inverse is not None
    np.testing.assert_allclose(post.chol_inverse @ post.chol, np.eye(30), atol=1e-10)
    # The same posterior as a fresh Newton solve at the fitted theta, to Newton's tolerance.
    fresh = LaplaceGPC(fitted.theta, optimize=False).fit(X, y).posterior
    np.testing.assert_allclose(post.f_hat, fresh.f_hat, atol=1e-8)
    assert post.log_marginal_likelihood == pytest.approx(fresh.log_marginal_likelihood, abs=1e-9)
    assert fresh.chol_inverse is None


def test_a_grown_factor_is_the_factor_of_the_grown_b():
    from palpate.explore.method import gp as gp_module

    X, y = _data(seed=7, n=40)
    gp = LaplaceGPC(THETA, optimize=False).fit(X[:36], y[:36])
    solve = gp._solves[-1]
    grown_gp = LaplaceGPC(THETA, optimize=False).fit(X, y)  # only for K on all 40 points
    K = grown_gp._kernel_f(THETA)
    pi = expit(K @ np.concatenate([solve.a, np.zeros(4)]))
    grown = gp_module._grown(solve, K, pi)
    s = np.concatenate([solve.sqrt_w, np.sqrt(pi[36:] * (1 - pi[36:]))])
    B = np.eye(40) + s[:, None] * K * s[None, :]
    np.testing.assert_allclose(grown.sqrt_w, s)
    np.testing.assert_allclose(grown.chol, np.linalg.cholesky(B), rtol=1e-10, atol=1e-12)
    assert np.array_equal(grown.chol[:36, :36], solve.chol)  # the old factor, untouched


@pytest.mark.parametrize("optimize", [False, True])
def test_chord_steps_find_the_mode_a_cold_newton_finds(optimize):
    X, y = _data(seed=11, n=60)
    warm = LaplaceGPC(THETA, optimize=optimize).fit(X[:40], y[:40])
    for lo in range(40, 60, 4):
        warm.add(X[lo : lo + 4], y[lo : lo + 4])
    cold = LaplaceGPC(warm.theta, optimize=False, newton_tol=1e-12).fit(X, y).posterior
    post = warm.posterior
    np.testing.assert_allclose(post.f_hat, cold.f_hat, atol=1e-9)
    # f_hat = K_f a still holds: the gradient and the next warm start read a.
    np.testing.assert_allclose(warm._kernel_f(warm.theta) @ post.a, post.f_hat, atol=1e-9)
    assert post.log_marginal_likelihood == pytest.approx(cold.log_marginal_likelihood, rel=1e-11)
    assert post.converged


def test_a_refit_factors_b_about_once_an_evaluation(monkeypatch):
    """The chord steps' point: Newton at a theta near a kept solve meets its tolerance at once."""
    from pathlib import Path

    from palpate.explore.method import gp as gp_module

    counts = {"factorizations": 0, "evaluations": 0}
    factor, evaluate = gp_module._chol_b, LaplaceGPC._lml_and_gradient

    def counted_factor(*args):
        counts["factorizations"] += 1
        return factor(*args)

    def counted_evaluation(self, theta):
        counts["evaluations"] += 1
        return evaluate(self, theta)

    data = np.load(Path(__file__).resolve().parents[2] / "data" / "gp-refits.npz")
    for i in range(len(data["labels"])):
        X, y, start = data[f"X_{i}"], data[f"y_{i}"], tuple(data[f"start_{i}"])
        gp = LaplaceGPC(start).fit(X[:-1], y[:-1])
        with monkeypatch.context() as patch:
            patch.setattr(gp_module, "_chol_b", counted_factor)
            patch.setattr(LaplaceGPC, "_lml_and_gradient", counted_evaluation)
            gp.add(X[-1:], y[-1:])
    # Measured: 101 factorizations in 58 evaluations (Newton from the previous mode alone: 300
    # in 84); L-BFGS-B's first probe of a refit lands far from every kept solve and takes several.
    assert counts["factorizations"] <= 2 * counts["evaluations"]


def test_the_training_kernel_from_one_side_is_the_whole_kernel_bit_for_bit():
    rng = np.random.default_rng(4)
    X = rng.uniform(0, 300, (300, 2))  # above two blocks: the mirrored path
    gp = LaplaceGPC(THETA, optimize=False).fit(X, rng.integers(0, 2, 300))
    K = gp._kernel_f(THETA)
    direct = THETA[1] ** 2 * np.exp(gp._sq * (-0.5 / THETA[0] ** 2)) + gp.nu * np.eye(300)
    assert np.array_equal(K, direct)
