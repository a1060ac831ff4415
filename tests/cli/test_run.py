"""The palpate CLI end to end on the MuJoCo testbed (tiny budgets).

Also tests `cli.options` (no test file of its own).
"""

import json

import pytest

from palpate.cli import main
from palpate.sim.calibration import PAPER, REFERENCE


def _run(capsys, *argv):
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def test_run_compares_policies_and_writes_run_directories(tmp_path, capsys):
    out_dir = tmp_path / "demo"
    status, out, err = _run(
        capsys,
        "run",
        "--config",
        "c02",
        "--policy",
        "proposed,random",
        "--budget",
        "4,3,3",
        "--out",
        str(out_dir),
        "--no-images",
    )
    assert status == 0, err
    assert "proposed" in out and "random" in out and "base-rate map" in out
    for policy in ("proposed", "random"):
        steps = (out_dir / policy / "steps.jsonl").read_text().splitlines()
        assert len(steps) == 10
        assert json.loads(steps[-1])["metrics"]["ce_clusters"] > 0
    # Rerunning into the same directory is refused; --resume finishes (here: replays) it.
    status, _, err = _run(
        capsys, "run", "--config", "c02", "--budget", "4,3,3", "--out", str(out_dir / "proposed")
    )
    assert status == 2 and "already holds a run" in err and err.count("\n") == 1
    status, out, _ = _run(
        capsys,
        "run",
        "--config",
        "c02",
        "--budget",
        "4,3,3",
        "--out",
        str(out_dir / "proposed"),
        "--resume",
    )
    assert status == 0 and "10 presses" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--config", "nope"], "no plate file 'nope'"),
        (["run", "--budget", "8,16"], "--budget takes PRIOR,EXPLORATION,MAPPING"),
        (["run", "--policy", "greedy"], "unknown policy 'greedy'"),
        (["run", "--rule", "best"], "unknown selection rule 'best'"),
        (["run", "--seed", "-3"], "seed must be a non-negative integer"),
        (["run", "--theta", "30"], "--theta takes LENGTH_MM,AMPLITUDE"),
        (["run", "--theta", "nan,1"], "--theta takes two finite numbers above 0"),
        (["run", "--theta", "1e400,1"], "--theta takes two finite numbers above 0"),
        (["run", "--eps", "-1"], "--eps must be a finite number >= 0"),
        (["run", "--budget", "99999999999,1,1"], "is more than palpate runs (10000)"),
        (["run", "--min-area", "-1"], "--min-area must be a finite number >= 0"),
        (["run", "--foam", "wood"], "--foam takes paper or reference, got 'wood'"),
        (["report", "/no/such/dir"], "holds no palpate run or sweep"),
    ],
)
def test_bad_input_prints_one_line_and_exits_non_zero(capsys, tmp_path, argv, message):
    status, _, err = _run(
        capsys, *argv, *(["--out", str(tmp_path / "x")] if argv[0] == "run" else [])
    )
    assert status == 2
    assert err.startswith("palpate: error: ") and message in err and err.count("\n") == 1


@pytest.mark.parametrize(
    "bad",
    [["--seed", "-3"], ["--view", "foo.txt"], ["--snapshot-every", "-1"], ["--theta", "0,1"]],
)
def test_a_refused_option_leaves_nothing_that_blocks_the_corrected_command(tmp_path, capsys, bad):
    out_dir = tmp_path / "X"
    status, _, err = _run(
        capsys, "run", "--config", "c02", "--budget", "1,1,1", "--out", str(out_dir), *bad
    )
    assert status == 2 and err.count("\n") == 1
    assert not list(out_dir.rglob("*.json"))  # no origin noted, no run begun
    status, out, err = _run(
        capsys, "run", "--config", "c02", "--budget", "1,1,1", "--out", str(out_dir), "--no-images"
    )
    assert status == 0, err
    assert "3 presses" in out


