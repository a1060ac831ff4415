"""The layered contact model: foam between dome and relief, gel indentation, spread, noise.

Pure numpy/OpenCV on the contact grid; turns a relief image (mm) into gel deformation (mm).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams

__all__ = [
    "ContactModel",
    "balance_indentation",
    "dome_height_mm",
    "foam_stress_mpa",
    "gel_stress_mpa",
]

_BISECTION_STEPS = 60
# Below the table's lowest gap the foam is fully dense and the gel takes up the rest one to one.
_TABLE_MARGIN_MM = 2.0
# The dome's height where it does not reach (beyond its radius): far above any foam.
_OUT_OF_REACH_MM = 1e6


def foam_stress_mpa(strain: np.ndarray, params: SensorParams) -> np.ndarray:
    """Compressive stress of the foam at ``strain`` (0 free, 1 fully crushed), MPa.

    A plateau ``sigma_p tanh(E0 strain / sigma_p)`` (initial slope E0, collapse at sigma_p)
    plus densification ``C (strain - strain_d)^2 / (1 - strain)`` above ``strain_d``, which
    grows without bound as the foam's cells close.
    """
    strain = np.clip(np.asarray(strain, dtype=float), 0.0, 1.0)
    plateau = params.foam_plateau_kpa * 1e-3
    stress = plateau * np.tanh(params.foam_modulus_mpa * strain / plateau)
    excess = np.maximum(strain - params.foam_densification_strain, 0.0)
    with np.errstate(divide="ignore"):
        dense = params.foam_densification_mpa * excess**2 / (1.0 - strain)
    return stress + np.where(excess > 0, dense, 0.0)


def gel_stress_mpa(indentation_mm: np.ndarray, params: SensorParams) -> np.ndarray:
    """Stress the gel layer carries at an indentation, ``E_gel delta / h_gel``, MPa."""
    return (
        params.gel_modulus_mpa * np.asarray(indentation_mm, dtype=float) / params.gel_thickness_mm
    )


def balance_indentation(
    gap_mm: np.ndarray, params: SensorParams, foam_thickness_mm: float
) -> np.ndarray:
    """Gel indentation (mm) where gel stress balances the foam's, for each undeformed gap.

    The gap is the distance from the undeformed dome surface down to the relief (negative where
    the relief pokes above the dome). Indenting the gel by delta leaves the foam a thickness
    ``gap + delta`` of its ``t``, a strain of ``1 - (gap + delta) / t``. The gel stress grows and
    the foam stress falls with delta, so the root is unique; it is found by bisection on
    ``[max(0, -gap), t - gap]``. Gaps of ``t`` or more do not touch the foam: 0.
    """
    gap = np.asarray(gap_mm, dtype=float)
    t = foam_thickness_mm
    lo = np.maximum(0.0, -gap)
    hi = np.maximum(t - gap, lo)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        short = gel_stress_mpa(mid, params) < foam_stress_mpa(1.0 - (gap + mid) / t, params)
        lo = np.where(short, mid, lo)
        hi = np.where(short, hi, mid)
    return np.where(gap >= t, 0.0, 0.5 * (lo + hi))


def dome_height_mm(r_mm: np.ndarray, radius_mm: float, tip_z_mm: float) -> np.ndarray:
    """Height above the plate of the undeformed dome surface at distance ``r`` from its axis."""
    r = np.asarray(r_mm, dtype=float)
    inside = r < radius_mm
    sag = radius_mm - np.sqrt(np.clip(radius_mm**2 - r**2, 0.0, None))
    return np.where(inside, tip_z_mm + sag, _OUT_OF_REACH_MM)


class ContactModel:
    """Turns the relief under a press into the gel's deformation and the sensor's noise.

    The per-pixel foam/gel balance depends only on the gap, so it is tabulated once over the
    gaps a press can meet and interpolated; the result is spread laterally by a Gaussian of
    ``spread_mm``. Everything runs on the ``contact_px`` grid.
    """

    def __init__(self, params: SensorParams, plate: PlateGeometry) -> None:
        self.params = params
        n, pitch = params.contact_px, params.contact_mm_per_px
        offsets = (np.arange(n) - (n - 1) / 2) * pitch
        r = np.hypot(offsets[None, :], offsets[:, None])
        self.dome_z = dome_height_mm(r, params.dome_radius_mm, plate.tip_z_mm)
        self.gap_lo = plate.tip_z_mm - plate.bead_top_z_mm - _TABLE_MARGIN_MM
        gaps = np.linspace(self.gap_lo, plate.foam_thickness_mm, params.table_points)
        self._balance = _UniformTable(
            gaps, balance_indentation(gaps, params, plate.foam_thickness_mm)
        )
        self._spread = _Gaussian(params.spread_mm / pitch)
        self._noise = _Gaussian(params.noise_correlation_mm / pitch)

    @property
    def table_gap(self) -> np.ndarray:
        """The gaps the balance is tabulated at, mm (increasing, evenly spaced)."""
        return self._balance.xp

    @property
    def table_delta(self) -> np.ndarray:
        """The gel indentation at each ``table_gap``, mm."""
        return self._balance.fp

    def indentation(self, relief_mm: np.ndarray) -> np.ndarray:
        """Return the per-pixel gel indentation before the spread, mm."""
        gap = self.dome_z - relief_mm
        delta = self._balance(gap)
        return delta + np.maximum(self.gap_lo - gap, 0.0)

    def deformation(self, relief_mm: np.ndarray) -> np.ndarray:
        """Return the noise-free gel deformation on the contact grid, float32 mm."""
        return self._spread.apply(self.indentation(relief_mm).astype(np.float32))

    def noise(self, rng: np.random.Generator) -> np.ndarray:
        """Return correlated depth noise on the contact grid (std ``noise_mm``), float32 mm."""
        n = self.params.contact_px
        if self.params.noise_mm == 0:
            return np.zeros((n, n), dtype=np.float32)
        white = rng.standard_normal((n, n), dtype=np.float32)
        return self._noise.apply(white) * np.float32(self.params.noise_mm / self._noise.gain)


class _UniformTable:
    """``np.interp(x, xp, fp, right=0.0)`` bit for bit, for ``xp`` from `np.linspace`.

    The interval of each x comes from arithmetic, corrected by one step either way against
    ``xp`` itself (linspace's rounding), instead of a binary search per point; the value is
    numpy's own formula. 2.3 times faster on a press's 160 x 160 gaps.
    """

    def __init__(self, xp: np.ndarray, fp: np.ndarray) -> None:
        self.xp, self.fp = xp, fp
        self.slopes = (fp[1:] - fp[:-1]) / (xp[1:] - xp[:-1])
        self.step = (xp[-1] - xp[0]) / (xp.size - 1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        xp, fp, x = self.xp, self.fp, np.asarray(x, dtype=float)  # as np.interp takes it
        if not np.isfinite(x).all():
            return np.interp(x, xp, fp, right=0.0)
        guess = np.floor((x - xp[0]) / self.step)
        np.clip(guess, 0, xp.size - 2, out=guess)
        j = guess.astype(np.intp)
        j -= xp[j] > x  # the interval with xp[j] <= x < xp[j + 1]
        j += xp[j + 1] <= x
        np.clip(j, 0, xp.size - 2, out=j)
        at = xp[j]
        value = np.where(x == at, fp[j], self.slopes[j] * (x - at) + fp[j])
        value = np.where(x >= xp[-1], np.where(x == xp[-1], fp[-1], 0.0), value)
        return np.where(x < xp[0], fp[0], value)


class _Gaussian:
    """A Gaussian blur of ``sigma_px`` and the factor by which it shrinks white noise's std."""

    def __init__(self, sigma_px: float) -> None:
        self.sigma = sigma_px
        if sigma_px <= 0:
            self.size, self.gain = 1, 1.0
            return
        self.size = 2 * math.ceil(4 * sigma_px) + 1
        kernel = cv2.getGaussianKernel(self.size, sigma_px, cv2.CV_64F).ravel()
        self.gain = float(np.sum(kernel**2))  # sqrt(sum of the 2-D kernel's squares)

    def apply(self, image: np.ndarray) -> np.ndarray:
        if self.size == 1:
            return image
        return cv2.GaussianBlur(
            image, (self.size, self.size), self.sigma, borderType=cv2.BORDER_REFLECT_101
        )
