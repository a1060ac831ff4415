"""``--view``, ``palpate view``, map snapshots and ``--ask`` on the command line (tiny budgets).

Also tests `cli.view` (no test file of its own).
"""

import io
import json
import sys

import pytest

from palpate.cli import main
from tests.explore.views.rrd import rrd_entities, verify_rrd


def _run(capsys, *argv):
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


RUN = ["run", "--config", "c02", "--budget", "3,2,2", "--no-images"]


def test_run_view_records_an_rrd_and_view_replays_the_run(tmp_path, capsys):
    pytest.importorskip("rerun", reason="the live view needs the [viz] extra (rerun-sdk)")
    rrd, run_dir = tmp_path / "live.rrd", tmp_path / "run"
    status, out, err = _run(
        capsys, *RUN, "--out", str(run_dir), "--view", str(rrd), "--snapshot-every", "3"
    )
    assert status == 0, err
    verify_rrd(rrd)
    assert {"/proposed/maps/probability", "/proposed/workspace/topography/fused"} <= rrd_entities(
        rrd
    )
    assert sorted(p.name for p in (run_dir / "proposed" / "watch").iterdir()) == [
        "latest.png",
        "maps_00003.png",
        "maps_00006.png",
        "maps_00007.png",
    ]
    status, out, err = _run(capsys, "view", str(run_dir), "--to", str(tmp_path / "again.rrd"))
    assert status == 0, err
    assert out.strip() == f"view: proposed (7 presses) -> {tmp_path / 'again.rrd'}"
    verify_rrd(tmp_path / "again.rrd")


def test_view_without_the_extra_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)
    status, _, err = _run(capsys, *RUN, "--out", str(tmp_path / "r"), "--view", "x.rrd")
    assert status == 2 and err.count("\n") == 1
    assert "pip install 'palpate[viz]'" in err


def test_ask_records_the_operators_presses_and_resume_replays_them(tmp_path, capsys, monkeypatch):
    run_dir = tmp_path / "run"
    monkeypatch.setattr(sys, "stdin", io.StringIO("2\n400,20\n150,45\ns\n"))
    status, out, err = _run(capsys, *RUN, "--out", str(run_dir), "--ask")
    assert status == 0, err
    assert "press 3 (exploration): the policy offers" in out and "<- its choice" in out
    assert "refused: (400, 20) mm is outside the workspace" in out
    assert "stopped by the operator before press 5" in out and "--resume --ask" in out
    operator = run_dir / "proposed" / "operator.jsonl"
    decisions = [json.loads(line) for line in operator.read_text().splitlines()]
    assert [(d["index"], d["answer"]) for d in decisions] == [(3, "candidate"), (4, "point")]
    assert decisions[1]["chosen"] == [150.0, 45.0]
    # Resumed without --ask: the operator's presses are replayed, the policy chooses the rest.
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    status, out, err = _run(capsys, *RUN, "--out", str(run_dir), "--resume")
    assert status == 0, err
    assert "7 presses" in out and "policy offers" not in out
    steps = (run_dir / "proposed" / "steps.jsonl").read_text().splitlines()
    steps = [json.loads(line) for line in steps]
    assert (steps[4]["x"], steps[4]["y"]) == (150.0, 45.0)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["view", "/no/such/run"], "holds no palpate run or sweep"),
        ([*RUN, "--snapshot-every", "-1"], "--snapshot-every must be 0 or more"),
    ],
)
def test_bad_watch_options_print_one_line(tmp_path, capsys, argv, message):
    extra = ["--out", str(tmp_path / "r")] if argv[0] == "run" else []
    status, _, err = _run(capsys, *argv, *extra)
    assert status == 2 and err.count("\n") == 1 and message in err


def test_ask_with_view_numbers_the_offered_candidates(tmp_path, capsys, monkeypatch):
    pytest.importorskip("rerun", reason="the live view needs the [viz] extra (rerun-sdk)")
    rrd = tmp_path / "ask.rrd"
    monkeypatch.setattr(sys, "stdin", io.StringIO("\n" * 20))
    argv = [*RUN, "--out", str(tmp_path / "run"), "--ask", "--view", str(rrd)]
    status, _, err = _run(capsys, *argv)
    assert status == 0, err
    verify_rrd(rrd)
    assert "/proposed/workspace/proposal" in rrd_entities(rrd)


def test_ask_says_when_its_input_ended_rather_than_blaming_the_operator(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.setattr(sys, "stdin", io.StringIO("\n"))  # one answer, then end of input
    status, out, err = _run(capsys, *RUN, "--out", str(tmp_path / "run"), "--ask")
    assert status == 0, err
    assert "standard input ended with no answer before press" in out
    assert "stopped by the operator" not in out and "--resume --ask" in out


def test_view_with_no_display_says_so_in_one_line_and_exits(tmp_path, capsys, monkeypatch):
    pytest.importorskip("rerun")
    run_dir = tmp_path / "run"
    assert _run(capsys, *RUN, "--out", str(run_dir))[0] == 0
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    status, _, err = _run(capsys, "view", str(run_dir))
    assert status == 2 and err.count("\n") == 1
    assert "no display to spawn a Rerun viewer on" in err and "--to FILE.rrd" in err
    status, _, err = _run(capsys, *RUN, "--out", str(tmp_path / "again"), "--view")
    assert status == 2 and not (tmp_path / "again" / "proposed" / "origin.json").exists()


def test_a_recording_named_by_a_path_gets_an_application_id_rerun_takes(tmp_path, capfd):
    pytest.importorskip("rerun")
    from palpate.explore.views.live import Viewer

    viewer = Viewer(str(tmp_path / "x.rrd"), "palpate view runs/doc-c02")
    viewer.close()
    assert viewer.application_id == "palpate view runs-doc-c02"
    assert "requires migration" not in capfd.readouterr().err


def test_a_recording_that_cannot_be_written_is_one_line(tmp_path, capsys):
    pytest.importorskip("rerun")
    run_dir = tmp_path / "run"
    assert _run(capsys, *RUN, "--out", str(run_dir))[0] == 0
    status, _, err = _run(capsys, "view", str(run_dir), "--to", "/proc/palpate-view.rrd")
    assert status == 2 and err.count("\n") == 1
    assert err.startswith("palpate: error: cannot write the recording /proc/palpate-view.rrd")


def test_a_summary_that_is_not_an_object_is_named_not_a_traceback(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert _run(capsys, *RUN, "--out", str(run_dir))[0] == 0
    (run_dir / "proposed" / "result.json").write_text("[1, 2, 3]\n")
    status, _, err = _run(capsys, "report", str(run_dir / "proposed"), "--no-figures")
    assert status == 2 and err.count("\n") == 1 and "not a run's summary" in err
