"""The command line as a whole: no arguments, ``-v`` anywhere, OpenCV kept quiet."""

import pytest

from palpate.cli import build_parser, main


def test_no_arguments_print_the_help_and_exit_2(capsys):
    assert main([]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("usage: palpate") and "COMMAND" in err
    with pytest.raises(SystemExit) as stopped:  # argparse: an action is required
        main(["configs"])
    assert stopped.value.code == 2


@pytest.mark.parametrize(
    "argv, verbose",
    [
        (["-v", "configs", "show", "c01"], 1),
        (["configs", "show", "c01", "-v"], 1),
        (["configs", "-v", "show", "c01"], 1),
        (["run", "--resume", "-vv"], 2),
        (["rig", "check", "--port", "fake://", "-v"], 1),
        (["report", "runs"], 0),
    ],
)
def test_verbose_goes_anywhere_on_the_line(argv, verbose):
    assert build_parser().parse_args(argv).verbose == verbose


def test_opencv_says_nothing_of_its_own_about_a_camera_it_cannot_open(tmp_path, capfd):
    argv = ["rig", "--port", "fake://?speed=0&homed=1", "--camera", "7", "--plate", "c01"]
    assert main([*argv, "--budget", "2,0,0", "--out", str(tmp_path / "run")]) == 2
    err = capfd.readouterr().err
    assert err.startswith("palpate: error: cannot open camera 7") and err.count("\n") == 1


def test_a_closed_pipe_is_a_normal_end(tmp_path):
    """``palpate configs show c01 | head -1``: no error line, status 0."""
    import subprocess
    import sys

    command = f"{sys.executable} -m palpate configs show c01 | head -c 1"
    done = subprocess.run(
        ["bash", "-o", "pipefail", "-c", command], capture_output=True, text=True, timeout=120
    )
    assert done.stderr == "" and done.returncode == 0


@pytest.mark.parametrize(
    "argv, says",
    [
        (["bogus"], "palpate: error: argument COMMAND: invalid choice: 'bogus'"),
        (["run", "--budget"], "palpate run: error: argument --budget: expected one argument"),
        (
            ["configs", "generate", "--out", "x"],
            "palpate configs generate: error: the following arguments are required: --count",
        ),
    ],
)
def test_a_malformed_command_line_is_one_line_without_the_usage_block(capsys, argv, says):
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    err = capsys.readouterr().err
    assert stopped.value.code == 2 and err.startswith(says) and err.count("\n") == 1, err
    assert "usage:" not in err and err.rstrip().endswith("--help)")


@pytest.mark.parametrize(
    "argv, option",
    [
        (["run", "--policy", ""], "--policy"),
        (["run", "--out", ""], "--out"),
        (["bench", "--configs", " "], "--configs"),
        (["rig", "--port", "", "--camera", "synthetic"], "--port"),
    ],
)
def test_an_empty_option_is_refused_not_taken_for_its_default(
    tmp_path, capsys, monkeypatch, argv, option
):
    monkeypatch.chdir(tmp_path)  # where the defaults would have put runs/
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert (
        err
        == f"palpate: error: {option} is empty: give it a value, or leave it out for its default\n"
    )
    assert not (tmp_path / "runs").exists()
