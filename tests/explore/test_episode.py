"""The episode loop (explore.episode): steps, budgets, metrics, resume and bad input.

Also tests `explore.seeding`, `explore.runs.recorder` (no test file of their own).
"""

import numpy as np
import pytest

from palpate.explore import ConfigurationError, DataError, WorkspaceError
from palpate.explore.episode import run_episode
from palpate.explore.method.policies import ProposedPolicy, RandomPolicy
from palpate.explore.method.settings import Budget, EpisodeSettings, default_snapshots
from palpate.explore.runs.results import load_result
from tests.explore.analytic_rig import DiscRig, cluster_centres

FAST = EpisodeSettings(metric_step_mm=1.0)
SMALL = Budget(prior=4, exploration=6, mapping=6)


def _rig(**kw):
    return DiscRig(cluster_centres(), noise_mm=0.2, **kw)


def test_phases_follow_the_budget_and_metrics_are_recorded():
    records = []
    result = run_episode(
        _rig(), ProposedPolicy(), seed=0, budget=SMALL, settings=FAST, on_step=records.append
    )
    assert [s.phase for s in result.steps] == ["prior"] * 4 + ["exploration"] * 6 + ["mapping"] * 6
    assert records == result.steps
    assert all(s.metrics is not None for s in result.steps)
    assert set(result.baseline_ce) == {"clusters", "beads"}
    assert result.final.probability.shape == result.grid.shape == (91, 301)
    assert result.X.shape[0] == result.steps[-1].n_train == len(result.y)
    travel = np.sum(np.hypot(*np.diff(result.presses, axis=0).T))
    assert result.steps[-1].travel_mm == pytest.approx(travel)


def test_mapping_presses_find_more_beads_than_random():
    hits = {}
    for policy in (ProposedPolicy(), RandomPolicy()):
        result = run_episode(_rig(), policy, seed=2, budget=Budget(8, 12, 20), settings=FAST)
        mapping = [s for s in result.steps if s.phase == "mapping"]
        hits[policy.name] = sum(s.n_clusters > 0 for s in mapping)
    assert hits["proposed"] > hits["random"]


def test_same_seed_same_episode_and_different_seed_differs():
    a = run_episode(_rig(), RandomPolicy(), seed=5, budget=SMALL, settings=FAST)
    b = run_episode(_rig(), RandomPolicy(), seed=5, budget=SMALL, settings=FAST)
    c = run_episode(_rig(), RandomPolicy(), seed=6, budget=SMALL, settings=FAST)
    np.testing.assert_array_equal(a.presses, b.presses)
    np.testing.assert_array_equal(a.final.probability, b.final.probability)
    assert not np.array_equal(a.presses, c.presses)


def test_variance_stop_ends_exploration_early():
    result = run_episode(
        _rig(),
        ProposedPolicy(),
        seed=0,
        settings=FAST,
        budget=Budget(prior=8, exploration=30, mapping=2, variance_stop=1e6),
    )
    assert result.phase_counts() == {"prior": 8, "exploration": 0, "mapping": 2}


def test_metrics_every_and_no_ground_truth():
    sparse = EpisodeSettings(metric_step_mm=1.0, metrics_every=5)
    result = run_episode(_rig(), RandomPolicy(), seed=0, budget=SMALL, settings=sparse)
    measured = [i + 1 for i, s in enumerate(result.steps) if s.metrics is not None]
    assert measured == [5, 10, 15, 16]

    class Blind(DiscRig):
        def ground_truth(self, grid):
            return None

    blind = run_episode(
        Blind(cluster_centres()), RandomPolicy(), seed=0, budget=SMALL, settings=FAST
    )
    assert blind.baseline_ce is None and all(s.metrics is None for s in blind.steps)


def test_snapshots_follow_the_papers_figures():
    assert default_snapshots(Budget()) == (8, 16, 24, 40, 56, 72, 88, 152)
    result = run_episode(_rig(), RandomPolicy(), seed=0, budget=Budget(8, 8, 8), settings=FAST)
    assert sorted(result.snapshots) == [8, 16, 24]
    assert result.snapshots[24].probability.shape == result.grid.shape


def test_a_policy_outside_the_workspace_is_refused_before_pressing():
    class Wild(RandomPolicy):
        def choose(self, state):
            return (400.0, 10.0)

    rig = _rig()
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        run_episode(rig, Wild(), seed=0, budget=SMALL, settings=FAST)
    assert rig.presses == []


def test_bad_seed_and_budget():
    with pytest.raises(ConfigurationError, match="seed"):
        run_episode(_rig(), RandomPolicy(), seed=-1)
    with pytest.raises(ConfigurationError, match=r"budget\.prior"):
        Budget(prior=-1)
    with pytest.raises(ConfigurationError, match="at least one press"):
        Budget(0, 0, 0)


def _interrupt_after(k):
    def callback(record):
        if record.index == k - 1:
            raise KeyboardInterrupt

    return callback


def _resume(rig, policy, run_dir, seed):
    return run_episode(
        rig, policy, seed=seed, budget=SMALL, settings=FAST, run_dir=run_dir, resume=True
    )


