import numpy as np
import pytest
from scipy.optimize import brentq

from palpate.sim.contact import (
    ContactModel,
    balance_indentation,
    dome_height_mm,
    foam_stress_mpa,
    gel_stress_mpa,
)
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams

P = SensorParams()
T = PlateGeometry().foam_thickness_mm


def test_foam_law_slope_plateau_and_densification():
    eps = 1e-7
    slope = (foam_stress_mpa(eps, P) - foam_stress_mpa(0.0, P)) / eps
    assert slope == pytest.approx(P.foam_modulus_mpa, rel=1e-4)
    assert foam_stress_mpa(0.5, P) == pytest.approx(P.foam_plateau_kpa * 1e-3, rel=1e-9)
    # Continuous through the onset of densification, then unbounded as the cells close.
    onset = P.foam_densification_strain
    assert foam_stress_mpa(onset + 1e-9, P) == pytest.approx(foam_stress_mpa(onset, P))
    strains = np.linspace(0, 0.999, 500)
    assert np.all(np.diff(foam_stress_mpa(strains, P)) >= 0)
    assert foam_stress_mpa(0.9999, P) > 10 * foam_stress_mpa(0.97, P)


def test_balance_matches_a_scalar_root_finder():
    rng = np.random.default_rng(0)
    gaps = np.concatenate([rng.uniform(-5, T, 40), [-3.5, 0.0, 0.7, T - 0.01]])
    ours = balance_indentation(gaps, P, T)
    for gap, delta in zip(gaps, ours, strict=True):

        def residual(d, gap=gap):
            return gel_stress_mpa(d, P) - foam_stress_mpa(1 - (gap + d) / T, P)

        reference = brentq(residual, max(0.0, -gap) + 1e-15, T - gap, xtol=1e-13)
        assert delta == pytest.approx(reference, abs=1e-9)
    assert balance_indentation(np.array([T, T + 5]), P, T).tolist() == [0.0, 0.0]


def test_plateau_gives_the_closed_form_bare_foam_deformation():
    # In the plateau the foam pushes with sigma_p: delta = sigma_p h_gel / E_gel = 0.5 mm.
    expected = P.foam_plateau_kpa * 1e-3 * P.gel_thickness_mm / P.gel_modulus_mpa
    assert balance_indentation(np.array([0.7, 3.7]), P, T) == pytest.approx(expected, rel=1e-4)


def test_table_interpolation_is_accurate_and_extrapolates_past_full_density():
    model = ContactModel(P, PlateGeometry())
    dome = np.full((1, 1), 0.7)
    model.dome_z = dome
    reliefs = np.linspace(-3.0, 4.2, 200)
    table = np.array([model.indentation(np.array([[h]]))[0, 0] for h in reliefs])
    exact = balance_indentation(0.7 - reliefs, P, T)
    assert np.abs(table - exact).max() < 1e-4
    deep = 0.7 - (model.gap_lo - 1.0)  # 1 mm beyond the table: slope -1 in the gap
    below = model.indentation(np.array([[deep]]))[0, 0]
    assert below == pytest.approx(model.table_delta[0] + 1.0)


@pytest.mark.parametrize("points", [4096, 7, 2])
def test_the_table_lookup_is_numpys_interp_bit_for_bit(points):
    from palpate.sim.contact import _UniformTable

    rng = np.random.default_rng(points)
    xp = np.linspace(-5.498957880828181, 12.7, points)
    fp = balance_indentation(xp, P, T) if points > 2 else np.array([1.5, -0.25])
    x = np.concatenate(
        [
            rng.uniform(xp[0] - 1.0, xp[-1] + 1.0, 200_000),
            xp,
            np.nextafter(xp, np.inf),
            np.nextafter(xp, -np.inf),
            [1e6, -1e6, 0.0, -0.0],
        ]
    )
    expected = np.interp(x, xp, fp, right=0.0)
    assert np.array_equal(_UniformTable(xp, fp)(x).view(np.int64), expected.view(np.int64))
    odd = np.array([np.nan, np.inf, -np.inf, 1.0])
    np.testing.assert_array_equal(_UniformTable(xp, fp)(odd), np.interp(odd, xp, fp, right=0.0))


def test_dome_height():
    r = np.array([0.0, 8.0, 16.9, 17.0, 30.0])
    z = dome_height_mm(r, 17.0, 0.7)
    assert z[0] == pytest.approx(0.7)
    assert z[1] == pytest.approx(0.7 + 17 - np.sqrt(17**2 - 64))
    assert z[3] > 1e5 and z[4] > 1e5


def test_noise_has_the_set_std_and_correlation_length():
    model = ContactModel(P, PlateGeometry())
    rng = np.random.default_rng(1)
    fields = np.stack([model.noise(rng) for _ in range(20)])
    inner = fields[:, 30:-30, 30:-30]  # away from the reflected borders
    assert inner.std() == pytest.approx(P.noise_mm, rel=0.05)
    # Gaussian-filtered white noise of sigma s has autocorrelation exp(-lag^2 / (4 s^2)).
    lag_px = round(1.0 / P.contact_mm_per_px)
    lag_mm = lag_px * P.contact_mm_per_px
    a, b = inner[:, :, :-lag_px].ravel(), inner[:, :, lag_px:].ravel()
    expected = np.exp(-(lag_mm**2) / (4 * P.noise_correlation_mm**2))
    assert np.corrcoef(a, b)[0, 1] == pytest.approx(expected, abs=0.04)
    silent = ContactModel(SensorParams(noise_mm=0.0), PlateGeometry())
    assert not silent.noise(rng).any()


def test_spread_keeps_the_bare_foam_plateau():
    model = ContactModel(P, PlateGeometry())
    deformation = model.deformation(np.zeros((P.contact_px, P.contact_px), dtype=np.float32))
    centre = P.contact_px // 2
    assert deformation[centre, centre] == pytest.approx(0.5, abs=1e-3)
    assert deformation.max() <= 0.5 + 1e-4
    assert deformation[0, 0] == pytest.approx(0.0, abs=1e-6)  # the corner is beyond the dome
