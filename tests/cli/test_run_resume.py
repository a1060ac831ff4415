"""``palpate run``: one layout whatever the number of policies, resumes that read every setting,
and one line (with what is kept and how to go on) when the disk fills up or --out is wrong.

Also tests `cli.origin` (no test file of its own).
"""

import errno
import json
import os
import shlex

import pytest

import palpate.cli.options
from palpate.cli import main
from palpate.explore.runs.journal import RunDirectory

BUDGET = ["--budget", "3,2,1"]


def _run(capsys, *argv):
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def _presses(run_dir):
    records = [json.loads(line) for line in (run_dir / "steps.jsonl").read_text().splitlines()]
    return [(r["x"], r["y"], r["observations"], r["metrics"]) for r in records]


def test_one_policy_is_recorded_in_its_own_folder_as_two_are(tmp_path, capsys):
    status, out, err = _run(
        capsys, "run", "--config", "c02", *BUDGET, "--out", str(tmp_path / "one")
    )
    assert status == 0, err
    assert (tmp_path / "one" / "proposed" / "run.json").is_file()
    assert f"proposed: 6 presses -> {tmp_path / 'one' / 'proposed'}" in out
    status, out, err = _run(capsys, "report", str(tmp_path / "one"), "--no-figures")
    assert status == 0 and "1 episode over 1 configuration\n" in out
    from palpate.explore.sweeps.reading import load_results

    assert [s.configuration for s in load_results(tmp_path / "one").summaries] == ["c02"]


@pytest.mark.slow
def test_a_resume_reads_the_plate_and_the_policies_not_yet_started(tmp_path, capsys, monkeypatch):
    out_dir = tmp_path / "both"
    argv = ["run", "--config", "c03", "--policy", "proposed,random", *BUDGET, "--seed", "1"]
    status, _, err = _run(capsys, *argv, "--out", str(tmp_path / "whole"), "--no-images")
    assert status == 0, err
    calls = {"n": 0}
    real = palpate.cli.options.Progress.__call__

    def interrupted(self, record):
        calls["n"] += 1
        if calls["n"] == 4:  # a kill during the first policy's episode
            raise KeyboardInterrupt
        real(self, record)

    monkeypatch.setattr(palpate.cli.options.Progress, "__call__", interrupted)
    status, _, _ = _run(capsys, *argv, "--out", str(out_dir), "--no-images")
    assert status == 130 and not (out_dir / "random" / "run.json").exists()
    monkeypatch.setattr(palpate.cli.options.Progress, "__call__", real)
    # No --config (c01 is the default), no --policy, no budget: all from the directory.
    status, out, err = _run(capsys, "run", "--out", str(out_dir), "--resume", "--no-images")
    assert status == 0, err
    assert out.startswith("c03: 100 beads; seed 1; budget 3+2+1")
    for policy in ("proposed", "random"):
        assert _presses(out_dir / policy) == _presses(tmp_path / "whole" / policy)


def test_a_resume_names_every_disagreeing_option_at_once(tmp_path, capsys):
    out_dir = tmp_path / "r"
    status, _, err = _run(capsys, "run", "--config", "c02", *BUDGET, "--out", str(out_dir))
    assert status == 0, err
    status, out, err = _run(
        capsys,
        "run",
        "--out",
        str(out_dir),
        "--resume",
        "--config",
        "c04",
        "--policy",
        "random",
        "--budget",
        "3,2,2",
    )
    assert status == 2 and out == "" and err.count("\n") == 1
    for named in ("--policy proposed", "--config c02", "--budget 3,2,1"):
        assert named in err


@pytest.mark.slow
def test_a_full_disk_stops_with_the_file_what_is_kept_and_the_command(
    tmp_path, capsys, monkeypatch
):
    whole = tmp_path / "whole"
    status, _, err = _run(capsys, "run", "--config", "c02", *BUDGET, "--out", str(whole))
    assert status == 0, err
    out_dir = tmp_path / "full"
    real_fsync, calls = os.fsync, {"n": 0}

    def fsync(fd):
        calls["n"] += 1
        if calls["n"] == 12:  # a press's file, halfway through the episode
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    status, _, err = _run(capsys, "run", "--config", "c02", *BUDGET, "--out", str(out_dir))
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert status == 2 and err.count("\n") == 1, err
    assert f"{out_dir / 'proposed'}" in err and "No space left on device" in err
    assert "presses recorded in" in err and not list(out_dir.rglob("*.tmp"))
    assert "; make room and continue with: " in err
    command = err.split("continue with: ", 1)[1].strip()
    assert command == f"palpate run --out {out_dir} --resume --budget 3,2,1"  # its record's
    status, _, err = _run(capsys, *shlex.split(command)[1:])
    assert status == 0, err
    assert _presses(out_dir / "proposed") == _presses(whole / "proposed")


