"""Sweeps (sweeps.experiment): the engines agree, a rerun resumes, the tables read them.

Also tests `explore.sweeps.executors`, `explore.sweeps.summaries`, `explore.sweeps.reading` (no test
file of their own).
"""

import numpy as np
import pytest

from palpate.explore import ConfigurationError
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.sweeps.experiment import SweepPlan, run_sweep
from palpate.explore.sweeps.reading import load_sweep
from palpate.explore.sweeps.summaries import EpisodeSummary
from palpate.explore.sweeps.sweep_files import read_summaries
from palpate.explore.views.report import checkpoint_table, summary_table, time_table
from tests.explore.analytic_rig import disc_rig_factory

SETTINGS = EpisodeSettings(metric_step_mm=1.0, save_images=False)


SMALL = Budget(4, 4, 4)


def _plan(seeds=(0, 1), budget=SMALL):
    return SweepPlan(
        {"a": "0", "b": "1"},
        [PolicySpec("proposed"), PolicySpec("random")],
        seeds,
        budget,
        SETTINGS,
    )


def _series(result):
    """Every episode's curves, NaN (not measured there) as None so that equal means equal."""
    return {
        s.key: {k: [None if np.isnan(v) else v for v in vs] for k, vs in s.series.items()}
        for s in result.summaries
    }


def test_inline_sweep_runs_every_episode_and_summarizes(tmp_path):
    seen = []
    result = run_sweep(
        _plan(),
        tmp_path,
        disc_rig_factory,
        engine="inline",
        on_episode=lambda s, done, total: seen.append((s.key, done, total)),
    )
    keys = [s.key for s in result.summaries]
    assert keys == [
        f"{c}/{p}/s{seed}" for c in "ab" for p in ("proposed", "random") for seed in (0, 1)
    ]
    assert [d for _, d, _ in seen] == list(range(1, 9)) and seen[0][2] == 8
    curves = result.curves("ce_clusters")
    assert set(curves) == {"proposed", "random"} and curves["proposed"].shape == (4, 12)
    assert (tmp_path / "episodes" / "a" / "proposed" / "s0" / "result.json").is_file()
    table = summary_table(result) + checkpoint_table(result)
    assert "proposed" in table and "±" in table and "Max latent variance" in table
    rows = {line[:26].strip(): line[26:].split() for line in time_table(result).splitlines()[1:]}
    assert "GP refit" in rows and "other (untimed)" in rows
    stages = sum(float(seconds) for name, (seconds, *_) in rows.items() if name != "episodes (sum)")
    assert stages == pytest.approx(float(rows["episodes (sum)"][0]), abs=0.1 * len(rows))
    shares = [float(share[0].rstrip("%")) for _, (_, *share) in rows.items() if share]
    assert sum(shares) == pytest.approx(100.0, abs=0.1 * len(shares))
    reloaded = load_sweep(tmp_path)
    assert _series(reloaded) == _series(result)


@pytest.mark.slow
def test_process_pool_gives_the_same_results_as_inline(tmp_path):
    inline = run_sweep(_plan(seeds=(3,)), tmp_path / "inline", disc_rig_factory, engine="inline")
    pool = run_sweep(
        _plan(seeds=(3,)), tmp_path / "pool", disc_rig_factory, engine="process", workers=2
    )
    assert _series(pool) == _series(inline)


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    plan = SweepPlan(
        {"a": "0"}, [PolicySpec("proposed"), PolicySpec("random")], (0,), Budget(4, 3, 3), SETTINGS
    )
    inline = run_sweep(plan, tmp_path / "inline", disc_rig_factory, engine="inline")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        dask = run_sweep(
            plan,
            tmp_path / "dask",
            disc_rig_factory,
            engine="dask",
            scheduler=cluster.scheduler_address,
        )
    assert _series(dask) == _series(inline)


def test_an_interrupted_sweep_resumes_where_it_stopped(tmp_path):
    full = run_sweep(_plan(), tmp_path / "full", disc_rig_factory, engine="inline")

    def stop_after_three(summary, done, total):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(
            _plan(),
            tmp_path / "cut",
            disc_rig_factory,
            engine="inline",
            on_episode=stop_after_three,
        )
    assert len(read_summaries(tmp_path / "cut")) == 3
    ran = []
    resumed = run_sweep(
        _plan(),
        tmp_path / "cut",
        disc_rig_factory,
        engine="inline",
        on_episode=lambda s, done, total: ran.append(s.key),
    )
    assert len(ran) == 5
    assert _series(resumed) == _series(full)


