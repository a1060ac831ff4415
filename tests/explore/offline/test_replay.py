"""Rasters through the journal, and `ReplayRig` answering presses from them (offline.replay).

Also tests `explore.offline.raster` (no test file of its own).
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from palpate.assets import asset_path
from palpate.explore.episode import run_episode
from palpate.explore.errors import ConfigurationError, DataError, WorkspaceError
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.policies import RandomPolicy
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.offline.raster import raster_points, record_raster
from palpate.explore.offline.replay import ReplayDistanceError, ReplayFactory, ReplayRig
from palpate.explore.rig import Workspace
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from tests.explore.analytic_rig import DiscRig, hole

AREA = Workspace(40.0, 80.0, 20.0, 50.0)


def test_raster_points_go_back_and_forth_inside_the_area():
    points = raster_points(AREA, 10.0, margin_mm=2.0)
    assert points.shape == (4 * 3, 2)
    assert points[0].tolist() == [42.0, 22.0] and points[3].tolist() == [72.0, 22.0]
    assert points[4].tolist() == [72.0, 32.0]  # the second row comes back
    assert np.all(np.abs(np.diff(points, axis=0)).sum(axis=1) == 10.0)  # never a long leg
    with pytest.raises(ConfigurationError):
        raster_points(AREA, 0.0)
    with pytest.raises(ConfigurationError):
        raster_points(AREA, 5.0, margin_mm=20.0)


class StopAfter(DiscRig):
    """A DiscRig whose link "drops" after ``limit`` presses."""

    def __init__(self, *args, limit: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.limit, self.resumed = limit, None

    def press(self, x, y):
        if len(self.presses) >= self.limit:
            raise RuntimeError("link lost")
        return super().press(x, y)

    def resume(self, resumption):
        self.resumed = resumption.presses


def _beads():
    return np.array([hole(2, 5), hole(3, 7), hole(4, 6)])


def test_an_interrupted_raster_resumes_where_it_stopped(tmp_path):
    whole = record_raster(DiscRig(_beads(), workspace=AREA), tmp_path / "whole", step_mm=5.0)
    assert whole.presses == 9 * 7 and whole.resumed_from == 0
    broken = tmp_path / "broken"
    with pytest.raises(RuntimeError):
        record_raster(StopAfter(_beads(), workspace=AREA, limit=20), broken, step_mm=5.0)
    rig = StopAfter(_beads(), workspace=AREA, limit=10**6)
    with pytest.raises(ConfigurationError, match=r"recorded with raster\."):
        record_raster(rig, broken, step_mm=4.0, resume=True)
    again = record_raster(rig, broken, step_mm=5.0, resume=True)
    assert again.resumed_from == 20 and rig.resumed == 20 and len(rig.presses) == 63 - 20
    a, b = RunDirectory.open(tmp_path / "whole"), RunDirectory.open(broken)
    assert np.array_equal(a.touch_positions(), b.touch_positions())
    for index in (0, 19, 20, 62):
        assert np.array_equal(a.read_touch(index).depth, b.read_touch(index).depth)
    assert len(b.read_steps().records) == 63


@pytest.fixture(scope="module")
def disc_raster(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("raster") / "disc"
    record_raster(DiscRig(_beads(), workspace=AREA, noise_mm=0.1), run_dir, step_mm=5.0)
    return run_dir


def test_the_nearest_recorded_press_answers_and_says_how_far_it_was(disc_raster):
    rig = ReplayRig(disc_raster)
    assert rig.presses == 63 and rig.spacing_mm == pytest.approx(5.0)
    assert rig.radius_mm == pytest.approx(5.0 / math.sqrt(2))  # half the cell's diagonal
    assert rig.workspace == Workspace(40.0, 80.0, 20.0, 50.0)
    recorded = RunDirectory.open(disc_raster)
    rng = np.random.default_rng(3)
    for x, y in rng.uniform([40, 20], [80, 50], size=(25, 2)):
        touch = rig.press(x, y)
        positions = recorded.touch_positions()
        brute = int(np.argmin(np.hypot(*(positions - [x, y]).T)))  # an independent search
        assert touch.meta["replay"]["press"] == brute
        assert (touch.x, touch.y) == tuple(positions[brute])  # reported where it was taken
        assert touch.meta["replay"]["distance_mm"] == pytest.approx(
            math.dist((x, y), positions[brute])
        )
        assert touch.meta["asked_mm"] == [x, y]
        assert np.array_equal(touch.depth, recorded.read_touch(brute).depth)
    assert max(rig.answers) <= rig.radius_mm


def test_points_too_far_from_every_recorded_press_are_refused(disc_raster):
    rig = ReplayRig(disc_raster, radius_mm=1.0, workspace=Workspace(0.0, 300.0, 0.0, 90.4))
    rig.press(45.0, 25.0)  # on a recorded press
    with pytest.raises(ReplayDistanceError, match=r"within 1.00 mm of \(47.500, 27.500\)") as error:
        rig.press(47.5, 27.5)  # a cell's centre: 3.54 mm from the nearest
    assert isinstance(error.value, WorkspaceError)
    assert error.value.distance_mm == pytest.approx(math.hypot(2.5, 2.5))
    with pytest.raises(WorkspaceError):
        ReplayRig(disc_raster).press(100.0, 25.0)  # outside the recorded box
    with pytest.raises(DataError):
        ReplayRig(disc_raster, radius_mm=-1.0)


def test_a_run_without_images_cannot_be_replayed(tmp_path):
    run_dir = tmp_path / "run"
    run_episode(
        DiscRig(_beads(), workspace=AREA),
        RandomPolicy(),
        seed=0,
        budget=Budget(2, 0, 0),
        settings=EpisodeSettings(save_images=False),
        run_dir=run_dir,
    )
    with pytest.raises(DataError, match="without images"):
        ReplayRig(run_dir)


def test_an_episode_on_a_replay_rig_resumes_like_any_other(disc_raster, tmp_path):
    budget, settings = Budget(4, 3, 3), EpisodeSettings(metrics_every=5)
    whole = run_episode(
        ReplayRig(disc_raster), RandomPolicy(), seed=1, budget=budget, settings=settings
    )
    run_dir = tmp_path / "replayed"
    run_episode(
        ReplayRig(disc_raster),
        RandomPolicy(),
        seed=1,
        budget=Budget(4, 3, 3),
        settings=settings,
        run_dir=run_dir,
    )
    resumed = run_episode(
        ReplayRig(disc_raster),
        RandomPolicy(),
        seed=1,
        budget=budget,
        settings=settings,
        run_dir=run_dir,
        resume=True,
    )
    assert resumed.resumed_from == 10
    assert np.array_equal(resumed.final.probability, whole.final.probability)
    assert whole.truth is not None  # the recording's truth, sampled on the episode's grid
    assert whole.truth.beads.sum() > 0


@pytest.fixture(scope="module")
def sim_raster(tmp_path_factory):
    """A raster recorded from the simulated rig over part of the bundled configuration c01."""
    from palpate.sim import BeadConfiguration, SimRig

    configuration = BeadConfiguration.read(asset_path("configurations", "c01.txt"))
    area = Workspace(20.0, 70.0, 10.0, 50.0)
    run_dir = tmp_path_factory.mktemp("sim") / "raster"
    with SimRig(configuration, seed=0, workspace=area) as rig:
        record_raster(rig, run_dir, step_mm=10.0, plate=configuration.to_text())
    return run_dir, configuration


@pytest.mark.slow
def test_the_policy_benchmark_runs_on_a_replay_rig_like_on_the_simulated_one(sim_raster, tmp_path):
    run_dir, configuration = sim_raster
    factory = ReplayFactory(str(run_dir))
    assert pickle.loads(pickle.dumps(factory)) == factory  # travels to worker processes
    plan = SweepPlan(
        {"c01-raster": configuration.to_text()},
        [PolicySpec("proposed"), PolicySpec("random")],
        [0],
        Budget(4, 4, 4),
        EpisodeSettings(save_images=False, metrics_every=4),
    )
    result = run_sweep(plan, tmp_path / "sweep", factory, engine="inline")
    assert [s.policy for s in result.summaries] == ["proposed", "random"]
    for summary in result.summaries:
        assert len(summary.phases) == 12
        assert np.isfinite(summary.series["ce_clusters"][-1])
    stored = RunDirectory.open(tmp_path / "sweep" / "episodes" / "c01-raster" / "proposed" / "s0")
    assert stored.config["rig"]["identity"]["rig"] == "ReplayRig"
    assert (
        stored.config["rig"]["identity"]["recorded_rig"]["configuration"] == configuration.to_text()
    )
