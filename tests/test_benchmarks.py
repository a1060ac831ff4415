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
# Modules the scripts import, not scripts: no main; learn_cells needs the learn extra (torch).
LIBRARIES = {"common": None, "learn_cells": "torch"}


def _load(name: str, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))  # the scripts import `common`, `paper`
    spec = importlib.util.spec_from_file_location(f"_benchmark_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_imports(name, monkeypatch):
    if LIBRARIES.get(name):
        pytest.importorskip(LIBRARIES[name])
    module = _load(name, monkeypatch)
    assert name in LIBRARIES or callable(module.main)


SMALL_SENSOR = {"image_px": 128, "mm_per_px": 0.275, "contact_px": 64}


def _learning_env(learn, footprint=False, **kw):
    """The learning env; with ``footprint``, the full sensor (the small one has no curve)."""
    from palpate.sim.env import EmbeddedBeadsEnv

    sensor = None if footprint else SMALL_SENSOR
    return EmbeddedBeadsEnv(budget=learn.BUDGET, sensor=sensor, deformation_px=32, **kw)


@pytest.mark.parametrize("coverage", [False, True])
def test_learn_sees_through_policy_agent_what_it_saw_in_training(monkeypatch, coverage):
    """The network's input built from a planning state is the wrapped env's observation."""
    learn = _load("learn", monkeypatch)
    env = learn.Features(_learning_env(learn, footprint=coverage), coverage)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    maps = ("probability", "variance", "unseen") if coverage else ("probability", "variance")
    for step in range(10):
        base = env.unwrapped
        expected = learn.state_features(base.planning_state, base.variance_high, coverage)
        assert obs in env.observation_space and set(obs) == set(expected)
        for key in maps:
            np.testing.assert_array_equal(obs[key], expected[key])
        assert int(obs["presses"]) == int(expected["presses"]) == step
        np.testing.assert_allclose(obs["position"], expected["position"], rtol=0, atol=1e-12)
        obs, *_ = env.step(rng.uniform(-1, 1, 2))
    assert obs["probability"].shape == (19, 61)
    assert obs["variance"].min() >= 0.0 and obs["variance"].max() <= 1.0


def test_learned_policy_presses_at_its_action_and_samples_from_the_episode_seed(monkeypatch):
    from palpate.sim.agent import run_policy

    learn = _load("learn", monkeypatch)
    mean, std = np.array([0.5, -0.25]), np.array([0.3, 0.3])
    env = _learning_env(learn)
    fixed = learn.LearnedPolicy(lambda obs: (mean, std), env.variance_high, sample=False)
    rollout = run_policy(env, fixed, seed=1)
    expected = env.workspace.from_unit(((mean + 1) / 2).reshape(1, 2))[0]
    np.testing.assert_allclose(rollout.presses, np.tile(expected, (learn.BUDGET.total, 1)))
    sampled = [
        run_policy(env, learn.LearnedPolicy(lambda o: (mean, std), 400.0), seed=s).presses
        for s in (2, 2, 3)
    ]
    np.testing.assert_array_equal(sampled[0], sampled[1])
    assert not np.array_equal(sampled[0], sampled[2])
    spread = (env.workspace.to_unit(sampled[0]) * 2 - 1).std(axis=0)
    assert np.all(np.abs(spread - 0.3) < 0.12)  # std 0.3 around the mean, few clipped


def _tiny_ppo(policy, env):
    """PPO on one env with rollouts of 8 steps: enough to update every weight once."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    return PPO(
        policy,
        DummyVecEnv([lambda: env]),
        n_steps=8,
        batch_size=8,
        n_epochs=1,
        seed=0,
        device="cpu",
    )


def test_learn_loads_a_trained_network_and_acts_as_sb3_does(monkeypatch, tmp_path):
    pytest.importorskip("stable_baselines3")  # the learn extra (torch): not in CI
    learn = _load("learn", monkeypatch)
    wrapped = learn.Features(_learning_env(learn))
    model = _tiny_ppo("MultiInputPolicy", wrapped)
    model.learn(total_timesteps=8)
    path = tmp_path / "policy.pt"
    model.policy.save(str(path))
    policy = learn.load_policy(path, sample=False)
    obs, _ = wrapped.reset(seed=3)
    for _ in range(3):
        action, _ = model.predict(obs, deterministic=True)
        state = wrapped.unwrapped.planning_state
        x, y = policy.choose(state)
        unit = (np.clip(action, -1, 1) + 1) / 2
        np.testing.assert_allclose(
            (x, y), wrapped.unwrapped.workspace.from_unit(unit.reshape(1, 2))[0], atol=1e-5
        )
        obs, *_ = wrapped.step(action)


def test_a_cell_action_presses_where_the_pooled_maps_put_that_cell(monkeypatch):
    """The cell a scorer reads is the cell pressed: pooling a map of x (or y) gives the centre."""
    learn = _load("learn", monkeypatch)
    base = _learning_env(learn)
    env = learn.CellActions(learn.Features(base))
    centres = env.centres
    grid = base.workspace.grid(base.settings.candidate_step_mm)
    gx, gy = np.meshgrid(grid.xs, grid.ys)
    for axis, coords in ((0, gx), (1, gy)):
        lo, span = coords.min(), np.ptp(coords)
        pooled = learn.features((coords - lo) / span, np.zeros_like(coords), 0, np.zeros(2), 1.0)
        np.testing.assert_allclose(
            pooled["probability"].ravel(), (centres[:, axis] - lo) / span, atol=1e-6
        )
    assert env.action_space.n == 19 * 61 == centres.shape[0]
    env.reset(seed=2)
    for cell in (0, 60, 61 * 9 + 30, 19 * 61 - 1):
        env.step(np.int64(cell))
        np.testing.assert_allclose(base.episode.presses[-1], centres[cell], atol=1e-9)


def test_learned_cells_press_their_best_cell_or_draw_from_the_episode_seed(monkeypatch):
    from palpate.sim.agent import run_policy

    learn = _load("learn", monkeypatch)
    env = _learning_env(learn)
    cells = 19 * 61
    best = np.full(cells, -50.0)
    best[61 * 4 + 7] = 0.0
    mode = learn.LearnedCells(lambda obs: best, env.variance_high, sample=False)
    centres = learn.cell_centres(env.workspace, env.settings.candidate_step_mm)
    rollout = run_policy(env, mode, seed=1)
    np.testing.assert_allclose(
        rollout.presses, np.tile(centres[61 * 4 + 7], (len(rollout.presses), 1))
    )
    two = np.full(cells, -50.0)
    two[[5, 900]] = 0.0  # an even draw between two cells
    drawn = [
        run_policy(env, learn.LearnedCells(lambda obs: two, 400.0), seed=s).presses
        for s in (2, 2, 3)
    ]
    np.testing.assert_array_equal(drawn[0], drawn[1])
    assert not np.array_equal(drawn[0], drawn[2])
    at_first = np.all(np.isclose(drawn[0], centres[5]), axis=1)
    assert np.all(at_first | np.all(np.isclose(drawn[0], centres[900]), axis=1))
    assert 0.2 < at_first.mean() < 0.8


def test_each_learned_design_trains_on_its_reward_and_names_its_policies(monkeypatch):
    learn = _load("learn", monkeypatch)
    names = [name for design in learn.DESIGNS.values() for name in design.policies]
    assert len(set(names)) == len(names)  # a policy name finds its design, and one only
    for key, design in learn.DESIGNS.items():
        assert all(learn.learned_design(name) == key for name in design.policies)
    assert learn.learned_design("random") is None
    assert learn.DESIGNS["cells-ap"].policies == ("ppo-cells-ap", "ppo-cells-ap-mode")
    files = [(d.training, d.model, d.work) for d in learn.DESIGNS.values()]
    assert len({path for row in files for path in row}) == 3 * len(files)
    env = learn.make_env(5, "cells-ap")()
    assert env.unwrapped.reward == "average_precision"
    assert env.action_space.n == 19 * 61  # the cells
    assert learn.make_env(5, "gaussian")().unwrapped.reward == "cross_entropy"


def test_unseen_is_what_the_presses_footprints_left_unlooked_at(monkeypatch):
    from palpate.explore.method.soft_coverage import miss_probability

    learn = _load("learn", monkeypatch)
    env = learn.CellActions(learn.Features(_learning_env(learn, footprint=True), coverage=True))
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs["unseen"], 1.0)  # nothing pressed yet
    centres = env.centres
    for cell in (61 * 9 + 30, 61 * 9 + 30, 100):
        obs, *_ = env.step(np.int64(cell))
    unseen = obs["unseen"].ravel()
    footprint = env.unwrapped.episode.footprint
    pressed = centres[[61 * 9 + 30, 61 * 9 + 30, 100]]
    np.testing.assert_allclose(unseen, miss_probability(footprint, pressed, centres), rtol=1e-6)
    # twice under the press (P capped at 0.99), and once in the curve's tail, 10 mm or more off
    tail = 1.0 - footprint.probability(np.hypot(*(centres[100] - centres[61 * 9 + 30])))
    assert unseen[61 * 9 + 30] == pytest.approx(0.01**2 * tail, rel=1e-5)
    far = np.hypot(*(centres - centres[100]).T) > 20.0
    far &= np.hypot(*(centres - centres[61 * 9 + 30]).T) > 20.0
    np.testing.assert_array_equal(unseen[far], 1.0)  # beyond the footprint's reach
    with pytest.raises(ValueError, match="footprint"):
        learn.unseen_map(pressed, None, centres)


def test_tuning_plates_are_the_families_drawn_from_their_own_seeded_stream(monkeypatch):
    from palpate.sim.families import FAMILIES

    learn = _load("learn", monkeypatch)
    assert "empty" not in learn.TUNING_WEIGHTS
    assert learn.TUNING_WEIGHTS["single"] == 4 * learn.TUNING_WEIGHTS["rings"]
    assert set(learn.TUNING_WEIGHTS) == set(FAMILIES) - {"empty"}

    def drawn(seed, resets=6):
        env = learn.TuningPlates(_learning_env(learn), seed=0)
        plates = [env.reset(seed=seed)[1]["configuration"]]
        plates += [env.reset()[1]["configuration"] for _ in range(resets - 1)]
        return plates

    first = drawn(3)
    assert first == drawn(3)  # reproducible from the reset's seed
    assert first != drawn(4)
    assert len(set(first)) == len(first)  # a new plate each reset
    env = learn.make_env(5, "cells-cover")()
    assert isinstance(env.env.env, learn.TuningPlates)
    assert env.observation_space["unseen"].shape == (19, 61)


def test_a_coverage_scorer_reads_unseen_and_the_earlier_designs_load_as_trained(monkeypatch):
    torch = pytest.importorskip("torch")  # the learn extra: not in CI
    learn = _load("learn", monkeypatch)
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    from learn_cells import CellScorer

    space = learn.feature_space(learn.BUDGET, coverage=True)
    scorer, plain = CellScorer(space), CellScorer(learn.feature_space(learn.BUDGET))
    assert scorer.body[0].in_channels == 4 and plain.body[0].in_channels == 3
    assert scorer.maps == ["probability", "variance", "unseen"]
    obs = {key: torch.as_tensor(value[None]) for key, value in space.sample().items()}
    obs["presses"] = torch.nn.functional.one_hot(obs["presses"], space["presses"].n).float()
    before = scorer(obs)[0, : scorer.cells]
    obs["unseen"] = 1.0 - obs["unseen"]
    assert not torch.allclose(before, scorer(obs)[0, : scorer.cells])


def test_learn_evaluate_merges_each_policys_episodes(monkeypatch, tmp_path):
    import argparse

    from palpate.sim.plate import BeadConfiguration, bundled_configurations

    learn = _load("learn", monkeypatch)
    monkeypatch.setattr(learn, "EVALUATION", tmp_path / "learn.json")
    first = bundled_configurations()[0]
    monkeypatch.setattr(
        learn, "plates", lambda sets: {"bundled": {first.stem: BeadConfiguration.read(first)}}
    )
    args = {"sets": "bundled", "seeds": 1, "first_seed": 0, "store_as": None, "model": []}
    learn.evaluate(argparse.Namespace(policies="random", **args))
    report = json.loads((tmp_path / "learn.json").read_text())
    episode = report["episodes"]["random"][f"bundled/{first.stem}/0"]
    assert set(episode["metrics"]) == {"8", "16", "32"}
    assert len(episode["presses"]) == learn.BUDGET.total
    assert report["runs"]["random"]["model"] is None  # no policy file: a catalog policy
    with pytest.raises(SystemExit, match="--model names designs"):
        learn.evaluate(argparse.Namespace(policies="random", **(args | {"model": ["nope=x"]})))
    with pytest.raises(SystemExit, match="DESIGN=PATH"):
        learn.evaluate(argparse.Namespace(policies="random", **(args | {"model": ["cells.pt"]})))


def test_learn_reports_later_seeds_apart_as_a_replication(monkeypatch):
    learn = _load("learn", monkeypatch)

    def episodes(ap):
        metrics = {str(k): {m: ap for m in learn.METRICS} for k in learn.MARKS}
        return {"metrics": metrics, "presses": [[50.0 + i, 40.0] for i in range(24)]}

    # ppo ahead of random on seeds 0-2 by 0.1, behind on seeds 3-4 by 0.2 (random: 0.5).
    report = {"episodes": {"random": {}, "ppo-cells-ap": {}}}
    for plate in range(6):
        for seed in range(5):
            key = f"heldout/p{plate}/{seed}"
            report["episodes"]["random"][key] = episodes(0.5)
            report["episodes"]["ppo-cells-ap"][key] = episodes(0.6 if seed < 3 else 0.3)
    text = learn.tables(report)
    main, replication = text.split("**Replication**")
    assert "| ppo-cells-ap | 18 | 0.600 |" in main  # the tables: seeds 0-2 only
    assert "18/18 (100%), mean +0.100" in main
    assert "heldout, seeds 3-4 | 0/12 (0%), mean -0.200" in replication
    assert "**Replication**" not in learn.tables(
        {
            "episodes": {
                n: {k: e for k, e in eps.items() if learn.judged(k, "heldout")}
                for n, eps in report["episodes"].items()
            }
        }
    )


def test_learn_loads_a_trained_cell_scorer_and_acts_as_sb3_does(monkeypatch, tmp_path):
    pytest.importorskip("stable_baselines3")  # the learn extra (torch): not in CI
    learn = _load("learn", monkeypatch)
    cells = _load("learn_cells", monkeypatch)
    wrapped = learn.CellActions(learn.Features(_learning_env(learn)))
    model = _tiny_ppo(cells.CellPolicy, wrapped)
    assert isinstance(model.policy.action_net, cells.nn.Identity)
    first = model.policy.features_extractor.score.weight.detach().clone()
    model.learn(total_timesteps=8)
    assert not np.array_equal(
        first.numpy(), model.policy.features_extractor.score.weight.detach().numpy()
    )
    path = tmp_path / "cells.pt"
    model.policy.save(str(path))
    policy = learn.LearnedCells(cells.load_scores(str(path)), 400.0, sample=False)
    obs, _ = wrapped.reset(seed=3)
    for _ in range(3):
        action, _ = model.predict(obs, deterministic=True)
        x, y = policy.choose(wrapped.unwrapped.planning_state)
        np.testing.assert_allclose((x, y), wrapped.centres[int(action)], atol=1e-9)
        obs, *_ = wrapped.step(action)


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
    # bound at +8: the benchmark's 8 prior presses and 8 more, x 3.21 holes / 340
    assert bundled[2] == f"{16 * 3.214337687243833 / 340:.2f}"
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
    fresh = heldout.empty_plan(["raster"], 30, heldout.Budget(2, 2, 2), first=1000)
    assert list(fresh.seeds) == list(range(1000, 1030))
    named = heldout.argparse.Namespace(empty_first=1000, empty_seeds=30)
    assert heldout._seeds(named) == "30 seeds (1000-1029)"
    assert heldout._seeds(heldout.argparse.Namespace(empty_first=0, empty_seeds=30)) == "30 seeds"


def test_heldout_pairs_say_how_much_of_the_won_share_any_policy_could_reach(monkeypatch, tmp_path):
    heldout = _load("heldout", monkeypatch)
    from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult

    def episode(policy, plate, seed, recall, ap):
        series = {"ap_clusters": [ap] * 72, "recall_groups": [recall] * 72}
        phases = ["prior"] * 8 + ["exploration"] * 64
        key = f"{plate}/{policy}/s{seed}"
        return EpisodeSummary(key, plate, policy, seed, phases, series, None, {}, 1.0, 2, [0])

    summaries = []
    for i in range(10):  # the raster finds every group on 6 of 10 plates: 40 % winnable
        raster = 1.0 if i < 6 else 0.5
        summaries.append(episode("raster", f"p{i}", 0, raster, 0.2))
        summaries.append(episode("best", f"p{i}", 0, 1.0, 0.3 + 0.01 * i))
        summaries.append(episode("random", f"p{i}", 0, 0.0, 0.1))
    lines, met, out_of_reach = heldout.paired(SweepResult(tmp_path, summaries), "best")
    assert not met and out_of_reach == [f"raster +{k} (40%)" for k in heldout.MARKS]
    raster_groups = next(line for line in lines if line.startswith("| raster | groups"))
    assert "4/6/0 (40%; 40%)" in raster_groups
    assert "| raster | AP | 10/0/0 (100%), p=" in "\n".join(lines)
    targets = heldout.target_lines("best", met, {}, {}, 0, "30 seeds", out_of_reach)
    assert "no policy could win that share against raster +8 (40%)" in targets[0]
    assert heldout._report_only_note(True, 5, 9).startswith(", tables of the 5 of 9")
    assert (
        heldout._report_only_note(True, 9, 9)
        == ", tables written again from the recorded episodes."
    )
    recorded = tmp_path / "results.json"
    recorded.write_text(json.dumps({"wall_s": 875.0}))
    assert heldout._recorded_wall(recorded, 1.0) == 875.0
    assert heldout._recorded_wall(tmp_path / "none.json", 1.0) == 1.0


def test_heldout_fourth_set_and_the_reference_calibration_have_their_own_runs_and_blocks(
    monkeypatch,
):
    heldout = _load("heldout", monkeypatch)
    third, fourth = heldout.SETS["third"], heldout.SETS["fourth"]
    assert fourth.seed not in {s.seed for name, s in heldout.SETS.items() if name != "fourth"}
    assert list(fourth.draw(1, 4)) == list(third.draw(1, 4))  # the third's make-up
    assert heldout.under_foam(third, "paper") == third  # the third set's block stays as it was
    reference = heldout.under_foam(fourth, "reference")
    assert reference.script == "benchmarks/heldout.py --set fourth --foam reference"
    assert reference.out != fourth.out and reference.results != fourth.results
    assert reference.results.name == "heldout-fourth-reference.json"
    assert reference.seed == fourth.seed and reference.methods == fourth.methods
    sixth, fifth = heldout.SETS["sixth"], heldout.SETS["fifth"]
    assert sixth.seed not in {s.seed for name, s in heldout.SETS.items() if name != "sixth"}
    assert list(sixth.draw(3, 12)) == list(fifth.draw(3, 12))  # the fifth's make-up
    assert sixth.out != fifth.out and sixth.results.name == "heldout-sixth.json"
    seventh = heldout.SETS["seventh"]
    assert seventh.seed not in {s.seed for name, s in heldout.SETS.items() if name != "seventh"}
    assert list(seventh.draw(3, 12)) == list(fifth.draw(3, 12))  # the fifth's make-up
    assert seventh.out.name == "heldout-seventh" and "search-footprint-paced" in seventh.methods
    eighth = heldout.SETS["eighth"]
    assert eighth.seed not in {s.seed for name, s in heldout.SETS.items() if name != "eighth"}
    assert list(eighth.draw(3, 12)) == list(fifth.draw(3, 12))
    assert eighth.out.name == "heldout-eighth" and "search-footprint-paced" in eighth.methods
    ninth = heldout.SETS["ninth"]
    assert ninth.seed not in {s.seed for name, s in heldout.SETS.items() if name != "ninth"}
    assert list(ninth.draw(3, 12)) == list(fifth.draw(3, 12))
    assert ninth.script == "benchmarks/heldout.py --set ninth"
    assert ninth.results.name == "heldout-ninth.json" and ninth.out.name == "heldout-ninth"
    again = heldout.as_rerun(fifth, "footprint96", heldout.RERUNS["footprint96"])
    assert again.script == "benchmarks/heldout.py --set fifth --rerun footprint96"
    assert again.results.name == "heldout-fifth-footprint96.json" and again.out != fifth.out
    assert list(again.draw(3, 12)) == list(fifth.draw(3, 12)) and again.seed == fifth.seed


def test_heldout_families_run_a_part_of_a_set_into_its_own_run_and_block(monkeypatch):
    heldout = _load("heldout", monkeypatch)
    fifth = heldout.under_foam(heldout.SETS["fifth"], "reference")
    lone = heldout.only_families(fifth, ["single", "sparse"])
    whole = fifth.draw(3, 12)
    part = lone.draw(3, 12)
    assert part == {n: c for n, c in whole.items() if n.split("-")[0] in ("single", "sparse")}
    assert len(part) == 24
    assert lone.out.name == "heldout-fifth-reference-single-sparse"
    assert lone.results.name == "heldout-fifth-reference-single-sparse.json"
    assert lone.script.endswith("--foam reference --families single,sparse")
    assert lone.seed == fifth.seed
    with pytest.raises(SystemExit, match="unknown"):
        heldout.only_families(fifth, ["single", "blobs"])


def test_groups_tuning_draws_tuning_plates_and_refuses_held_out_seeds(monkeypatch):
    tuning = _load("groups_tuning", monkeypatch)
    plates = tuning.plates(7)
    families = [tuning.family(name) for name in plates]
    assert len(plates) == 16 and families.count("sparse") == families.count("single") == 4
    assert "empty" not in families
    for seed in (14142, 61803, 57721, 27182, 22360, 24494):
        with pytest.raises(SystemExit, match="held-out"):
            tuning.plates(seed)


def test_paper_versions_pairs_the_same_episodes_and_reads_direction(monkeypatch, tmp_path):
    """Identical episodes tie (no p-value); a lower cross-entropy under the new version wins."""
    from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult

    versions = _load("paper_versions", monkeypatch)

    def summary(seed: int, ce: float, ap: float) -> EpisodeSummary:
        series = {"ce_clusters": [0.7] * 8 + [ce], "ap_clusters": [0.2] * 8 + [ap]}
        phases = ["prior"] + ["exploration"] * 8
        return EpisodeSummary(
            f"c01/proposed/s{seed}", "c01", "proposed", seed, phases, series, None, {}, 1.0
        )

    old = SweepResult(tmp_path, [summary(s, 0.5, 0.3) for s in range(6)])
    new = SweepResult(tmp_path, [summary(s, 0.5 - 0.01 * (s + 1), 0.3) for s in range(6)])
    rows = {(r.metric, r.mark): r for r in versions.rows(old, new)}
    ce, ap = rows[("ce_clusters", 8)], rows[("ap_clusters", 8)]
    assert (ce.pairs, ce.differing, ce.new_won) == (6, 6, 6)
    assert ce.new_mean == pytest.approx(0.5 - 0.035) and ce.old_mean == pytest.approx(0.5)
    assert ce.p_value == pytest.approx(0.03125)  # exact two-sided signed-rank, all 6 one way
    assert (ap.differing, ap.new_won, np.isnan(ap.p_value)) == (0, 0, True)
    assert rows[("ce_clusters", 0)].differing == 0
    assert ("ce_clusters", 16) not in rows  # a mark past the series is not a row
    assert rows[("ce_clusters", None)].new_mean == ce.new_mean
    assert "| proposed | ce_clusters | +8 |" in versions.markdown(list(rows.values()))


def test_groups_tuning_keeps_each_calibrations_runs_results_and_section_apart(monkeypatch):
    tuning = _load("groups_tuning", monkeypatch)
    # The paper calibration's (the default) stay where they were written before --foam.
    assert tuning.foam_suffix("paper") == ""
    assert tuning.results_path("paper") == tuning.RESULTS
    assert tuning.section("paper") == "benchmarks/groups_tuning.py"
    assert tuning.foam_suffix("reference") == "-reference"
    assert tuning.results_path("reference").name == "groups-tuning-reference.json"
    assert tuning.section("reference") != tuning.section("paper")
    rig = tuning.calibrated_rig("reference")
    assert rig.keywords == {"calibration": "reference"}


def test_groups_tuning_runs_print_and_only_a_report_writes_into_its_tagged_section(
    monkeypatch, capsys
):
    tuning = _load("groups_tuning", monkeypatch)
    written, ran = [], []
    monkeypatch.setattr(tuning, "run", lambda *args: ran.append(args))
    monkeypatch.setattr(tuning, "report", lambda *args: ["| the tables |"])
    monkeypatch.setattr(tuning, "publish", lambda *args: written.append(args))
    monkeypatch.setattr(sys, "argv", ["groups_tuning.py", "--policies", "raster"])
    tuning.main()
    assert ran and not written and "| the tables |" in capsys.readouterr().out
    monkeypatch.setattr(
        sys, "argv", ["groups_tuning.py", "--report", "--tag", "mapped", "--policies", "raster"]
    )
    tuning.main()
    results, _, _, lines, block = written[0]
    assert block == "benchmarks/groups_tuning.py --tag mapped" and lines == ["| the tables |"]
    assert results.name == "groups-tuning-mapped.json" and len(ran) == 1


def test_groups_tuning_pairs_against_the_named_policies_and_pairs_iou_when_asked(monkeypatch):
    tuning = _load("groups_tuning", monkeypatch)
    from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult

    def episode(policy, seed, value):
        series = {m: [value] * 104 for m in ("ap_clusters", "recall_groups", "iou_clusters")}
        phases = ["prior"] * 8 + ["exploration"] * 96
        key = f"dense-0.t7/{policy}/s{seed}"
        return EpisodeSummary(key, "dense-0.t7", policy, seed, phases, series, None, {}, 1.0, 1)

    policies = ["raster", "a", "b"]
    summaries = [
        episode(p, i, 0.1 * (k + 1) + 0.01 * i) for k, p in enumerate(policies) for i in range(3)
    ]
    monkeypatch.setattr(tuning, "gathered", lambda *a, **k: SweepResult(tuning.OUT, summaries))
    monkeypatch.setattr(tuning, "lone_lines", lambda *a: [])
    lines = tuning.report(policies, [7], against=["raster", "a"], iou=True)
    pairs = [line.split(" | ")[0:2] for line in lines if " vs " in line]
    assert pairs == [
        ["| a vs raster", "AP"], ["| a vs raster", "groups found"], ["| a vs raster", "IoU"],
        ["| b vs raster", "AP"], ["| b vs raster", "groups found"], ["| b vs raster", "IoU"],
        ["| b vs a", "AP"], ["| b vs a", "groups found"], ["| b vs a", "IoU"],
    ]  # fmt: skip
    assert any(line.startswith("| dense | ") for line in lines)  # presses until IoU >= 0.5
    plain = tuning.report(policies, [7])
    assert not any("IoU" in line.split(" | ")[1] for line in plain if " vs " in line)


def test_empty_plate_counts_false_groups_and_bounds_their_rate(monkeypatch, tmp_path):
    from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult

    empty = _load("empty_plate", monkeypatch)
    assert empty.seed_range("1000-1029") == range(1000, 1030)
    for bad in ("1000", "30-a", "40-30"):
        with pytest.raises(SystemExit, match="--seeds"):
            empty.seed_range(bad)
    # No false group in n episodes: the bound solves (1 - p)^n = 0.05.
    assert empty.upper_bound(0, 30) == pytest.approx(1 - 0.05 ** (1 / 30))
    # One in n: P(at most 1 | p) = 0.05, from the binomial distribution directly.
    p = empty.upper_bound(1, 30)
    assert (1 - p) ** 30 + 30 * p * (1 - p) ** 29 == pytest.approx(0.05)

    def summary(seed: int, area: float) -> EpisodeSummary:
        return EpisodeSummary(
            f"empty-0/raster/s{seed}", "empty-0", "raster", seed, ["prior"],
            {"fp_area_mm2": [area]}, None, {}, 1.0,
        )  # fmt: skip

    result = SweepResult(tmp_path, [summary(1000, 0.0), summary(1001, 12.5), summary(1002, 0.0)])
    lines, rows = empty.table(result)
    assert rows["raster"]["false"] == 1 and rows["raster"]["seeds"] == [1001]
    assert lines[-1].startswith("| raster | 1/3 | 1001 | 12 |")


def test_site_maps_scores_every_episode_once_and_reads_the_scores_back(monkeypatch, tmp_path):
    from palpate.explore.method.catalog import PolicySpec
    from palpate.explore.method.settings import Budget, EpisodeSettings
    from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
    from palpate.explore.sweeps.site_scores import site_series
    from palpate.sim.families import generate_family
    from palpate.sim.rig import sim_rig

    site_maps = _load("site_maps", monkeypatch)
    with pytest.raises(SystemExit, match="no recorded runs"):
        site_maps.scored(tmp_path / "not-run", workers=1)
    plate = generate_family("lines", 3).to_text()
    settings = EpisodeSettings(metric_step_mm=1.0, save_images=False)
    specs = [PolicySpec("raster"), PolicySpec("random")]
    plan = SweepPlan({"lines-0": plate}, specs, range(1), Budget(2, 2, 2), settings)
    run_sweep(plan, tmp_path / "plates-1", sim_rig, engine="inline")
    first, computed = site_maps.scored(tmp_path, workers=1)
    assert computed == 2
    assert list(first) == ["plates-1"] and [s.policy for s in first["plates-1"]] == [
        "raster",
        "random",
    ]
    raster = first["plates-1"][0]
    episode = tmp_path / "plates-1" / "episodes" / "lines-0" / "raster" / "s0"
    expected = site_series(episode, full_at=(2 + 8,))
    assert json.dumps(raster.series["iou_clusters"]) == json.dumps(expected["iou_clusters"])
    assert raster.series["ce_clusters"]  # the classifier's own metrics stay beside them

    def refuse(*args, **kwargs):
        raise AssertionError("every episode was scored already")

    monkeypatch.setattr(site_maps, "ProcessPoolExecutor", refuse)
    again, computed = site_maps.scored(tmp_path, workers=1)
    assert computed == 0
    assert json.dumps(again["plates-1"][1].series) == json.dumps(first["plates-1"][1].series)
    # A line cut short by a stop is scored again, not read.
    cache = tmp_path / site_maps.SCORES
    cache.write_text(cache.read_text().splitlines()[0] + '\n{"episode": "plates-1/li')
    monkeypatch.undo()
    site_maps = _load("site_maps", monkeypatch)
    assert site_maps.scored(tmp_path, workers=1)[1] == 1
    rows = [json.loads(line) for line in cache.read_text().splitlines()]  # none damaged
    assert [r["episode"] for r in rows] == [
        "plates-1/lines-0/raster/s0",
        "plates-1/lines-0/random/s0",
    ]


def test_lone_coverage_reads_each_lone_episodes_presses_and_beads(monkeypatch, tmp_path):
    from palpate.explore.method.catalog import PolicySpec
    from palpate.explore.method.settings import Budget, EpisodeSettings
    from palpate.explore.sweeps.bounds import first_reaching, hole_shares
    from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
    from palpate.sim.families import generate_family
    from palpate.sim.params import measured_footprint
    from palpate.sim.plate import BeadConfiguration
    from palpate.sim.rig import sim_rig

    lone = _load("lone_coverage", monkeypatch)
    plates = {"single-0": generate_family("single", 5).to_text()}
    plates["lines-0"] = generate_family("lines", 3).to_text()  # not a lone plate: left out
    settings = EpisodeSettings(metric_step_mm=1.0, save_images=False)
    plan = SweepPlan(plates, [PolicySpec("raster")], range(1), Budget(2, 2, 2), settings)
    run_sweep(plan, tmp_path / "plates", sim_rig, engine="inline")
    (episode,) = lone.lone_episodes(tmp_path / "plates", "paper")
    assert (episode.family, episode.policy, episode.beads) == ("single", "raster", 1)
    directory = tmp_path / "plates" / "episodes" / "single-0" / "raster" / "s0"
    presses, _ = lone._presses(directory)
    assert presses.shape == (6, 2)
    bead = BeadConfiguration.parse(plates["single-0"]).centres_mm()
    footprint = measured_footprint(12.0, "paper")
    np.testing.assert_allclose(episode.distances[:, 0], np.hypot(*(presses - bead[0]).T))
    check = lone.felt_check([episode], footprint)  # six presses: no bin holds enough
    assert check[1] == "|---|---|---|---|---|" and len(check) == 2
    holes = hole_shares(footprint, presses, lone._holes(lone.PlateGeometry()))
    assert episode.anywhere == first_reaching(holes.mean(axis=1))  # one bead: the mean share
    assert episode.bound == pytest.approx(340 / 3.21 * 0.5, rel=0.01)
    assert (episode.felt is None) == (episode.first_felt[0] is None)


def _by_hole(footprint, out, holes, around):
    """`footprint.by_hole` on one seed at 12 mm, one process; its results."""
    import argparse

    args = argparse.Namespace(
        holes=holes, depths="12", seeds=1, foam="paper", out=out, workers=1, around=around
    )
    footprint.by_hole(args)
    return json.loads(out.read_text())


@pytest.mark.slow
def test_footprint_by_hole_measures_each_hole_and_tests_them_together(monkeypatch, tmp_path):
    footprint = _load("footprint", monkeypatch)
    results = _by_hole(footprint, tmp_path / "holes.json", "5,17;2,4", around=False)
    assert list(results["holes"]) == ["5,17", "2,4"]
    for curve in results["holes"].values():
        assert curve["presses"] == [3] * 21  # one seed, three directions
        assert curve["felt"][0] == 3  # a press on the bead feels it
    steep = results["steep"]["6"]
    assert steep["presses"] == [3, 3]
    assert steep["felt"] == [c["felt"][12] for c in results["holes"].values()]


@pytest.mark.slow
def test_footprint_around_presses_every_quadrant_and_sets_axes_against_diagonals(
    monkeypatch, tmp_path
):
    footprint = _load("footprint", monkeypatch)
    results = _by_hole(footprint, tmp_path / "around.json", "5,17", around=True)
    curve = results["holes"]["5,17"]
    assert curve["presses"] == [8] * 21  # one seed, eight directions
    assert set(curve["by_direction"]) == set(footprint.AXES) | set(footprint.DIAGONALS)
    rows = results["axes_against_diagonals"]
    for k, offset in enumerate(footprint.offsets().tolist()):
        share = curve["felt"][k] / 8
        if f"{offset:g}" not in rows:  # only where the curve is steep
            assert not 0.02 < share < 0.98
            continue
        row = rows[f"{offset:g}"]
        axes = sum(curve["by_direction"][name][k] for name in footprint.AXES)
        assert row["axes_presses"] == row["diagonals_presses"] == 4
        assert row["axes"] == axes / 4
        assert row["axes"] * 4 + row["diagonals"] * 4 == curve["felt"][k]
        assert 0.0 <= row["fisher_p"] <= 1.0
    assert rows and curve["felt"][0] == 8 and "0" not in rows  # on the bead: felt every time


def test_pooled_sets_are_named_as_heldout_ran_them_and_keep_their_plates_apart(
    monkeypatch, tmp_path
):
    pooled = _load("pooled", monkeypatch)
    from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult

    again = pooled.named_set("fifth:footprint96", "reference")
    assert again.out.name == "heldout-fifth-reference-footprint96"
    assert pooled.named_set("sixth", "paper") == pooled.SETS["sixth"]
    for wrong in ("tenth", "fifth:nope"):
        with pytest.raises(SystemExit, match="--sets: unknown"):
            pooled.named_set(wrong, "paper")
    held = pooled.SETS["sixth"]._replace(out=tmp_path / "run")
    with pytest.raises(SystemExit, match="has no run"):
        pooled.episodes(held, "sixth")
    (tmp_path / "run" / "plates-1").mkdir(parents=True)
    one = EpisodeSummary("single-0/raster/s0", "single-0", "raster", 0, [], {}, None, {}, 1.0)
    monkeypatch.setattr(pooled, "load_sweep", lambda d: SweepResult(d, [one]))
    renamed = pooled.episodes(held, "sixth")
    assert [s.configuration for s in renamed] == ["sixth/single-0"] and one.configuration == (
        "single-0"
    )


def test_refit_replay_replays_a_recorded_episode_with_and_without_the_carried_curvature(
    monkeypatch, tmp_path
):
    from palpate.explore.method.gp import GPParams

    replay = _load("refit_replay", monkeypatch)
    rng = np.random.default_rng(4)
    X = rng.uniform(0, 90, (24, 2))
    y = (np.hypot(X[:, 0] - 45, X[:, 1] - 45) < 25).astype(float)
    gp, steps = GPParams().build(), []
    for n in range(1, 25):  # the episode as recorded: one point a press, the paper's refit
        gp.add(X[n - 1 : n], y[n - 1 : n])
        steps.append(json.dumps({"n_train": n, "theta": list(gp.theta)}))
    (tmp_path / "steps.jsonl").write_text("\n".join(steps) + "\n")
    np.savez(tmp_path / "training.npz", X=X, y=y)
    new, old = replay.replay(tmp_path, True), replay.replay(tmp_path, False)
    assert max(old["recorded"]) == 0.0  # without the curvature: the recorded refits, exactly
    assert len(new["evaluations"]) == 24 and min(new["evaluations"]) >= 1
    assert sum(new["evaluations"]) < sum(old["evaluations"])
    lower = (np.array(old["lml"]) - new["lml"]) / np.maximum(1, np.abs(old["lml"]))
    assert lower.max() < 1e-9  # the carried search never ends at a worse optimum
