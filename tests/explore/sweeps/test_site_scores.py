"""Recorded episodes scored with the site map (sweeps.site_scores)."""

import dataclasses
import math

import pytest

from palpate.explore import DataError
from palpate.explore.episode import object_region, run_episode
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.gp import probit_average
from palpate.explore.method.metrics import average_precision, iou
from palpate.explore.method.observations import Observations
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.method.site_map import SiteMap
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.results import StepRecord
from palpate.explore.sweeps.site_scores import SITE_METRICS, site_series
from palpate.sim import SimRig
from palpate.sim.families import generate_family
from palpate.sim.sensor import SensorParams
from tests.explore.analytic_rig import DiscRig, cluster_centres

SENSOR = SensorParams(image_px=128, mm_per_px=0.275, contact_px=64)
SETTINGS = EpisodeSettings(metric_step_mm=1.0, save_images=False)
BUDGET = Budget(3, 3, 3)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("site-run")
    configuration = generate_family("clusters", 11)
    with SimRig(configuration, seed=2, sensor=SENSOR) as rig:
        policy = PolicySpec("search-footprint-paced").build()
        run_episode(rig, policy, seed=2, budget=BUDGET, settings=SETTINGS, run_dir=run_dir)
    return run_dir


def _classifier_at(run: RunDirectory, count: int):
    """The classifier after ``count`` presses, rebuilt at the theta that step recorded."""
    records = [StepRecord.from_json(r) for r in run.read_steps().records][:count]
    points = Observations.concat([r.observations for r in records])
    settings = EpisodeSettings.from_json(run.config["settings"])
    params = dataclasses.replace(settings.gp, theta=records[-1].theta, optimize=False)
    return params.build().fit(points.xy, points.labels)


def test_rebuilt_classifier_is_the_one_the_episode_measured(recorded):
    """The rebuild at the recorded theta gives back the episode's own map metrics."""
    run = RunDirectory.open(recorded)
    truth = run.read_truth()
    last = run.read_steps().records[-1]["metrics"]
    mean, var = _classifier_at(run, BUDGET.total).latent_grid(truth.grid)
    probability = probit_average(mean, var)
    assert average_precision(probability, truth.clusters) == pytest.approx(
        last["ap_clusters"], abs=1e-9
    )
    assert iou(probability, truth.clusters) == pytest.approx(last["iou_clusters"], abs=1e-9)


def test_series_has_every_press_and_ap_at_the_checkpoints_asked(recorded):
    series = site_series(recorded, full_at={4})
    assert set(series) == set(SITE_METRICS)
    assert all(len(values) == BUDGET.total for values in series.values())
    ap = series["ap_clusters"]
    assert [i for i, v in enumerate(ap) if not math.isnan(v)] == [3, BUDGET.total - 1]
    run = RunDirectory.open(recorded)
    truth = run.read_truth()
    drawn = SiteMap(object_region(run.config["object_region"]), truth.grid).of(
        _classifier_at(run, 4)
    )
    assert series["iou_clusters"][3] == pytest.approx(iou(drawn, truth.clusters), abs=1e-12)
    assert ap[3] == pytest.approx(average_precision(drawn, truth.clusters), abs=1e-12)


def test_a_run_without_an_object_region_is_refused(tmp_path):
    rig = DiscRig(cluster_centres(seed=1), noise_mm=0.2, seed=0)
    run_episode(
        rig,
        PolicySpec("random").build(),
        seed=0,
        budget=Budget(2, 1, 1),
        settings=SETTINGS,
        run_dir=tmp_path,
    )
    with pytest.raises(DataError, match="object region"):
        site_series(tmp_path)