def _run_until_interrupted(k, rig, policy, run_dir, **kwargs):
    """Run an episode into ``run_dir`` that Ctrl-C stops after ``k`` presses."""
    kwargs = {"budget": SMALL, "settings": FAST, **kwargs}
    with pytest.raises(KeyboardInterrupt):
        run_episode(rig, policy, run_dir=run_dir, on_step=_interrupt_after(k), **kwargs)


@pytest.mark.parametrize("policy_class", [ProposedPolicy, RandomPolicy])
def test_an_interrupted_run_resumes_to_the_same_result(tmp_path, policy_class):
    budget = Budget(4, 6, 8)
    full = run_episode(
        _rig(), policy_class(), seed=3, budget=budget, settings=FAST, run_dir=tmp_path / "full"
    )
    _run_until_interrupted(7, _rig(), policy_class(), tmp_path / "cut", seed=3, budget=budget)
    rig = _rig()
    resumed = run_episode(
        rig,
        policy_class(),
        seed=3,
        budget=budget,
        settings=FAST,
        run_dir=tmp_path / "cut",
        resume=True,
    )
    assert resumed.resumed_from == 7 and len(rig.presses) == 18 - 7
    np.testing.assert_array_equal(resumed.presses, full.presses)
    np.testing.assert_array_equal(resumed.final.probability, full.final.probability)
    np.testing.assert_array_equal(resumed.final.height, full.final.height)
    assert [s.metrics for s in resumed.steps] == [s.metrics for s in full.steps]
    lines = (tmp_path / "cut" / "steps.jsonl").read_text().splitlines()
    assert len(lines) == 18


def test_resume_after_a_power_cut_mid_line_and_mid_touch(tmp_path):
    budget = Budget(4, 4, 4)
    full = run_episode(_rig(), ProposedPolicy(), seed=1, budget=budget, settings=FAST)
    run_dir = tmp_path / "run"
    _run_until_interrupted(6, _rig(), ProposedPolicy(), run_dir, seed=1, budget=budget)
    steps = run_dir / "steps.jsonl"
    steps.write_bytes(steps.read_bytes()[:-10])  # the 6th line is cut short
    touch = run_dir / "touches" / "00005.npz"
    touch.write_bytes(touch.read_bytes()[:100])  # and so is the 6th touch
    rig = _rig()
    resumed = run_episode(
        rig, ProposedPolicy(), seed=1, budget=budget, settings=FAST, run_dir=run_dir, resume=True
    )
    assert resumed.resumed_from == 5 and len(rig.presses) == 12 - 5
    np.testing.assert_array_equal(resumed.presses, full.presses)
    assert list(run_dir.glob("steps.jsonl.*")), "the damaged steps file is kept"


def test_resume_with_other_settings_or_another_rig_is_refused(tmp_path):
    run_dir = tmp_path / "run"
    run_episode(_rig(), RandomPolicy(), seed=1, budget=SMALL, settings=FAST, run_dir=run_dir)
    with pytest.raises(ConfigurationError, match=r"run.seed = 1"):
        _resume(_rig(), RandomPolicy(), run_dir, seed=2)
    with pytest.raises(ConfigurationError, match=r"rig.identity.seed"):
        _resume(_rig(seed=9), RandomPolicy(), run_dir, seed=1)
    with pytest.raises(ConfigurationError, match="already holds a run"):
        run_episode(_rig(), RandomPolicy(), seed=1, budget=SMALL, settings=FAST, run_dir=run_dir)


def test_a_run_directory_from_another_configuration_diverges(tmp_path):
    run_dir = tmp_path / "run"
    run_episode(_rig(), RandomPolicy(), seed=1, budget=SMALL, settings=FAST, run_dir=run_dir)
    # Rewrite press 2 as if it had gone elsewhere.
    from palpate.explore.runs.journal import RunDirectory

    run = RunDirectory.open(run_dir)
    path = run.touch_path(2)
    arrays = dict(np.load(path, allow_pickle=False))
    arrays["position"] = arrays["position"] + 1.0
    np.savez_compressed(path, **arrays)
    with pytest.raises(DataError, match="does not belong to this configuration"):
        _resume(_rig(), RandomPolicy(), run_dir, seed=1)


def test_load_result_reads_back_what_the_run_wrote(tmp_path):
    run_dir = tmp_path / "run"
    result = run_episode(
        _rig(), ProposedPolicy(), seed=4, budget=Budget(8, 8, 8), settings=FAST, run_dir=run_dir
    )
    loaded = load_result(run_dir)
    assert loaded.steps == result.steps
    np.testing.assert_array_equal(loaded.final.probability, result.final.probability)
    assert sorted(loaded.snapshots) == sorted(result.snapshots)
    assert loaded.baseline_ce == result.baseline_ce
    np.testing.assert_array_equal(loaded.truth.clusters, result.truth.clusters)
    np.testing.assert_array_equal(loaded.truth.height, result.truth.height)
    assert (run_dir / "topography.ply").is_file()


