"""Observers, map snapshots, the Rerun live view and replay, and an operator's hand on a run.

Also tests `explore.playback`, `explore.views.live`, `explore.views.operator`,
`explore.views.watch`, `explore.views.pictures` (no test file of their own).
"""

import json
import shutil
import sys

import numpy as np
import pytest

from palpate.explore import ConfigurationError, DataError
from palpate.explore.episode import run_episode
from palpate.explore.method.policies import ProposedPolicy, RandomPolicy
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.playback import replay_run
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.views.operator import OperatorStop, ScriptedOperator, SteeredPolicy
from palpate.explore.views.watch import MapSnapshots
from tests.explore.analytic_rig import DiscRig, cluster_centres
from tests.explore.views.rrd import has_rerun, rerun_cli, rrd_entities, rrd_view_origins, verify_rrd

BUDGET = Budget(3, 3, 2)
SETTINGS = EpisodeSettings(metric_step_mm=2.0, candidate_step_mm=5.0)


class Seen:
    def __init__(self):
        self.steps = []

    def observe(self, episode, step):
        self.steps.append((len(episode.presses), step.record.index, episode.state is None))


def _run(run_dir, policy=None, **kwargs):
    return run_episode(
        DiscRig(cluster_centres(), noise_mm=0.2),
        policy or ProposedPolicy(),
        seed=1,
        budget=BUDGET,
        settings=SETTINGS,
        run_dir=run_dir,
        **kwargs,
    )


def test_observers_see_every_step_after_it_is_absorbed_and_change_nothing(tmp_path):
    seen = Seen()
    watched = _run(tmp_path / "a", observers=[seen])
    plain = _run(tmp_path / "b")
    assert seen.steps == [(i + 1, i, i == BUDGET.total - 1) for i in range(BUDGET.total)]
    np.testing.assert_array_equal(watched.presses, plain.presses)
    np.testing.assert_array_equal(watched.final.probability, plain.final.probability)


def test_map_snapshots_every_n_presses_and_at_the_last(tmp_path):
    run = RunDirectory(tmp_path / "run")  # one handle for the episode and its snapshots
    _run(run, observers=[MapSnapshots(run, 3)])
    assert run.config["run_id"] == json.loads((tmp_path / "run" / "run.json").read_text())["run_id"]
    names = [p.name for p in run.pictures()]
    assert names == ["maps_00003.png", "maps_00006.png", "maps_00008.png"]
    latest = (tmp_path / "run" / "watch" / "latest.png").read_bytes()
    assert latest == (tmp_path / "run" / "watch" / "maps_00008.png").read_bytes()
    assert latest.startswith(b"\x89PNG")
    with pytest.raises(ConfigurationError, match="every >= 1"):
        MapSnapshots(RunDirectory(tmp_path), 0)


def test_replay_shows_the_run_as_it_happened(tmp_path):
    live = Seen()
    result = _run(tmp_path / "run", observers=[live])
    replayed = Seen()
    assert replay_run(tmp_path / "run", [replayed]) == BUDGET.total
    assert replayed.steps == live.steps
    with pytest.raises(DataError, match="not a run directory"):
        replay_run(tmp_path, [replayed])
    assert result.run_dir == tmp_path / "run"


# ---------------------------------------------------------------------- the operator


def _steered(run_dir, answers, policy=None):
    operator = ScriptedOperator(answers)
    return SteeredPolicy(
        policy or ProposedPolicy(), operator, RunDirectory(run_dir), top=3
    ), operator


def test_an_operator_steers_and_every_decision_is_recorded(tmp_path):
    run_dir = tmp_path / "run"
    policy, operator = _steered(run_dir, ["2", "999,999", "120.5,40.25", "", "3"])
    result = _run(run_dir, policy)
    decisions = RunDirectory(run_dir).read_decisions()
    # Asked before each exploration and mapping press only, never in the prior.
    assert [p.step for p in operator.shown] == [3, 4, 4, 5, 6, 7]  # 4 again after a refusal
    assert [d["index"] for d in decisions] == [3, 4, 5, 6, 7]
    assert [d["answer"] for d in decisions] == [
        "candidate",
        "point",
        "accept",
        "candidate",
        "accept",
    ]
    assert [d["by"] for d in decisions] == ["operator", "operator", "policy", "operator", "policy"]
    assert "outside the workspace" in operator.refusals[0]
    assert tuple(result.presses[4]) == (120.5, 40.25)
    assert tuple(result.presses[3]) == tuple(operator.shown[0].candidates[1])
    for decision in decisions:
        assert decision["offered"][0] == decision["policy"] and len(decision["offered"]) == 3
    # An operator changes where the run presses, not its recorded settings.
    assert json.loads((run_dir / "run.json").read_text())["policy"] == ProposedPolicy().describe()


