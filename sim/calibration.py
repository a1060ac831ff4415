"""The layered contact model's named calibrations: which foam and gel constants a sensor uses.

``paper`` is tuned to the paper's three figures; ``reference`` is fitted to the reference press
(sim.reference, benchmarks/recalibrate.py). `SensorParams.calibration` names the one in use.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from palpate.explore.errors import ConfigurationError

__all__ = [
    "CALIBRATIONS",
    "CONTACT_CONSTANTS",
    "DEFAULT_CALIBRATION",
    "EXTRA_CONSTANTS",
    "FREE_CONSTANTS",
    "PAPER",
    "REFERENCE",
    "FoamCalibration",
    "calibration",
]


@dataclass(frozen=True)
class FoamCalibration:
    """One set of the layered model's contact constants (see `SensorParams` for each).

    Attributes:
        name: The calibration's name (``paper``, ``reference``).
        summary: What it was fitted to, one line.
        foam_plateau_kpa: Foam plateau (collapse) stress, kPa.
        foam_modulus_mpa: Foam initial slope, MPa.
        foam_densification_strain: Strain where the foam starts to densify.
        foam_densification_mpa: Densification coefficient, MPa.
        gel_modulus_mpa: Gel modulus, MPa.
        gel_thickness_mm: Gel thickness, mm.
        spread_mm: Lateral spread of the gel's indentation (Gaussian sigma), mm.
    """

    name: str
    summary: str
    foam_plateau_kpa: float
    foam_modulus_mpa: float
    foam_densification_strain: float
    foam_densification_mpa: float
    gel_modulus_mpa: float
    gel_thickness_mm: float
    spread_mm: float

    def constants(self) -> dict[str, float]:
        """The contact constants by `SensorParams` field name."""
        return {name: getattr(self, name) for name in CONTACT_CONSTANTS}


CONTACT_CONSTANTS = tuple(f.name for f in fields(FoamCalibration))[2:]
# The constants benchmarks/recalibrate.py fits: the gel's, where the two models' structures differ
# (a Winkler gel whose indentation a Gaussian spreads, against an elastic layer). The foam's law is
# the reference's own input (the testbed's constants), so it stays; freeing the plateau and the
# densification as well lowers the profile RMS from 0.18 to 0.10 mm but moves the plateau to a
# third of the foam's and has more than one minimum (results/recalibrate.json, "fits"). Only
# E / thickness enters the layered model, so the thickness stays.
FREE_CONSTANTS = ("spread_mm", "gel_modulus_mpa")
# Freed on top, one after the other, to show what more freedom would buy.
EXTRA_CONSTANTS = ("foam_plateau_kpa", "foam_densification_strain", "foam_densification_mpa")

PAPER = FoamCalibration(
    name="paper",
    summary="tuned to the paper's figures: 0.5 mm on bare foam, 2.7 mm over a bead, ~6 mm reach",
    foam_plateau_kpa=15.0,
    foam_modulus_mpa=0.5,
    foam_densification_strain=0.95,
    foam_densification_mpa=1.5,
    gel_modulus_mpa=0.15,
    gel_thickness_mm=5.0,
    spread_mm=1.5,
)

REFERENCE = FoamCalibration(
    name="reference",
    summary="the gel's spread and stiffness fitted to the reference press with the testbed's own "
    "materials (benchmarks/recalibrate.py): 0.2 mm on bare foam, 3.6 mm over a bead, ~8 mm reach",
    foam_plateau_kpa=PAPER.foam_plateau_kpa,
    foam_modulus_mpa=PAPER.foam_modulus_mpa,
    foam_densification_strain=PAPER.foam_densification_strain,
    foam_densification_mpa=PAPER.foam_densification_mpa,
    gel_modulus_mpa=0.355,
    gel_thickness_mm=PAPER.gel_thickness_mm,
    spread_mm=0.43,
)

CALIBRATIONS: dict[str, FoamCalibration] = {PAPER.name: PAPER, REFERENCE.name: REFERENCE}
DEFAULT_CALIBRATION = PAPER.name


def calibration(name: str) -> FoamCalibration:
    """The calibration ``name``.

    Raises:
        ConfigurationError: No such calibration (the message lists them).
    """
    try:
        return CALIBRATIONS[name]
    except (KeyError, TypeError):
        raise ConfigurationError(
            f"unknown foam calibration {name!r}; use one of {', '.join(CALIBRATIONS)}",
            key="calibration",
        ) from None