def test_load_result_of_an_unfinished_run_gives_its_steps(tmp_path):
    run_dir = tmp_path / "run"
    _run_until_interrupted(5, _rig(), RandomPolicy(), run_dir, seed=0)
    loaded = load_result(run_dir)
    assert len(loaded.steps) == 5 and loaded.truth is not None
    assert loaded.final.probability.shape == loaded.grid.shape


def test_rig_artifacts_are_stored_once_with_the_run(tmp_path):
    class Camera(DiscRig):
        def __init__(self, frame_value, **kw):
            super().__init__(cluster_centres(), noise_mm=0.2, **kw)
            self.frame_value = frame_value

        def artifacts(self):
            return {"reference_frame": np.full((4, 4), self.frame_value, dtype=np.uint8)}

    run_dir = tmp_path / "run"
    _run_until_interrupted(3, Camera(7), RandomPolicy(), run_dir, seed=0)
    stored = np.load(run_dir / "rig.npz", allow_pickle=False)["reference_frame"]
    assert stored.dtype == np.uint8 and np.all(stored == 7)
    run_episode(
        Camera(9), RandomPolicy(), seed=0, budget=SMALL, settings=FAST, run_dir=run_dir, resume=True
    )
    again = np.load(run_dir / "rig.npz", allow_pickle=False)["reference_frame"]
    assert np.all(again == 7), "a resumed run keeps the reference it started with"


def test_checkpoints_carry_the_full_metrics_and_the_no_information_reference():
    result = run_episode(_rig(), RandomPolicy(), seed=3, budget=Budget(4, 4, 4), settings=FAST)
    full = [i + 1 for i, s in enumerate(result.steps) if "ap_clusters" in s.metrics]
    assert full == [4, 8, 12]  # the snapshot counts and the last press
    last = result.steps[-1].metrics
    assert {"null_ce_clusters", "null_ap_clusters", "null_recall_groups"} <= set(last)
    # The reference is the map of the same presses with every label 0, from a fresh classifier.
    from palpate.explore.method.gp import probit_average
    from palpate.explore.method.metrics import average_precision

    blank = FAST.gp.build().fit(result.presses, np.zeros(len(result.presses)))
    p = probit_average(*blank.latent_grid(result.grid))
    assert last["null_ap_clusters"] == pytest.approx(average_precision(p, result.truth.clusters))


def test_the_first_press_that_felt_each_group_is_kept():
    records = []
    budget = Budget(8, 8, 8)
    result = run_episode(
        _rig(), RandomPolicy(), seed=0, budget=budget, settings=FAST, on_step=records.append
    )
    assert len(result.first_felt) >= 3  # the analytic rig's clusters fall apart in groups
    for group, index in result.first_felt.items():
        felt = records[index].observations
        points = felt.xy[felt.labels == 1]
        from palpate.explore.method.metrics import BeadGroups

        assert group in BeadGroups.of(result.truth).at(points).tolist()
        assert all(r.metrics["felt_groups"] < len(result.first_felt) for r in records[:index])


def test_exploration_stops_once_the_expected_misclassified_area_is_small():
    endless = Budget(prior=6, exploration=40, mapping=2, misclassified_stop_mm2=1e9)
    result = run_episode(_rig(), RandomPolicy(), seed=0, settings=FAST, budget=endless)
    # One exploration press always happens: the rule needs a map the exploration informed.
    assert result.phase_counts() == {"prior": 6, "exploration": 1, "mapping": 2}
    never = Budget(prior=6, exploration=5, mapping=1, misclassified_stop_mm2=1e-9)
    result = run_episode(_rig(), RandomPolicy(), seed=0, settings=FAST, budget=never)
    assert result.phase_counts()["exploration"] == 5


def test_the_rigs_footprint_reaches_every_planning_state_and_run_json(tmp_path):
    from palpate.explore import SensorFootprint
    from palpate.explore.method.footprint import Footprint
    from palpate.explore.offline.replay import ReplayRig
    from palpate.explore.runs.journal import RunDirectory

    curve = SensorFootprint((0.0, 4.0, 8.0), (10, 6, 0), (10, 10, 10), 12.0, "bench")

    class Measured(DiscRig):
        def footprint(self):
            return curve

    seen = []

    class Watching(RandomPolicy):
        def choose(self, state):
            seen.append(state.footprint)
            return super().choose(state)

    run_episode(
        Measured(cluster_centres()),
        Watching(),
        seed=0,
        budget=Budget(2, 1, 0),
        settings=FAST,
        run_dir=tmp_path / "run",
    )
    assert seen == [Footprint.of_sensor(curve)] * 3
    run = RunDirectory.open(tmp_path / "run")
    assert SensorFootprint.from_json(run.config["footprint"]) == curve
    assert ReplayRig(tmp_path / "run").footprint() == curve  # a replay reports the recorded one
    seen.clear()
    run_episode(_rig(), Watching(), seed=0, budget=Budget(1, 0, 0), settings=FAST)
    assert seen == [None]