def test_a_stopped_run_resumes_with_the_operators_presses_replayed(tmp_path):
    run_dir = tmp_path / "run"
    policy, _ = _steered(run_dir, ["2", "100,30", "stop"])
    with pytest.raises(OperatorStop) as stopped:
        _run(run_dir, policy)
    assert stopped.value.step == 5
    assert RunDirectory(run_dir).touch_count() == 5
    # Resumed: the recorded decisions are replayed, not asked again; asking goes on at press 5.
    policy, operator = _steered(run_dir, ["1", "2", "1"])
    resumed = _run(run_dir, policy, resume=True)
    assert [p.step for p in operator.shown] == [5, 6, 7]
    assert resumed.resumed_from == 5
    assert tuple(resumed.presses[4]) == (100.0, 30.0)
    # The same decisions made in one go give the same run, bit for bit.
    policy, _ = _steered(tmp_path / "again", ["2", "100,30", "1", "2", "1"])
    again = _run(tmp_path / "again", policy)
    np.testing.assert_array_equal(again.presses, resumed.presses)
    np.testing.assert_array_equal(again.final.probability, resumed.final.probability)
    # Without an operator, a steered run still replays its recorded decisions.
    replay = SteeredPolicy(ProposedPolicy(), None, RunDirectory(run_dir))
    shutil.rmtree(run_dir / "watch", ignore_errors=True)
    (run_dir / "result.json").unlink()
    _run(run_dir, replay, resume=True)


def test_a_policy_without_a_ranking_offers_its_own_choice(tmp_path):
    policy, operator = _steered(tmp_path / "run", [], policy=RandomPolicy())
    _run(tmp_path / "run", policy)
    assert all(len(p.candidates) == 1 for p in operator.shown)


# ---------------------------------------------------------------------- Rerun


EXPECTED = {
    "sensor/depth",
    "sensor/deformation",
    "sensor/deformation/clusters",
    "sensor/deformation/hulls",
    "maps/probability",
    "maps/variance",
    "workspace",
    "workspace/outline",
    "workspace/truth",
    "workspace/presses",
    "workspace/chosen",
    "workspace/candidates",
    "workspace/topography/fused",
    "workspace/topography/truth",
    "gp/theta_length_mm",
    "gp/theta_amplitude",
    "metrics/ce_clusters",
    "metrics/var_max",
    "log",
}
# The views the blueprint opens on each episode (their origins under /LABEL).
VIEWS = ("sensor", "maps/probability", "maps/variance", "workspace", "metrics", "gp", "log")


def test_a_recorded_run_and_its_replay_hold_every_entity(tmp_path):
    rerun_cli()
    from palpate.explore.views.live import Viewer

    viewer = Viewer(str(tmp_path / "live.rrd"))
    _run(tmp_path / "run", observers=[viewer.episode("proposed", SETTINGS.metric_step_mm)])
    viewer.close()
    verify_rrd(tmp_path / "live.rrd")
    live = rrd_entities(tmp_path / "live.rrd")
    episode = {e for e in live if e.startswith("/proposed/")} | ({"/proposed"} & live)
    assert {f"/proposed/{e}" for e in EXPECTED} == {
        e for e in episode if not e.startswith("/proposed/metrics/")
    } | {"/proposed/metrics/ce_clusters", "/proposed/metrics/var_max"}
    assert "/viewport" in live  # the blueprint went into the recording
    origins = rrd_view_origins(tmp_path / "live.rrd")
    assert {f"/proposed/{v}" for v in VIEWS} <= origins
    replayed = Viewer(str(tmp_path / "replay.rrd"))
    replay_run(tmp_path / "run", [replayed.episode("again", SETTINGS.metric_step_mm)])
    replayed.close()
    verify_rrd(tmp_path / "replay.rrd")
    assert {f"/again/{e}" for e in EXPECTED} <= rrd_entities(tmp_path / "replay.rrd")


def test_a_bad_view_target_and_a_missing_extra_are_one_line_errors(tmp_path, monkeypatch):
    from palpate.explore.views import live

    if has_rerun():
        with pytest.raises(ConfigurationError, match=r"FILE\.rrd"):
            live.Viewer("somewhere")
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(ConfigurationError, match=r"pip install 'palpate\[viz\]'"):
        live.Viewer(str(tmp_path / "x.rrd"))