@pytest.mark.parametrize("target", ["file", "/proc/palpate", "/proc"])
def test_an_out_where_nothing_can_be_written_is_one_line_before_any_header(
    tmp_path, capsys, target
):
    if target == "file":
        target = tmp_path / "taken"
        target.write_text("x")
    status, out, err = _run(capsys, "run", "--config", "c02", *BUDGET, "--out", str(target))
    assert status == 2 and out == "" and err.count("\n") == 1
    assert err.startswith(f"palpate: error: --out {target}")


def test_a_policy_named_twice_is_refused(tmp_path, capsys):
    status, out, err = _run(capsys, "run", "--policy", "proposed,proposed", "--out", str(tmp_path))
    assert status == 2 and out == "" and "--policy names proposed twice" in err


@pytest.mark.slow
def test_a_press_missing_in_the_middle_is_named_and_the_later_ones_kept(tmp_path, capsys):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    for out_dir in (whole, cut):
        status, _, err = _run(capsys, "run", "--config", "c02", *BUDGET, "--out", str(out_dir))
        assert status == 0, err
    run_dir = cut / "proposed"
    (run_dir / "result.json").unlink()  # as if stopped before its end
    (run_dir / "touches" / "00002.npz").unlink()
    status, out, err = _run(capsys, "run", "--out", str(cut), "--resume")
    assert status == 2 and out == "" and err.count("\n") == 1
    assert "00002.npz is missing, and 3 presses recorded after it (3-5)" in err
    assert "--repress" in err and "minutes on a live rig" in err
    assert sorted(p.name for p in (run_dir / "touches").glob("*.npz"))[2:] == [
        "00003.npz",
        "00004.npz",
        "00005.npz",
    ]  # nothing was changed
    status, out, err = _run(capsys, "run", "--out", str(cut), "--resume", "--repress")
    assert status == 0, err
    (kept,) = (run_dir / "touches").glob("set-aside-*")
    assert sorted(p.name for p in kept.iterdir()) == ["00003.npz", "00004.npz", "00005.npz"]
    assert _presses(run_dir) == _presses(whole / "proposed")  # the simulator presses the same


def test_report_on_a_run_stopped_while_writing_its_final_files(tmp_path, capsys):
    out_dir = tmp_path / "r"
    status, _, err = _run(capsys, "run", "--config", "c02", *BUDGET, "--out", str(out_dir))
    assert status == 0, err
    run_dir = out_dir / "proposed"
    (run_dir / "result.json").unlink()  # killed before the last file, while writing a map
    (run_dir / "snapshots.npz").rename(run_dir / "snapshots.npz.tmp")
    status, out, err = _run(capsys, "report", str(out_dir), "--no-figures")
    assert status == 0, err
    assert f"{run_dir} is unfinished: 6 presses recorded and no final maps" in out
    (run_dir / "snapshots.npz.tmp").rename(run_dir / "snapshots.npz")
    (run_dir / "maps.npz").unlink()
    (run_dir / "result.json").write_text("{}")
    status, out, err = _run(capsys, "report", str(out_dir), "--no-figures")
    assert status == 2 and err.count("\n") == 1
    assert "its final files are damaged or missing (no maps.npz)" in err
    status, out, err = _run(capsys, "run", "--out", str(out_dir), "--resume")
    assert status == 0 and (run_dir / "maps.npz").is_file()


