"""Sweeps under faults: edited plates, torn or foreign bytes, lost workers, wrong schedulers.

Also tests `explore.sweeps.sweep_files` (no test file of its own).
"""

import http.server
import os
import signal
import socket
import threading
from pathlib import Path

import numpy as np
import pytest

from palpate.explore import ConfigurationError, DataError
from palpate.explore.errors import WorkerLost
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.sweeps.experiment import StaleEpisodes, SweepPlan, recorded_plan, run_sweep
from palpate.explore.sweeps.sweep_files import read_manifest, read_summaries
from tests.explore.analytic_rig import disc_rig_factory

SETTINGS = EpisodeSettings(metric_step_mm=1.0, save_images=False)
BUDGET = Budget(3, 2, 2)


def _plan(plates=None, seeds=(0,)):
    plates = {"a": "0", "b": "1"} if plates is None else plates
    return SweepPlan(
        plates, [PolicySpec("proposed"), PolicySpec("random")], seeds, BUDGET, SETTINGS
    )


def _series(result):
    return {
        s.key: {k: [None if np.isnan(v) else v for v in vs] for k, vs in s.series.items()}
        for s in result.summaries
    }


def test_a_plate_edited_between_two_runs_is_refused_then_redone_when_asked(tmp_path):
    sweep = tmp_path / "sweep"
    run_sweep(_plan(), sweep, disc_rig_factory, engine="inline")
    edited = _plan({"a": "2", "b": "1"})
    with pytest.raises(StaleEpisodes) as refused:
        run_sweep(edited, sweep, disc_rig_factory, engine="inline")
    assert refused.value.keys == ("a/proposed/s0", "a/random/s0")
    assert refused.value.parts == ("plate",)
    assert "2 episodes (a/proposed/s0, a/random/s0) ran with another plate" in str(refused.value)
    assert len(read_summaries(sweep)) == 4  # nothing was touched

    ran, starts = [], []
    redone = run_sweep(
        edited,
        sweep,
        disc_rig_factory,
        engine="inline",
        redo_changed=True,
        on_start=starts.append,
        on_episode=lambda s, done, total: ran.append(s.key),
    )
    assert ran == ["a/proposed/s0", "a/random/s0"]
    assert (starts[0].redone, starts[0].finished, starts[0].total) == (2, 2, 4)
    fresh = run_sweep(edited, tmp_path / "fresh", disc_rig_factory, engine="inline")
    assert _series(redone) == _series(fresh)
    (kept,) = (sweep / "superseded").iterdir()  # the old episodes and summaries, not deleted
    assert (kept / "a" / "proposed" / "s0" / "result.json").is_file()
    assert len((kept / "summary.jsonl").read_text().splitlines()) == 4


def test_a_started_episode_of_an_edited_plate_is_refused_too(tmp_path):
    sweep = tmp_path / "sweep"
    plan = SweepPlan({"a": "0"}, [PolicySpec("random")], (0,), BUDGET, SETTINGS)
    run_sweep(plan, sweep, disc_rig_factory, engine="inline")
    (sweep / "summary.jsonl").unlink()  # as if killed before the episode's summary
    (sweep / "episodes" / "a" / "random" / "s0" / "result.json").unlink()
    edited = SweepPlan({"a": "3"}, [PolicySpec("random")], (0,), BUDGET, SETTINGS)
    with pytest.raises(StaleEpisodes, match=r"1 episode \(a/random/s0\) ran with another plate"):
        run_sweep(edited, sweep, disc_rig_factory, engine="inline")


def test_a_rerun_says_what_it_skips_and_the_plan_is_kept_for_it(tmp_path):
    run_sweep(_plan(), tmp_path, disc_rig_factory, engine="inline")
    starts = []
    run_sweep(
        _plan(seeds=(0, 1)), tmp_path, disc_rig_factory, engine="inline", on_start=starts.append
    )
    assert (starts[0].total, starts[0].finished, starts[0].to_run) == (8, 4, 4)
    plan, origin = recorded_plan(tmp_path)
    assert plan.to_json() == _plan(seeds=(0, 1)).to_json() and origin == {}


def test_progress_moves_per_press(tmp_path):
    counts = []
    run_sweep(
        _plan(),
        tmp_path,
        disc_rig_factory,
        engine="inline",
        on_presses=lambda done, total: counts.append((done, total)),
    )
    assert counts == [(n, 4 * BUDGET.total) for n in range(1, 4 * BUDGET.total + 1)]


def test_a_torn_last_summary_line_does_not_swallow_the_next_record(tmp_path):
    run_sweep(_plan(seeds=(0,)), tmp_path, disc_rig_factory, engine="inline")
    with open(tmp_path / "summary.jsonl", "ab") as out:
        out.write(b'{"key": "a/proposed/s1", "ser')  # killed while writing a record
    result = run_sweep(_plan(seeds=(0, 1)), tmp_path, disc_rig_factory, engine="inline")
    assert len(result.summaries) == 8
    assert len(read_summaries(tmp_path)) == 8  # every record written after the torn one reads