def test_a_half_finished_episode_is_resumed_not_restarted(tmp_path):
    plan = SweepPlan({"a": "0"}, [PolicySpec("random")], (0,), Budget(4, 4, 4), SETTINGS)
    full = run_sweep(plan, tmp_path / "full", disc_rig_factory, engine="inline")
    cut = tmp_path / "cut"
    run_sweep(plan, cut, disc_rig_factory, engine="inline")
    # As if killed mid-episode: the summary and the last presses never got written.
    (cut / "summary.jsonl").unlink()
    run_dir = cut / "episodes" / "a" / "random" / "s0"
    for index in range(7, 12):
        (run_dir / "touches" / f"{index:05d}.npz").unlink()
    (run_dir / "result.json").unlink()
    resumed = run_sweep(plan, cut, disc_rig_factory, engine="inline")
    assert _series(resumed) == _series(full)


def test_a_sweep_directory_refuses_another_budget(tmp_path):
    run_sweep(_plan(seeds=(0,)), tmp_path, disc_rig_factory, engine="inline")
    with pytest.raises(ConfigurationError, match=r"sweep\.budget\.mapping"):
        run_sweep(
            _plan(seeds=(0,), budget=Budget(4, 4, 5)), tmp_path, disc_rig_factory, engine="inline"
        )
    # More seeds with the same budget extend the sweep.
    grown = run_sweep(_plan(seeds=(0, 1)), tmp_path, disc_rig_factory, engine="inline")
    assert len(grown.summaries) == 8


def test_plan_and_policy_validation(tmp_path):
    with pytest.raises(ConfigurationError, match="unknown policy"):
        PolicySpec("greedy")
    with pytest.raises(ConfigurationError, match="selection rule"):
        PolicySpec("proposed", rule="best")
    with pytest.raises(ConfigurationError, match="share a name"):
        SweepPlan({"a": "0"}, [PolicySpec("random"), PolicySpec("random")], (0,))
    with pytest.raises(ConfigurationError, match="engine"):
        run_sweep(_plan(), tmp_path / "never", disc_rig_factory, engine="threads")
    assert not (tmp_path / "never").exists()
    assert PolicySpec("proposed", rule="weighted:0.3").key == "proposed-sobol-weighted0.3"


def test_summary_json_round_trip_keeps_nan():
    summary = EpisodeSummary(
        "a/random/s0",
        "a",
        "random",
        0,
        ["prior"],
        {"ce_clusters": [np.nan]},
        None,
        {"press_s": 1.0},
        2.0,
    )
    again = EpisodeSummary.from_json(summary.to_json())
    assert np.isnan(again.series["ce_clusters"][0]) and again.key == summary.key


def test_the_table_leaves_out_metrics_no_episode_reached(tmp_path):
    plan = SweepPlan({"a": "0"}, [PolicySpec("random")], (0,), Budget(4, 4, 0), SETTINGS)
    table = checkpoint_table(run_sweep(plan, tmp_path, disc_rig_factory, engine="inline"))
    assert "Cross-entropy" in table and "Height MSE" not in table


def test_the_tables_do_not_depend_on_the_order_episodes_finished_in(tmp_path):
    """Workers finish in any order (a killed one later still): the summaries file lists them
    as they finished, and every reduction reads them in plan order, to the same floats."""
    import random

    result = run_sweep(_plan(seeds=(0, 1)), tmp_path, disc_rig_factory, engine="inline")
    path = tmp_path / "summary.jsonl"
    lines = path.read_text().splitlines(keepends=True)
    tables = summary_table(result) + checkpoint_table(result)
    for seed in range(3):
        random.Random(seed).shuffle(lines)
        path.write_text("".join(lines))
        again = load_sweep(tmp_path)
        assert [s.key for s in again.summaries] == [s.key for s in result.summaries]
        assert summary_table(again) + checkpoint_table(again) == tables
        for policy, curves in result.curves("var_mean").items():
            assert again.curves("var_mean")[policy].tobytes() == curves.tobytes()