def test_an_out_on_a_full_disk_is_one_line_before_any_header(tmp_path, capsys, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    status, out, err = _run(capsys, "run", "--config", "c02", *BUDGET, "--out", str(tmp_path))
    assert status == 2 and out == "" and err.count("\n") == 1
    assert err.startswith(f"palpate: error: --out {tmp_path}: cannot write there (No space left")
    assert list(tmp_path.iterdir()) == []


def _interrupt_at(monkeypatch, press):
    real = palpate.cli.options.Progress.__call__
    calls = {"n": 0}

    def interrupted(self, record):
        calls["n"] += 1
        if calls["n"] == press:
            raise KeyboardInterrupt
        real(self, record)

    monkeypatch.setattr(palpate.cli.options.Progress, "__call__", interrupted)
    return lambda: monkeypatch.setattr(palpate.cli.options.Progress, "__call__", real)


@pytest.mark.parametrize("images", [False, True])
def test_a_resume_stores_what_the_run_stored(tmp_path, capsys, monkeypatch, images):
    from palpate.explore.runs.journal import RunDirectory

    out_dir = tmp_path / "r"
    argv = ["run", "--config", "c02", *BUDGET, "--out", str(out_dir)]
    restore = _interrupt_at(monkeypatch, 3)
    flag = [] if images else ["--no-images"]
    assert _run(capsys, *argv, *flag)[0] == 130
    restore()
    run = RunDirectory(out_dir / "proposed")
    assert run.stores_images() is images
    if images:  # the flag against what is stored is refused, nothing changed
        status, _, err = _run(capsys, "run", "--out", str(out_dir), "--resume", "--no-images")
        assert status == 2 and "stores every press's depth image" in err
    status, _, err = _run(capsys, "run", "--out", str(out_dir), "--resume")  # no flag given
    assert status == 0, err
    run = RunDirectory.open(out_dir / "proposed")
    kept = [run.read_touch(i).depth is not None for i in range(run.touch_count())]
    assert kept == [images] * 6


def test_a_damaged_depth_image_is_not_carried_into_a_finished_run(tmp_path, capsys, monkeypatch):
    import zipfile

    out_dir = tmp_path / "r"
    argv = ["run", "--config", "c02", "--budget", "4,2,2", "--out", str(out_dir)]
    restore = _interrupt_at(monkeypatch, 7)
    assert _run(capsys, *argv)[0] == 130
    restore()
    touch = out_dir / "proposed" / "touches" / "00003.npz"
    with zipfile.ZipFile(touch) as archive:  # flip one byte inside the depth image's member
        member = next(i for i in archive.infolist() if "depth" in i.filename)
    data = bytearray(touch.read_bytes())
    local = member.header_offset  # the local header: 30 bytes, the name, its own extra field
    extra = int.from_bytes(data[local + 28 : local + 30], "little")
    data[local + 30 + len(member.filename) + extra + member.compress_size // 2] ^= 0xFF
    touch.write_bytes(bytes(data))
    status, _, err = _run(capsys, "run", "--out", str(out_dir), "--resume")
    assert status == 2 and "00003.npz" in err and "--repress" in err


def _metrics(run_dir):
    records = [json.loads(line) for line in (run_dir / "steps.jsonl").read_text().splitlines()]
    return [(r["index"], r["x"], r["y"], r["metrics"]) for r in records]


def test_step_records_of_another_run_are_measured_again_not_trusted(tmp_path, capsys, monkeypatch):
    argv = ["run", "--config", "c02", *BUDGET, "--no-images"]
    for seed in ("0", "1"):
        out = tmp_path / f"whole{seed}"
        assert _run(capsys, *argv, "--seed", seed, "--out", str(out))[0] == 0
    partial = tmp_path / "partial"
    restore = _interrupt_at(monkeypatch, 4)
    assert _run(capsys, *argv, "--out", str(partial))[0] == 130
    restore()
    other = (tmp_path / "whole1" / "proposed" / "steps.jsonl").read_text().splitlines()
    (partial / "proposed" / "steps.jsonl").write_text("\n".join(other[:3]) + "\n")
    status, _, err = _run(capsys, "run", "--out", str(partial), "--resume")
    assert status == 0, err
    assert _metrics(partial / "proposed") == _metrics(tmp_path / "whole0" / "proposed")


@pytest.mark.parametrize("damage", ["swapped", "deleted"])
def test_a_finished_run_whose_records_are_not_its_own_is_refused(tmp_path, capsys, damage):
    argv = ["run", "--config", "c02", *BUDGET, "--no-images"]
    for seed in ("0", "1"):
        assert _run(capsys, *argv, "--seed", seed, "--out", str(tmp_path / seed))[0] == 0
    steps = tmp_path / "0" / "proposed" / "steps.jsonl"
    if damage == "swapped":
        steps.write_bytes((tmp_path / "1" / "proposed" / "steps.jsonl").read_bytes())
    else:
        steps.unlink()
    status, _, err = _run(capsys, "report", str(tmp_path / "0"), "--no-figures")
    assert status == 2 and err.count("\n") == 1
    assert "do not belong to this run's presses" in err


def test_a_directory_or_file_in_the_way_is_not_a_full_disk(tmp_path, capsys):
    """Is a directory / Not a directory / File exists: move it, not 'make room'."""
    blocked = tmp_path / "blocked"
    (blocked / "proposed" / "touches" / "00001.npz").mkdir(parents=True)
    status, _, err = _run(capsys, "run", "--budget", "3,0,0", "--out", str(blocked))
    assert status == 2 and err.count("\n") == 1, err
    assert "00001.npz: cannot write (Is a directory); 1 press recorded in" in err
    assert "; move what is in the way and continue with: palpate run" in err
    assert "make room" not in err
    watched = tmp_path / "watched"
    (watched / "proposed").mkdir(parents=True)
    (watched / "proposed" / "watch").write_text("")
    status, _, err = _run(capsys, "run", "--budget", "3,0,0", "--out", str(watched))
    assert status == 2 and "[Errno" not in err
    where = watched / "proposed" / "watch"
    assert err == f"palpate: error: {where}: a file stands where a directory must be\n"


def _disk_full_at(monkeypatch, presses):
    """Make the next episode stop with a full disk when its ``presses``-th touch is written."""
    real_fsync, calls = os.fsync, {"n": 0}

    def fsync(fd):
        name = os.readlink(f"/proc/self/fd/{fd}")
        if "/touches/" in name and name.endswith(".tmp"):
            calls["n"] += 1
            if calls["n"] == presses:
                raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return lambda: monkeypatch.setattr(os, "fsync", real_fsync)


def test_the_origin_carries_every_option_and_the_printed_command_runs_the_same(
    tmp_path, capsys, monkeypatch
):
    """Written once before the first press; a bare resume and the printed command both
    continue the same experiment, and an option given again that differs is named."""
    typed = ["--budget", "3,2,1", "--seed", "2", "--theta", "25,10", "--no-images"]
    typed += ["--snapshot-every", "2"]
    whole = tmp_path / "whole"
    assert _run(capsys, "run", "--config", "c02", *typed, "--out", str(whole))[0] == 0
    cut = tmp_path / "cut"
    restore = _disk_full_at(monkeypatch, 4)
    status, _, err = _run(capsys, "run", "--config", "c02", *typed, "--out", str(cut))
    restore()
    assert status == 2 and "3 presses recorded in" in err, err
    recorded = (cut / "proposed" / "origin.json").read_text()
    origin = json.loads(recorded)
    assert {"configuration", "plate", "policy", "seed", "budget", "settings"} <= set(origin)
    assert origin["seed"] == 2 and origin["settings"]["gp"]["theta"] == [25.0, 10.0]
    assert origin["options"] == {"no_images": True, "snapshot_every": 2, "foam": "paper"}
    command = shlex.split(err.split("continue with: ", 1)[1])
    for option in ("--budget", "--seed", "--theta"):
        assert command[command.index(option) + 1] == typed[typed.index(option) + 1], option
    assert "--no-images" in command and command[command.index("--snapshot-every") + 1] == "2"
    status, _, err = _run(capsys, "run", "--out", str(cut), "--resume", "--snapshot-every", "5")
    assert status == 2 and "was recorded with --snapshot-every 2" in err
    assert (cut / "proposed" / "origin.json").read_text() == recorded  # written once
    status, _, err = _run(capsys, *command[1:])
    assert status == 0, err
    assert _presses(cut / "proposed") == _presses(whole / "proposed")
    assert RunDirectory.open(cut / "proposed").stores_images() is False
    snapshots = sorted(p.name for p in (cut / "proposed" / "watch").glob("*.png"))
    assert snapshots == sorted(p.name for p in (whole / "proposed" / "watch").glob("*.png"))


OLD_RUN_ORIGIN = {  # as `palpate run` noted a planned run before origins were EpisodeSpecs
    "configuration": "c02",
    "request": {
        "seed": 1,
        "budget": {"prior": 2, "exploration": 1, "mapping": 1, "variance_stop": None},
        "settings": {},
        "policy": {"name": "random", "prior": "sobol", "rule": "pareto", "label": None},
    },
    "order": 0,
}


def test_origins_recorded_before_are_read_as_they_are(tmp_path, capsys):
    from palpate.cli.origin import RunOrigin
    from palpate.sim.plate import BeadConfiguration, bundled_configurations

    plate = BeadConfiguration.read(bundled_configurations()[1]).to_text()
    old_rig = RunOrigin.from_json({"configuration": "c02", "plate": plate}, "rig origin")
    assert old_rig.plate == plate and old_rig.request is None and old_rig.options == {}
    planned = tmp_path / "out" / "random"
    planned.mkdir(parents=True)
    (planned / "origin.json").write_text(json.dumps({**OLD_RUN_ORIGIN, "plate": plate}))
    status, out, err = _run(capsys, "run", "--out", str(tmp_path / "out"), "--resume")
    assert status == 0, err
    assert "seed 1; budget 2+1+1" in out and "random: 4 presses" in out
    assert json.loads((planned / "origin.json").read_text())["request"]["seed"] == 1  # as it was