def test_bytes_that_are_not_utf8_cost_only_their_own_line(tmp_path, caplog):
    run_sweep(_plan(), tmp_path, disc_rig_factory, engine="inline")
    lines = (tmp_path / "summary.jsonl").read_bytes().split(b"\n")
    lines[1] = b"\xff\xfe" + lines[1][2:]
    (tmp_path / "summary.jsonl").write_bytes(b"\n".join(lines))
    assert len(read_summaries(tmp_path)) == 3
    assert "summary.jsonl:2: unreadable" in caplog.text
    manifest = tmp_path / "sweep.json"
    manifest.write_bytes(b'{"format": "palpate-sweep", "x": "\xe9"}')
    with pytest.raises(DataError, match=r"sweep\.json: not UTF-8"):
        read_manifest(tmp_path)


class KillOnce:
    """A rig factory whose first rig kills its worker process (as the OOM killer would)."""

    def __init__(self, marker: Path, always: bool = False) -> None:
        self.marker, self.always = marker, always

    def __call__(self, spec):
        if spec.key == "a/random/s0" and (self.always or not self.marker.exists()):
            self.marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return disc_rig_factory(spec)


@pytest.mark.slow
def test_a_killed_pool_worker_costs_only_a_rerun_of_its_episodes(tmp_path):
    plan = _plan({"a": "0"})
    inline = run_sweep(plan, tmp_path / "inline", disc_rig_factory, engine="inline")
    factory = KillOnce(tmp_path / "killed")
    pool = run_sweep(plan, tmp_path / "pool", factory, engine="process", workers=2)
    assert (tmp_path / "killed").exists()
    assert _series(pool) == _series(inline)


class KillMidEpisode:
    """A rig factory whose first rig of ``a/proposed/s0`` kills its worker at press 7."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __call__(self, spec):
        rig = disc_rig_factory(spec)
        if spec.key != "a/proposed/s0" or self.marker.exists():
            return rig
        press, marker, count = rig.press, self.marker, [0]

        def dying(*args, **kwargs):
            count[0] += 1
            if count[0] == 7:  # six presses recorded: the next worker resumes from them
                marker.touch()
                os.kill(os.getpid(), signal.SIGKILL)
            return press(*args, **kwargs)

        rig.press = dying
        return rig


@pytest.mark.slow
def test_an_episode_resumed_in_another_worker_ends_bit_identical(tmp_path):
    """Issue 25 item 8 (a value one float step off after a Dask worker was killed): an episode
    cut in a killed worker and resumed in a fresh one gives the same floats as one run inline."""
    plan = _plan({"a": "0"})
    inline = run_sweep(plan, tmp_path / "inline", disc_rig_factory, engine="inline")
    factory = KillMidEpisode(tmp_path / "killed")
    pool = run_sweep(plan, tmp_path / "pool", factory, engine="process", workers=1)
    assert (tmp_path / "killed").exists()
    assert _series(pool) == _series(inline)


def test_a_worker_that_dies_every_time_stops_the_sweep_naming_the_episode(tmp_path):
    factory = KillOnce(tmp_path / "killed", always=True)
    with pytest.raises(WorkerLost, match=r"died 3 times while running .*a/random/s0") as lost:
        run_sweep(_plan({"a": "0"}), tmp_path / "pool", factory, engine="process", workers=1)
    assert "a/random/s0" in lost.value.keys
    assert [s.key for s in read_summaries(tmp_path / "pool")] == ["a/proposed/s0"]


# ---------------------------------------------------------------------- Dask


def test_workers_get_absolute_paths_whatever_their_working_directory(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(tmp_path)
    plan = SweepPlan({"a": "0"}, [PolicySpec("random")], (0,), BUDGET, SETTINGS)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with distributed.Client(cluster.scheduler_address) as client:
            client.run(os.chdir, str(elsewhere))
        run_sweep(plan, "rel", disc_rig_factory, engine="dask", scheduler=cluster.scheduler_address)
    assert (tmp_path / "rel" / "episodes" / "a" / "random" / "s0" / "result.json").is_file()
    assert not (elsewhere / "rel").exists()


@pytest.mark.parametrize(
    "address, message",
    [
        ("nonsense://", "is not a Dask scheduler address"),
        ("127.0.0.1:8786x", "is not a Dask scheduler address"),
    ],
)
def test_a_malformed_scheduler_address_is_one_line(tmp_path, address, message):
    pytest.importorskip("distributed")
    with pytest.raises(ConfigurationError, match=message):
        run_sweep(_plan(), tmp_path, disc_rig_factory, engine="dask", scheduler=address)


def test_a_port_that_never_answers_is_refused_within_the_timeout(tmp_path):
    pytest.importorskip("distributed")
    with socket.socket() as listener:  # connections complete in the backlog, nothing answers
        listener.bind(("127.0.0.1", 0))
        listener.listen(4)
        address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
        with pytest.raises(ConfigurationError, match="answered like a Dask scheduler within"):
            run_sweep(
                _plan(),
                tmp_path,
                disc_rig_factory,
                engine="dask",
                scheduler=address,
                connect_timeout_s=0.5,
            )


def test_an_http_service_is_not_a_scheduler(tmp_path):
    pytest.importorskip("distributed")
    server = http.server.HTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        address = f"tcp://127.0.0.1:{server.server_address[1]}"
        with pytest.raises(ConfigurationError, match="Dask scheduler"):
            run_sweep(
                _plan(),
                tmp_path,
                disc_rig_factory,
                engine="dask",
                scheduler=address,
                connect_timeout_s=2.0,
            )
    finally:
        server.shutdown()
        server.server_close()
        thread.join()
    assert not (tmp_path / "sweep.json").exists()