@pytest.mark.slow
def test_bench_then_report_give_the_same_table(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    status, out, err = _run(
        capsys,
        "bench",
        "--configs",
        "c01,c03",
        "--seeds",
        "1",
        "--budget",
        "8,4,4",
        "--inline",
        "--out",
        str(sweep),
    )
    assert status == 0, err
    assert "4 episodes" in out and "Cross-entropy, clusters mask" in out
    assert (sweep / "figures" / "fig5a_cross_entropy.png").is_file()
    assert (sweep / "figures" / "fig8_topography_random_c01_s0.png").is_file()  # the example
    table = out[out.index("4 episodes over") : out.index("stage")]
    status, again, _ = _run(capsys, "report", str(sweep), "--no-figures")
    assert status == 0 and table in again
    # A run directory reports too.
    status, out, _ = _run(
        capsys, "report", str(sweep / "episodes" / "c01" / "proposed" / "s0"), "--no-figures"
    )
    assert status == 0 and "1 episode over 1 configuration\n" in out


def test_a_fixed_theta_is_kept_at_every_press(tmp_path, capsys):
    out_dir = tmp_path / "fixed"
    status, _, err = _run(
        capsys,
        "run",
        "--config",
        "c04",
        "--budget",
        "4,2,2",
        "--out",
        str(out_dir),
        "--no-images",
        "--theta",
        "25,4",
        "--fixed-theta",
    )
    assert status == 0, err
    thetas = {
        tuple(json.loads(line)["theta"])
        for line in (out_dir / "proposed" / "steps.jsonl").read_text().splitlines()
    }
    assert thetas == {(25.0, 4.0)}
    settings = json.loads((out_dir / "proposed" / "run.json").read_text())["settings"]["gp"]
    assert settings["optimize"] is False and settings["theta"] == [25.0, 4.0]


def test_resume_takes_the_recorded_settings_and_refuses_disagreeing_options(tmp_path, capsys):
    out_dir = tmp_path / "r"
    args = ["run", "--config", "c02", "--out", str(out_dir), "--no-images"]
    status, _, err = _run(capsys, *args, "--budget", "3,2,1", "--seed", "2", "--eps", "1.4")
    assert status == 0, err
    first = (out_dir / "proposed" / "steps.jsonl").read_text()
    # No options: every setting comes from the run directory, and the replay changes nothing.
    status, out, err = _run(capsys, *args, "--resume")
    assert status == 0, err
    assert "seed 2; budget 3+2+1" in out and "6 presses" in out
    assert (out_dir / "proposed" / "steps.jsonl").read_text() == first
    # Options given again must agree; every disagreement is named in one line.
    status, _, err = _run(
        capsys, *args, "--resume", "--seed", "5", "--eps", "1.4", "--rule", "objective"
    )
    assert status == 2 and err.count("\n") == 1
    assert "--seed 2" in err and "--rule pareto" in err and "--eps" not in err


def test_a_run_records_its_foam_and_a_resume_keeps_it(tmp_path, capsys):
    out_dir = tmp_path / "foam"
    args = ["run", "--config", "c02", "--out", str(out_dir), "--no-images", "--budget", "2,1,0"]
    status, out, err = _run(capsys, *args, "--foam", "reference")
    assert status == 0, err
    assert out.splitlines()[0].endswith("; foam reference")
    rig = json.loads((out_dir / "proposed" / "run.json").read_text())["rig"]
    assert rig["calibration"] == "reference"
    assert rig["identity"]["sensor"]["calibration"] == "reference"
    assert rig["identity"]["sensor"]["gel_modulus_mpa"] == REFERENCE.gel_modulus_mpa
    status, out, err = _run(capsys, *args, "--resume")
    assert status == 0 and "3 presses" in out, err
    status, _, err = _run(capsys, *args, "--resume", "--foam", "paper")
    assert status == 2 and err.count("\n") == 1 and "--foam reference" in err


def test_the_default_foam_is_recorded_as_before_there_was_a_choice(tmp_path, capsys):
    out_dir = tmp_path / "paper"
    argv = ["run", "--config", "c02", "--out", str(out_dir), "--no-images", "--budget", "1,1,0"]
    status, out, err = _run(capsys, *argv)
    assert status == 0, err
    assert "; foam " not in out.splitlines()[0]
    rig = json.loads((out_dir / "proposed" / "run.json").read_text())["rig"]
    assert rig["calibration"] == "paper"
    # A run recorded before the calibration existed has the same identity, so it resumes.
    assert "calibration" not in rig["identity"]["sensor"]
    assert rig["identity"]["sensor"]["spread_mm"] == PAPER.spread_mm


def test_report_reads_the_folder_of_runs_that_run_writes(tmp_path, capsys):
    out_dir = tmp_path / "both"
    argv = ["run", "--config", "c02", "--policy", "proposed,random", "--budget", "3,1,1"]
    status, out, err = _run(capsys, *argv, "--out", str(out_dir), "--no-images")
    assert status == 0, err
    table = out[out.index("policy") : out.index("base-rate")]

    def rows(text):
        lines = text.splitlines()[2:]
        return [line.split()[:2] for line in lines if line.strip() and not line.startswith(" ")]

    status, again, err = _run(capsys, "report", str(out_dir), "--no-figures")
    assert status == 0, err
    assert rows(again[again.index("policy") : again.index("base-rate")]) == rows(table)
    assert [r[0] for r in rows(table)] == ["proposed", "random"]


def test_a_fixed_method_runs_with_its_fixes_and_the_papers_without(tmp_path, capsys):
    out_dir = tmp_path / "methods"
    argv = ["run", "--config", "c02", "--policy", "proposed,proposed-lse", "--budget", "3,1,1"]
    status, _, err = _run(capsys, *argv, "--out", str(out_dir), "--no-images")
    assert status == 0, err
    paper = json.loads((out_dir / "proposed" / "run.json").read_text())["settings"]
    fixed = json.loads((out_dir / "proposed-lse" / "run.json").read_text())["settings"]
    assert paper["gp"]["prior_probability"] is None and not paper["candidates_in_region"]
    assert fixed["gp"]["prior_probability"] == 0.2 and fixed["candidates_in_region"]
    assert fixed["gp"]["length_prior"] == [15.0, 0.5]


def test_a_run_logged_to_a_file_says_how_far_it_is(tmp_path, capsys):
    """stderr is no terminal under pytest, as in a log file or a CI job: a line per 16 presses."""
    status, _, err = _run(
        capsys,
        "run",
        "--config",
        "c02",
        "--budget",
        "8,16,10",
        "--out",
        str(tmp_path / "r"),
        "--no-images",
    )
    assert status == 0
    lines = [line for line in err.splitlines() if line.startswith("proposed: ")]
    assert [line.split()[1] for line in lines] == ["16/34", "32/34", "34/34"]
    assert "phase exploration" in lines[0] and "CE" in lines[-1]


def test_report_lists_the_policies_in_the_order_asked(tmp_path, capsys):
    out_dir = tmp_path / "order"
    argv = ["run", "--config", "c02", "--policy", "random,proposed", "--budget", "2,1,1"]
    status, _, err = _run(capsys, *argv, "--out", str(out_dir), "--no-images")
    assert status == 0, err
    status, out, _ = _run(capsys, "report", str(out_dir), "--no-figures")
    rows = [
        line.split()[0]
        for line in out.splitlines()
        if line.split()[:1] in (["random"], ["proposed"])
    ]
    assert status == 0 and rows[:2] == ["random", "proposed"]
    assert "other (untimed)" in out
