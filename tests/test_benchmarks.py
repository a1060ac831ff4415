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


def test_storage_packings_give_the_planes_back_and_today_is_bzip2(monkeypatch, tmp_path):
    from palpate.explore.episode import run_episode
    from palpate.explore.method.policies import RandomPolicy
    from palpate.explore.method.settings import Budget, EpisodeSettings
    from tests.explore.analytic_rig import DiscRig, cluster_centres

    storage = _load("storage", monkeypatch)
    run_dir = tmp_path / "run"
    settings = EpisodeSettings(metric_step_mm=4.0, candidate_step_mm=10.0)
    rig = DiscRig(cluster_centres(), noise_mm=0.2)
    run_episode(
        rig, RandomPolicy(), seed=0, budget=Budget(2, 1, 0), settings=settings, run_dir=run_dir
    )
    rows = storage.packings(run_dir, presses=2)  # raises if a packing loses a bit
    today = rows["bzip2, planes in one block (today)"]
    assert today["bytes"] > 0 and today["unpack_ms"] > 0
    assert all(
        row["bytes"] > 0 for name, row in rows.items() if name.startswith(("bzip2", "deflate"))
    )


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


def test_recalibrate_scores_the_reference_against_itself_and_catches_a_lower_model(monkeypatch):
    from palpate.sim.geometry import PlateGeometry
    from palpate.sim.params import SensorParams

    recalibrate = _load("recalibrate", monkeypatch)
    sensor = SensorParams(noise_mm=0.0)
    cache = json.loads(recalibrate.CACHE.read_text())
    points = recalibrate.all_presses(PlateGeometry())
    assert [p["name"] for p in points] == [p["name"] for p in cache["presses"]]
    images = recalibrate.reference_images(cache, sensor)
    same = recalibrate.targets(recalibrate.compare(points, images, images, sensor))
    assert all(same["met"].values()) and same["detection_mm"] == [8.0, 8.0]
    assert same["worst_profile_rms_mm"] == 0 and same["worst_peak_error"] == 0
    assert not recalibrate.residuals(images[:3], images[:3], sensor).any()
    lower = [0.8 * image for image in images]
    worse = recalibrate.targets(recalibrate.compare(points, lower, images, sensor))
    assert not worse["met"]["peak"] and worse["worst_peak_error"] == pytest.approx(0.2, abs=1e-3)
    assert worse["detection_mm"][0] < 8.0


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


def test_groups_tuning_draws_tuning_plates_and_refuses_held_out_seeds(monkeypatch):
    tuning = _load("groups_tuning", monkeypatch)
    plates = tuning.plates(7)
    families = [tuning.family(name) for name in plates]
    assert len(plates) == 16 and families.count("sparse") == families.count("single") == 4
    assert "empty" not in families
    for seed in (14142, 61803):
        with pytest.raises(SystemExit, match="held-out"):
            tuning.plates(seed)
