"""The benchmark scripts still run against the code: each imports, and their cheap parts run.

Two scripts once called functions that had moved (`journal._npz_bytes`, `Observation.label`)
and failed only when someone ran them; these runs are small enough for every test run.
"""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p.stem for p in BENCHMARKS.glob("*.py"))


def _load(name: str, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))  # the scripts import `common`, `paper`
    spec = importlib.util.spec_from_file_location(f"_benchmark_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_imports(name, monkeypatch):
    module = _load(name, monkeypatch)
    assert name == "common" or callable(module.main)


def test_storage_encodings_measure_and_the_stored_one_is_exact(monkeypatch):
    storage = _load("storage", monkeypatch)
    reference = np.full((64, 64), 20.0, dtype=np.float32)
    depth = reference.copy()
    depth[20:40, 20:40] -= np.float32(1.237)
    rows = storage.encodings(depth, reference)
    stored = [row for name, row in rows.items() if name.startswith("stored")]
    assert len(stored) == 1 and stored[0]["exact"] and stored[0]["bytes"] > 0
    assert all(row["bytes"] > 0 for row in rows.values())


def test_speed_sim_times_presses_of_the_default_variant(monkeypatch):
    speed_sim = _load("speed_sim", monkeypatch)
    result = speed_sim.run_variant({"renderer": "rangefinder"}, presses=2)
    assert result["presses"] == 2 and result["renderer"] == "rangefinder"
    assert result["press"]["median_ms"] > 0 and result["cache_tiles"] > 0


@pytest.mark.slow
def test_speed_hardware_runs_against_the_emulator(tmp_path):
    out = tmp_path / "hardware.json"
    args = ["--presses", "2", "--repeats", "1", "--out", str(out)]
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / "speed_hardware.py"), *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())


def test_policies_bounds_table_has_a_row_per_family_and_policy(tmp_path, monkeypatch):
    from palpate.explore.method.catalog import PolicySpec
    from palpate.explore.method.settings import Budget, EpisodeSettings
    from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
    from tests.explore.analytic_rig import disc_rig_factory

    policies = _load("policies", monkeypatch)
    plan = SweepPlan(
        {"rings-0": "0", "c01": "1"},
        [PolicySpec("raster"), PolicySpec("random")],
        [0],
        Budget(2, 2, 2),
        EpisodeSettings(metric_step_mm=1.0, save_images=False),
    )
    result = run_sweep(plan, tmp_path, disc_rig_factory, engine="inline")
    lines = policies.bounds_markdown(result, ["rings-0", "c01"])
    assert "rules out 2 holes at 95 % detection" in lines[0]
    rows = [line for line in lines if line.startswith("| ")]
    assert [r.split(" | ")[0] for r in rows] == [
        "| family",
        "| bundled",
        "| rings",
        "| policy",
        "| raster",
        "| random",
    ]
    bundled = rows[1].split(" | ")
    # bound at +8: the benchmark's 8 prior presses and 8 more, x 3.11 holes / 340
    assert bundled[2] == f"{16 * 3.1102558432119904 / 340:.2f}"
    assert all(cell.count("/") == 3 for cell in rows[4].split(" | ")[1:])  # "n (a/b) / n (a/b)"


def test_fidelity_presses_and_their_summary(monkeypatch):
    fidelity = _load("fidelity", monkeypatch)
    from palpate.sim.geometry import PlateGeometry
    from palpate.sim.params import SensorParams

    plate, sensor = PlateGeometry(), SensorParams(noise_mm=0.0)
    assert fidelity.configuration(plate).count == 12
    points = fidelity.presses(plate)
    assert len(points) == len(fidelity.OFFSETS_MM) + 5
    n = sensor.image_px
    image = np.zeros((n, n), dtype=np.float32)
    quiet = fidelity.summary(image, 100.0, 40.0, [(100.0, 40.0)], sensor, 12.0)
    assert not quiet["felt"] and quiet["centroid_error_mm"] is None
    offsets = (np.arange(n) - (n - 1) / 2) * sensor.mm_per_px
    r = np.hypot(offsets[None, :] - 1.0, offsets[:, None])
    image = np.where(r < 3.0, 2.5, 0.2).astype(np.float32)  # a bump 1 mm east of the axis
    bump = fidelity.summary(image, 100.0, 40.0, [(101.0, 40.0)], sensor, 12.0)
    assert bump["felt"] and bump["centroid_error_mm"] < 0.1
    assert bump["half_height_width_mm"] == pytest.approx(6.0, abs=0.2)


def test_heldout_stages_run_the_first_methods_and_the_best_alone_on_the_empty_plate_first(
    monkeypatch,
):
    heldout = _load("heldout", monkeypatch)
    args = heldout.argparse.Namespace(best="b", first="raster,random")
    methods = ["proposed", "random", "raster", "search-map", "b"]
    stages = heldout._stages(args, methods, methods)
    assert stages == [
        ("-1", ["b", "raster", "random"], ["b"]),
        ("-2", ["proposed", "search-map"], ["proposed", "random", "raster", "search-map"]),
    ]
    single = heldout._stages(heldout.argparse.Namespace(best="b", first=""), methods, ["b"])
    assert single == [("", methods, ["b"])]  # the fresh set's run, as it was
    assert heldout.SETS["new"].seed != heldout.SETS["third"].seed
    assert heldout.SETS["new"].script == "benchmarks/heldout.py"  # its block stays where it was
