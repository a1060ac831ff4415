"""``palpate bench`` reruns: the plan from the sweep directory, edited plates, one-line refusals.

Also tests `cli.bench_plan` (no test file of its own).
"""

import csv
import errno
import io
import json
from pathlib import Path

import pytest

import palpate.cli.bench
from palpate.cli import main
from palpate.explore.errors import WorkerLost
from palpate.sim.calibration import REFERENCE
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


def test_a_sweep_runs_under_its_foam_and_a_rerun_keeps_it(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    status, _, err = _bench(
        capsys, "--configs", "c01", *SMALL, "--out", str(sweep), "--foam", "reference"
    )
    assert status == 0, err
    run = json.loads((sweep / "episodes" / "c01" / "random" / "s0" / "run.json").read_text())
    assert run["rig"]["calibration"] == "reference"
    assert run["rig"]["identity"]["sensor"]["spread_mm"] == REFERENCE.spread_mm
    status, out, err = _bench(capsys, "--out", str(sweep), "--inline")
    assert status == 0 and "1 of 1 finished before (skipped)" in out
    status, out, err = _bench(capsys, "--out", str(sweep), "--inline", "--foam", "paper")
    assert status == 2 and out == "" and err.count("\n") == 1 and "--foam reference" in err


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
        (["--foam", "wood"], "--foam takes paper or reference, got 'wood'"),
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


RECORDED = Path(__file__).parents[1] / "data" / "run-format-1"


def _printed_rows(text: str, values: int) -> dict[str, list[str]]:
    """Label -> cells of the text summary table, cut at its ``values`` right-aligned columns."""
    header, _, *rows = text.split("\n\n")[0].splitlines()
    width = (len(header) - 18) // values
    cut = {}
    for line in rows:
        if not line.startswith(("base-rate", "!")):
            cells = [line[18 + i * width : 18 + (i + 1) * width].strip() for i in range(values)]
            cut[line[:18].strip()] = cells
    return cut


def test_report_as_json_or_csv_holds_the_printed_tables_numbers(capsys):
    assert main(["report", str(RECORDED), "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert main(["report", str(RECORDED), "--no-figures", "--format", "json"]) == 0
    document = json.loads(capsys.readouterr().out)  # nothing but the JSON on stdout
    summary = next(t for t in document["tables"] if t["key"] == "summary")
    columns = summary["columns"][1:]
    printed = _printed_rows(text, len(columns))
    row = summary["rows"][0]
    assert row["row"] == "proposed" and len(printed["proposed"]) == len(columns)
    for column, shown in zip(columns, printed["proposed"], strict=True):
        cell = row["cells"][column]
        assert shown == cell["text"]
        if cell["mean"] is not None:
            digits = len(shown.rstrip("!").split(".")[1]) if "." in shown else 0
            assert float(shown.rstrip("!")) == round(cell["mean"], digits)
    nothing = [c["text"] for c in summary["rows"][1]["cells"].values()]
    assert printed["felt nothing"] == nothing + [""] * (len(columns) - len(nothing))
    assert main(["report", str(RECORDED), "--no-figures", "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    mse = next(r for r in rows if r["table"] == "summary" and r["column"] == "MSE mm2")
    assert float(mse["mean"]) == row["cells"]["MSE mm2"]["mean"]
    tables = {r["table"] for r in rows}
    assert {"summary", "time", "checkpoints/ce_clusters"} <= tables


def test_report_as_markdown_is_pipe_tables(capsys):
    assert main(["report", str(RECORDED), "--no-figures", "--format", "md"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "1 episode over 1 configuration"
    assert lines[2].startswith("| policy | presses | AP +16 |") and lines[3].startswith("|---|")
    assert "| stage | total s | share |" in lines


def test_bench_as_json_prints_the_tables_alone_on_stdout(tmp_path, capsys):
    sweep = str(tmp_path / "sweep")
    assert _bench(capsys, "--configs", "c01", *SMALL, "--out", sweep)[0] == 0
    status, out, err = _bench(
        capsys, "--configs", "c01", *SMALL, "--out", sweep, "--format", "json"
    )
    assert status == 0 and "episode" in err and "wall time" in err  # the header went to stderr
    summary = json.loads(out)["tables"][0]
    assert summary["key"] == "summary" and summary["rows"][0]["row"] == "random"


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
