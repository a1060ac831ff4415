"""The layered model's named calibrations: the default unchanged, selection, and what differs.

The calibration field of SensorParams and the calibrated rig factory are tested here too.
"""

import json
import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from palpate.explore import ConfigurationError
from palpate.sim.calibration import (
    CALIBRATIONS,
    DEFAULT_CALIBRATION,
    FREE_CONSTANTS,
    PAPER,
    REFERENCE,
    calibration,
)
from palpate.sim.contact import ContactModel
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.reference.press import relief_mm

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "recalibrate.json"
PLATE = PlateGeometry()


def test_the_default_is_the_paper_calibration_with_its_old_constants():
    params = SensorParams()
    assert DEFAULT_CALIBRATION == "paper" and params.calibration == "paper"
    # The constants every recorded result was made with; a change here changes every output.
    old = (15.0, 0.5, 0.95, 1.5, 0.15, 5.0, 1.5)
    names = (
        "foam_plateau_kpa",
        "foam_modulus_mpa",
        "foam_densification_strain",
        "foam_densification_mpa",
        "gel_modulus_mpa",
        "gel_thickness_mm",
        "spread_mm",
    )
    assert tuple(getattr(params, n) for n in names) == old
    assert PAPER.constants() == dict(zip(names, old, strict=True))


def test_a_calibration_is_selected_by_name_and_a_constant_given_is_kept():
    reference = SensorParams(calibration="reference")
    assert reference.spread_mm == REFERENCE.spread_mm
    assert reference.gel_modulus_mpa == REFERENCE.gel_modulus_mpa
    assert replace(reference, calibration="paper") == SensorParams()
    assert replace(SensorParams(), calibration="reference") == reference
    assert replace(reference, noise_mm=0.0).spread_mm == REFERENCE.spread_mm
    varied = SensorParams(calibration="reference", spread_mm=2.0)
    assert varied.spread_mm == 2.0 and varied.gel_modulus_mpa == PAPER.gel_modulus_mpa


def test_an_unknown_calibration_is_refused_by_name():
    with pytest.raises(ConfigurationError, match="unknown foam calibration 'wood'; use one of"):
        SensorParams(calibration="wood")
    with pytest.raises(ConfigurationError) as caught:
        calibration("wood")
    assert caught.value.key == "calibration"


def test_the_reference_calibration_frees_only_the_gels_constants():
    differ = {n for n, v in REFERENCE.constants().items() if v != PAPER.constants()[n]}
    assert differ == set(FREE_CONSTANTS)


def test_the_reference_calibration_is_the_benchmarks_fit():
    fits = json.loads(RESULTS.read_text())["fits"]
    fitted = next(f for f in fits if f["free"] == list(FREE_CONSTANTS))["values"]
    for name, value in fitted.items():
        assert getattr(REFERENCE, name) == pytest.approx(value, rel=0.01)
    assert set(json.loads(RESULTS.read_text())["calibrations"]) == set(CALIBRATIONS)


def _peak_at_offset(params: SensorParams, offset_mm: float) -> float:
    """Noise-free peak deformation of a press ``offset_mm`` beside a lone bead (analytic relief)."""
    model = ContactModel(params, PLATE)
    n, pitch = params.contact_px, params.contact_mm_per_px
    grid = (np.arange(n) - (n - 1) / 2) * pitch
    east, north = np.meshgrid(grid, -grid)
    ((bx, by),) = PLATE.hole_centres_mm(np.array([5]), np.array([17]))
    relief = relief_mm(bx + offset_mm + east, by + north, np.array([[bx, by]]), PLATE)
    return float(model.deformation(relief.astype(np.float32)).max())


def test_the_reference_calibration_feels_a_bead_further_off_the_axis_than_the_paper():
    eps = 1.55
    assert _peak_at_offset(SensorParams(), 7.5) < eps < _peak_at_offset(REFERENCE_SENSOR, 7.5)
    # Over the bead, higher; on bare foam, lower (the reference's 0.22 mm against 0.5 mm).
    assert _peak_at_offset(REFERENCE_SENSOR, 0.0) > 1.2 * _peak_at_offset(SensorParams(), 0.0)
    assert _peak_at_offset(REFERENCE_SENSOR, 30.0) < 0.6 * _peak_at_offset(SensorParams(), 30.0)


REFERENCE_SENSOR = SensorParams(calibration="reference")


def test_the_calibrated_rig_factory_travels_to_workers():
    from palpate.sim.rig import calibrated_rig, sim_rig

    assert calibrated_rig() is sim_rig
    factory = pickle.loads(pickle.dumps(calibrated_rig("reference")))
    assert factory.keywords == {"calibration": "reference"}
    with pytest.raises(ConfigurationError, match="unknown foam calibration"):
        calibrated_rig("wood")
