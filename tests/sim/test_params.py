import json
from pathlib import Path

import pytest

from palpate.explore import ConfigurationError
from palpate.explore.method.footprint import Footprint
from palpate.sim.params import (
    FOOTPRINT_DEPTHS_MM,
    SensorParams,
    footprint_depths_mm,
    measured_footprint,
    sensor_footprint,
)

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
MEASURED = [("paper", d) for d in FOOTPRINT_DEPTHS_MM]
MEASURED += [("reference", d) for d in footprint_depths_mm("reference")]


def _benchmarks_footprint(calibration, depth):
    """The curve benchmarks/footprint.py measured: at 12 mm around nine holes (summed), else
    at one hole."""
    suffix = "" if calibration == "paper" else f"_{calibration}"
    if depth == 12.0:
        around = json.loads((RESULTS / f"footprint_around{suffix}.json").read_text())
        holes = list(around["holes"].values())
        felt = [sum(h["felt"][i] for h in holes) for i in range(len(holes[0]["felt"]))]
        presses = [sum(h["presses"][i] for h in holes) for i in range(len(felt))]
        measured = Footprint.from_counts(holes[0]["offsets_mm"], felt, presses, depth)
        return {"felt": felt, "presses": presses, "offsets_mm": holes[0]["offsets_mm"],
                "lower": list(measured.lower)}  # fmt: skip
    results = json.loads((RESULTS / f"footprint{suffix}.json").read_text())
    return results["depths"][f"{depth:g}"]["lone"]["footprint"]


@pytest.mark.parametrize("calibration, depth", MEASURED)
def test_the_measured_footprint_is_the_benchmarks(calibration, depth):
    measured = _benchmarks_footprint(calibration, depth)
    kept = measured_footprint(depth, calibration)
    assert list(kept.felt) == measured["felt"] and list(kept.presses) == measured["presses"]
    assert list(kept.offsets_mm) == measured["offsets_mm"]
    assert kept.lower == pytest.approx(measured["lower"], abs=1e-12)


def test_the_default_press_feels_a_bead_out_to_about_five_mm():
    footprint = measured_footprint()
    assert footprint.press_depth_mm == 12.0
    assert 4.5 < footprint.clear_radius_mm(0.05) < footprint.radius_at(0.5) < 8.0
    assert 0.0 < footprint.probability(10.0) < 0.001  # 5 of 6,912 presses at 10 mm
    with pytest.raises(ConfigurationError, match=r"measured at 8, 10, 11, 12, 12\.5 mm"):
        measured_footprint(9.0)


def test_each_calibration_has_its_footprint_and_the_reference_reaches_further():
    paper, reference = measured_footprint(12.0, "paper"), measured_footprint(12.0, "reference")
    assert measured_footprint(12.0) == paper
    # The reference calibration's gel spreads a bead further: its 95 %-clear radius is wider.
    assert reference.clear_radius_mm(0.05) > paper.clear_radius_mm(0.05) + 1.5
    assert reference.radius_at(0.5) > paper.radius_at(0.5) + 1.0
    assert 12.0 in footprint_depths_mm("reference")
    with pytest.raises(ConfigurationError, match="of the reference calibration measured at a 9"):
        measured_footprint(9.0, "reference")
    with pytest.raises(ConfigurationError, match="unknown foam calibration"):
        measured_footprint(12.0, "wood")


@pytest.mark.parametrize("calibration", ["paper", "reference"])
def test_a_simulated_sensor_reports_its_calibrations_curve(calibration):
    reported = sensor_footprint(SensorParams(calibration=calibration), 12.0)
    assert reported is not None and calibration in reported.source
    assert Footprint.of_sensor(reported) == measured_footprint(12.0, calibration)
    # the depth pass's choices render the same relief: the curve holds for them
    assert sensor_footprint(SensorParams(calibration=calibration, renderer="computed"), 12.0)


def test_a_sensor_no_curve_was_measured_for_reports_none():
    assert sensor_footprint(SensorParams(noise_mm=0.5), 12.0) is None
    assert sensor_footprint(SensorParams(spread_mm=2.0), 12.0) is None
    assert sensor_footprint(SensorParams(mount_dx_mm=1.0), 12.0) is None
    assert sensor_footprint(SensorParams(), 11.5) is None
