"""``palpate bench`` reruns: the plan from the sweep directory, edited plates, one-line refusals.

Also tests `cli.bench_plan` (no test file of its own).
"""

import errno

import pytest

import palpate.cli.bench
from palpate.cli import main
from palpate.explore.errors import WorkerLost
from palpate.sim.plate import bundled_configurations

SMALL = ["--budget", "3,2,1", "--seeds", "1", "--policies", "random", "--inline"]


def _bench(capsys, *argv):
    status = main(["bench", *argv, "--no-figures"])
    out, err = capsys.readouterr()
    return status, out, err


def test_a_rerun_takes_the_plan_from_the_sweep_and_says_what_it_skips(tmp_path, capsys):
    sweep = str(tmp_path / "sweep")
    status, out, err = _bench(capsys, "--configs", "c01,c02", *SMALL, "--out", sweep)
    assert status == 0, err
    assert out.startswith("2 episodes (2 configurations x 1 policy x 1 seed), budget 3+2+1")
    status, out, err = _bench(capsys, "--out", sweep, "--inline")
    assert status == 0, err
    assert out.startswith("2 episodes (2 configurations x 1 policy x 1 seed), budget 3+2+1")
    assert "2 of 2 finished before (skipped); 0 to run" in out
    status, out, err = _bench(capsys, "--out", sweep, "--budget", "3,2,2", "--eps", "2", "--quick")
    assert status == 2 and out == "" and err.count("\n") == 1
    status, out, err = _bench(capsys, "--out", sweep, "--budget", "3,2,2", "--eps", "2")
    assert status == 2 and out == "" and err.count("\n") == 1
    assert "--budget 3,2,1" in err and "--eps 1.55" in err


def test_an_edited_plate_file_is_refused_then_redone_when_asked(tmp_path, capsys):
    plate = tmp_path / "mine.txt"
    plate.write_text(bundled_configurations()[0].read_text())
    sweep = str(tmp_path / "sweep")
    assert _bench(capsys, "--configs", str(plate), *SMALL, "--out", sweep)[0] == 0
    plate.write_text("# a comment changes nothing\n" + plate.read_text())
    status, out, _ = _bench(capsys, "--configs", str(plate), "--out", sweep, "--inline")
    assert status == 0 and "1 of 1 finished before (skipped)" in out
    lines = plate.read_text().splitlines()
    lines[-1] = "o" + lines[-1][1:]  # a bead more in row 0, column 0
    plate.write_text("\n".join(lines) + "\n")
    status, out, err = _bench(capsys, "--configs", str(plate), "--out", sweep, "--inline")
    assert status == 2 and out == "" and err.count("\n") == 1
    assert "1 episode (mine/random/s0) ran with another plate" in err and "--redo-changed" in err
    argv = ["--configs", str(plate), "--out", sweep, "--inline", "--redo-changed"]
    status, out, err = _bench(capsys, *argv)
    assert status == 0, err
    assert "1 episode changed since it ran: set aside in" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--quick", "--budget", "8,4,4"], "--quick runs the budget 8,16,32"),
        (["--workers", "0"], "--workers must be at least 1"),
        (["--seeds", "0"], "--seeds must be at least 1"),
        (["--policies", "random,random"], "--policies names random twice"),
        (["--scheduler", "nonsense://"], "is not a Dask scheduler address"),
        (["--scheduler", "127.0.0.1:8786x"], "is not a Dask scheduler address"),
    ],
)
def test_bad_bench_options_are_one_line_before_any_header(tmp_path, capsys, argv, message):
    if "--scheduler" in argv:
        pytest.importorskip("distributed")
    status, out, err = _bench(capsys, *argv, "--configs", "c01", "--out", str(tmp_path / "s"))
    assert status == 2 and out == "" and err.count("\n") == 1 and message in err


@pytest.mark.slow
def test_report_writes_the_figures_in_the_format_asked(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    assert _bench(capsys, "--configs", "c01", *SMALL, "--out", str(sweep))[0] == 0
    assert main(["report", str(sweep), "--format", "svg"]) == 0
    assert (sweep / "figures" / "fig5a_cross_entropy.svg").is_file()


@pytest.mark.parametrize(
    "error, message",
    [
        (WorkerLost("a worker process died 3 times while running c01/random/s0"), "died 3 times"),
        (OSError(errno.ENOSPC, "No space left on device"), "No space left on device"),
    ],
)
def test_a_stopped_sweep_says_how_to_continue(tmp_path, capsys, monkeypatch, error, message):
    def stopped(*args, **kwargs):
        raise error

    monkeypatch.setattr(palpate.cli.bench, "run_sweep", stopped)
    sweep = tmp_path / "sweep"
    status, _, err = _bench(capsys, "--configs", "c01", *SMALL, "--out", str(sweep))
    assert status == 2 and err.count("\n") == 1 and message in err
    assert err.strip().endswith(f"continue with: palpate bench --out {sweep} --inline")


def test_a_first_look_and_the_full_comparison_keep_apart(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["--quick", "--configs", "c01", "--policies", "random", "--inline"]
    status, out, err = _bench(capsys, *argv)
    assert status == 0, err
    assert "sweep in runs/bench-quick" in out and not (tmp_path / "runs" / "bench").exists()


def test_a_replay_given_relative_is_recorded_absolute(tmp_path, monkeypatch):
    """A worker, or a rerun from another directory, finds the recording the sweep replays."""
    import shutil
    from pathlib import Path

    from palpate.cli import build_parser
    from palpate.cli.bench_plan import replay_source, sweep_plan

    shutil.copytree(Path(__file__).parents[1] / "data" / "run-format-1", tmp_path / "raster")
    monkeypatch.chdir(tmp_path)
    args = build_parser().parse_args(["bench", "--replay", "raster", "--out", "sweep"])
    _, origin = sweep_plan(args)
    assert origin["replay"] == str(tmp_path / "raster")
    monkeypatch.chdir(tmp_path.parent)  # elsewhere, the recorded origin still finds it
    assert replay_source(origin) is not None and replay_source(origin).is_dir()
