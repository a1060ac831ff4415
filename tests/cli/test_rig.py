"""`palpate rig` and `palpate rig check` against fake://, through palpate.cli.main.

Also tests `hardware.check`, `hardware.grbl.setup`, `cli.rig_tools` (no test file of their own).
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

import palpate.cli.rig
from palpate.cli import main
from palpate.explore.runs.journal import RunDirectory
from palpate.hardware.calibration import default_calibration_path

BUDGET = "3,1,1"  # 5 presses
TOTAL = 5


def _trust(port: str) -> list[str]:
    """The option that lets a rig move on the emulator's ``homed=1`` position (lines unchanged)."""
    return ["--trust-position", "the emulator starts homed (homed=1)"] if "homed=1" in port else []


@pytest.fixture
def config(tmp_path: Path) -> Path:
    """The bundled calibration without the dwell, so dry runs are quick."""
    text = default_calibration_path().read_text().replace("dwell_s = 0.3 ", "dwell_s = 0.0 ")
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path


def _rig(port: str, out: Path | None, config: Path, *extra: str) -> int:
    args = ["rig", "--port", port, "--camera", "synthetic", "--plate", "c01", *_trust(port)]
    args += ["--config", str(config), "--budget", BUDGET, *extra]
    return main(args + (["--out", str(out)] if out else []))


def _press_points(run: Path) -> list[tuple[float, float]]:
    records = [json.loads(line) for line in (run / "steps.jsonl").read_text().splitlines()]
    return [(r["x"], r["y"]) for r in records]


def test_rig_check_reports_firmware_settings_state_and_position(capsys, config):
    assert main(["rig", "check", "--port", "fake://?speed=0", "--config", str(config)]) == 0
    out = capsys.readouterr().out
    assert "firmware  Grbl 1.1h (build 1.1h.20190825" in out and "128-byte receive buffer" in out
    assert "state     Alarm" in out and "palpate rig --home" in out
    assert "machine   X0.000 Y0.000 Z0.000 mm (MPos)" in out
    assert "workspace X350.000 Y200.000 Z75.000 mm (outside the envelope" in out
    assert re.search(r"\$130=400\s+X-axis maximum travel", out)


def test_a_whole_episode_and_an_interrupted_one_resumed(tmp_path, capsys, config):
    whole = tmp_path / "whole"
    assert _rig("fake://?speed=0&homed=1", whole, config) == 0
    out = capsys.readouterr().out
    assert f"rig: {TOTAL} presses -> {whole}" in out and "AP end" in out
    assert RunDirectory.open(whole).config["rig"]["identity"]["rig"] == "CncRig"
    reference = RunDirectory(whole).read_arrays("rig")["reference_frame"]
    assert reference.shape == (640, 640) and reference.dtype == np.uint8

    # The link drops during the fourth press (lines: 2 at connect, 1 setup, 6 + 5 + 5 presses).
    broken = tmp_path / "broken"
    assert _rig("fake://?speed=0&homed=1&disconnect_at=22", broken, config) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1  # one line, telling how to go on
    assert "link to GRBL was lost; 3 presses recorded in" in error[0]
    assert f"palpate rig --resume {broken}" in error[0] and error[0].endswith("--home")
    assert len(list((broken / "touches").glob("*.npz"))) == 3

    # A fresh board powers up locked: without --home the resume refuses to move.
    assert _rig("fake://?speed=0", None, config, "--resume", str(broken)) == 2
    assert "GRBL is in Alarm" in capsys.readouterr().err

    log = tmp_path / "wire.log"
    resume = ("--resume", str(broken), "--home", "--wire-log", str(log))
    assert _rig("fake://?speed=0", None, config, *resume) == 0
    # No press lost or repeated: the resumed run pressed only the last two, and ended exactly
    # where the run that never stopped did.
    assert log.read_text().count(" F120.0") == TOTAL - 3
    assert _press_points(broken) == _press_points(whole)
    assert len(list((broken / "touches").glob("*.npz"))) == TOTAL
    resumed = np.load(broken / "maps.npz")
    uninterrupted = np.load(whole / "maps.npz")
    for name in uninterrupted.files:
        assert np.array_equal(resumed[name], uninterrupted[name]), name


def test_interrupt_says_how_to_continue(tmp_path, capsys, config, monkeypatch):
    def interrupted(*args, **kwargs):
        kwargs["run_dir"].start({})  # the CLI's handle: the run has begun when Ctrl-C comes
        raise KeyboardInterrupt

    monkeypatch.setattr(palpate.cli.rig, "run_episode", interrupted)
    assert _rig("fake://?speed=0&homed=1", tmp_path / "run", config) == 130
    err = capsys.readouterr().err
    assert "the machine is stopped; continue with: palpate rig --resume" in err
    assert "re-home" not in err and err.strip().endswith("--home")  # a new process must home


def test_missing_options_and_missing_depth_model(tmp_path, capsys, config):
    assert main(["rig", "--port", "fake://?speed=0"]) == 2
    assert "needs --port URL and --camera SOURCE" in capsys.readouterr().err
    frames = tmp_path / "frames"
    frames.mkdir()
    np.save(frames / "reference.npy", np.zeros((640, 640), np.uint8))
    args = ["rig", "--port", "fake://?speed=0&homed=1", "--camera", f"dir:{frames}"]
    code = main([*args, "--config", str(config), "--out", str(tmp_path / "run")])
    assert code == 2
    assert "rig.toml: no depth model: set [depth] model" in capsys.readouterr().err


def _recorded_sensor(tmp_path: Path, config: Path) -> tuple[Path, Path]:
    """Recorded frames and depth images, one per press, each different; a config replaying them."""
    frames, depths = tmp_path / "frames", tmp_path / "depths"
    frames.mkdir()
    depths.mkdir()
    np.save(frames / "reference.npy", np.zeros((640, 640), np.uint8))
    np.save(depths / "reference.npy", np.zeros((640, 640), np.float32))
    v, u = np.mgrid[0:640, 0:640]
    for k in range(TOTAL):
        np.save(frames / f"press_{k}.npy", np.full((640, 640), k + 1, np.uint8))
        bump = (u - 100 - 100 * k) ** 2 + (v - 320) ** 2 < 40**2  # a bead, a new place each time
        np.save(depths / f"press_{k}.npy", np.where(bump, 3.0, 0.0).astype(np.float32))
    replay = tmp_path / "replay.toml"
    replay.write_text(config.read_text() + f'\n[depth]\nreplay_dir = "{depths}"\n')
    return frames, replay


def test_resume_with_recorded_frames_continues_at_the_next_recording(tmp_path, capsys, config):
    frames, replay = _recorded_sensor(tmp_path, config)

    def rig(port: str, *extra: str) -> int:
        args = ["rig", "--port", port, "--camera", f"dir:{frames}", "--config", str(replay)]
        args += _trust(port)
        return main([*args, "--budget", BUDGET, *extra])

    whole, broken = tmp_path / "whole", tmp_path / "broken"
    assert rig("fake://?speed=0&homed=1", "--out", str(whole)) == 0
    assert rig("fake://?speed=0&homed=1&disconnect_at=22", "--out", str(broken)) == 2
    assert rig("fake://?speed=0", "--resume", str(broken), "--home") == 0
    capsys.readouterr()
    for index in range(TOTAL):
        a, b = (
            RunDirectory.open(whole).read_touch(index),
            RunDirectory.open(broken).read_touch(index),
        )
        assert np.array_equal(a.depth, b.depth), index
        assert a.meta["frame_source"] == b.meta["frame_source"] == f"press_{index}.npy"
        assert a.meta["press_index"] == b.meta["press_index"] == index


def test_advice_after_a_failed_start_or_resume_is_a_command_that_works(tmp_path, capsys, config):
    run = tmp_path / "run"
    assert _rig("fake://?speed=0", run, config) == 2  # power-up lock, no --home: nothing ran
    error = capsys.readouterr().err
    assert "nothing ran; home it and start with: palpate rig" in error and "--resume" not in error
    assert not (run / "origin.json").exists()  # nothing noted that a new command must match
    assert f"--out {run}" in error and error.strip().endswith("--home")

    broken = tmp_path / "broken"
    assert _rig("fake://?speed=0&homed=1&disconnect_at=22", broken, config) == 2
    capsys.readouterr()
    assert _rig("fake://?speed=0", None, config, "--resume", str(broken)) == 2  # not homed
    error = capsys.readouterr().err
    assert "3 presses recorded" in error and f"--resume {broken}" in error


def test_line_noise_with_a_wire_log_does_not_stop_the_run(tmp_path, capsys, config):
    run, wire = tmp_path / "run", tmp_path / "run.wire"
    status = _rig("fake://?speed=0&homed=1&garbage_at=3", run, config, "--wire-log", str(wire))
    assert status == 0, capsys.readouterr().err
    assert "\\x" in wire.read_text() and f"rig: {TOTAL} presses" in capsys.readouterr().out


@pytest.mark.parametrize(
    "fault", ["alarm_at=30&alarm_code=2", pytest.param("stall_at=30", marks=pytest.mark.slow)]
)
def test_a_stop_that_keeps_the_position_says_how_to_continue_without_the_fault(
    tmp_path, capsys, config, fault
):
    run = tmp_path / "run"
    assert _rig(f"fake://?speed=0&homed=1&{fault}", run, config) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert re.search(r"; \d presses recorded in .*; continue with: palpate rig --resume", error)
    command = error.split("continue with: ", 1)[1]
    assert "_at=" not in command and "alarm_code" not in command
    assert command.endswith("--home") and "re-home" not in error  # kept, but a new process homes
    assert main(shlex.split(command)[1:]) == 0, capsys.readouterr().err
    assert f"rig: {TOTAL} presses -> {run}" in capsys.readouterr().out


def test_without_a_plate_the_rig_says_why_the_metrics_are_empty(tmp_path, capsys, config):
    args = ["rig", "--port", "fake://?speed=0&homed=1", "--camera", "synthetic"]
    args += _trust("homed=1")
    run = tmp_path / "run"
    assert main([*args, "--config", str(config), "--budget", BUDGET, "--out", str(run)]) == 0
    assert "no ground truth (give --plate FILE" in capsys.readouterr().out
    status = main([*args, "--config", str(config), "--resume", str(run), "--policy", "random"])
    assert status == 2 and "was recorded with --policy proposed" in capsys.readouterr().err


def test_a_resume_keeps_the_recorded_plate_and_refuses_another(tmp_path, capsys, config):
    run = tmp_path / "run"
    assert _rig("fake://?speed=0&homed=1&disconnect_at=22", run, config) == 2  # 3 presses
    capsys.readouterr()
    connection = ["--port", "fake://?speed=0&homed=1", "--camera", "synthetic", "--home"]
    resume = ["rig", *connection, "--config", str(config), "--resume", str(run)]
    assert main([*resume, "--plate", "c02"]) == 2
    assert "another plate than --plate c02" in capsys.readouterr().err
    assert main(resume) == 0, capsys.readouterr().err  # no --plate: the recorded one
    records = [json.loads(line) for line in (run / "steps.jsonl").read_text().splitlines()]
    assert len(records) == TOTAL and all(r["metrics"] is not None for r in records)


def test_rig_check_names_the_version_when_the_port_did_not_reset(capsys):
    assert main(["rig", "check", "--port", "fake://?speed=0&homed=1&banner=0"]) == 0
    assert "firmware  Grbl 1.1h (build 1.1h.20190825" in capsys.readouterr().out


def test_rig_check_on_grblhal(capsys):
    assert main(["rig", "check", "--port", "fake://?speed=0&homed=1&firmware=grblhal"]) == 0
    assert "firmware  grblHAL 1.1h" in capsys.readouterr().out


def test_rig_setup_shows_the_differences_and_writes_them_when_told(capsys, config, monkeypatch):
    import io

    port = "fake://?speed=0&homed=1&set=20:0&set=130:200&set=112:100"
    args = ["rig", "setup", "--port", port, "--config", str(config)]
    monkeypatch.setattr("sys.stdin", io.StringIO("n\n"))
    assert main(args) == 0
    out = capsys.readouterr().out
    assert re.search(r"\$20\s+0 -> 1\s+soft limits enable", out)
    assert re.search(r"\$130\s+200 -> 352\s+X-axis maximum travel", out)
    assert re.search(r"\$112\s+100 -> 480\s+Z-axis maximum rate", out)
    assert "$131" not in out and "$22 " not in out  # what already serves is left alone
    assert "nothing written" in out

    from palpate.hardware.calibration import load_calibration
    from palpate.hardware.grbl.controller import GrblController
    from palpate.hardware.grbl.setup import required_changes, write_changes

    with GrblController(port) as grbl:  # the same board state, answered yes this time
        changes = required_changes(load_calibration(config), grbl.settings)
        after = write_changes(grbl, changes)
        assert (after[20], after[130], after[112]) == (1.0, 352.0, 480.0)
        assert required_changes(load_calibration(config), after) == []


def test_rig_setup_yes_writes(capsys, config):
    port = "fake://?speed=0&homed=1&set=20:0"
    assert main(["rig", "setup", "--port", port, "--config", str(config), "--yes"]) == 0
    assert "written: $20=1" in capsys.readouterr().out


def test_a_long_feed_hold_stops_the_run_with_what_happened_and_how_to_go_on(
    tmp_path, capsys, config, monkeypatch
):
    held = tmp_path / "held.toml"
    held.write_text(
        config.read_text().replace("motion_margin_s = 5.0", "motion_margin_s = 0.0\nhold_s = 0.3")
    )
    import palpate.hardware.grbl.controller as grbl_module

    sync = grbl_module.GrblController.sync
    calls = []

    def sync_with_a_hold(self, timeout_s=None, **kwargs):
        calls.append(timeout_s)
        if len(calls) == 7:  # the operator holds the machine during the fourth press ...
            self.feed_hold()
            timeout_s = 0.1  # ... for longer than the motion should take
        return sync(self, timeout_s, **kwargs)

    monkeypatch.setattr(grbl_module.GrblController, "sync", sync_with_a_hold)
    code = _rig("fake://?speed=0.02&homed=1", tmp_path / "run", held)
    assert code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1
    assert "feed hold (Hold:0) for more than 0.3 s" in error[0]
    assert "presses recorded in" in error[0] and f"--resume {tmp_path / 'run'}" in error[0]
    assert "re-home" not in error[0]  # the position was kept (a new process still homes)


def _calibrate(
    config: Path, camera: str, *extra: str, port: str = "fake://?speed=0&homed=1"
) -> int:
    args = ["rig", "calibrate", "--port", port, "--camera", camera, "--config", str(config)]
    args += _trust(port)
    return main([*args, "--hole", "4,15", "--side", "5", "--step", "2", *extra])


def test_rig_calibrate_measures_a_mounting_error_with_synthetic_frames(tmp_path, capsys, config):
    from palpate.hardware.calibration import load_calibration

    assert _calibrate(config, "synthetic", "--out", str(tmp_path / "true.toml")) == 0
    mounted = "synthetic:dx=1.5,dy=-1,scale=1.03,rotation=2"
    assert _calibrate(config, mounted, "--out", str(tmp_path / "mounted.toml")) == 0
    out = capsys.readouterr().out
    assert "sensor pose from" in out and "offset x     +1.5" in out
    true, found = (
        load_calibration(tmp_path / "true.toml"),
        load_calibration(tmp_path / "mounted.toml"),
    )
    # The sensor's axis is 1.5, -1 mm from the tool point: the origin moves by minus that.
    shift = np.subtract(found.machine.origin_mm, true.machine.origin_mm)
    assert shift == pytest.approx((-1.5, 1.0, 0.0), abs=0.03)
    assert found.camera.rotation_deg - true.camera.rotation_deg == pytest.approx(2.0, abs=0.1)
    assert found.camera.mm_per_px / true.camera.mm_per_px == pytest.approx(1.03, rel=0.005)
    assert _calibrate(config, "synthetic", "--out", str(tmp_path / "true.toml")) == 2
    assert "exists" in capsys.readouterr().err


def test_rig_calibrate_reports_the_detection_curve_of_its_presses(tmp_path, capsys, config):
    assert _calibrate(config, "synthetic", "--out", str(tmp_path / "c.toml")) == 0
    out = capsys.readouterr().out
    head = "detection by the bead's offset from the sensor axis, press depth 12 mm (felt/pressed):"
    assert head in out
    rows = out.split(head, 1)[1].split("clear radius", 1)[0]
    cells = re.findall(r"(\d+\.\d) mm +(\d+)/(\d+)", rows)
    assert sum(int(n) for _, _, n in cells) == 2 * 5 * 5  # every press of the two patterns
    assert all(f == n for d, f, n in cells if float(d) <= 3.0)  # under the dome: always felt
    assert re.search(r"clear radius at 95 % detection [>= ]*\d+\.\d mm.*\(50 presses\)", out)
    # written into the calibration: the live rig reports it to the policies (`Rig.footprint`)
    from palpate.hardware.calibration import load_calibration

    written = load_calibration(tmp_path / "c.toml").footprint
    assert written is not None and written.source.startswith("rig calibrate (")
    assert [
        (f"{d:.1f}", str(f), str(n))
        for d, f, n in zip(written.offsets_mm, written.felt, written.presses, strict=True)
    ] == cells


def test_rig_calibrate_shows_a_diff_and_applies_it_when_accepted(
    tmp_path, capsys, config, monkeypatch
):
    import io

    before = config.read_text()
    monkeypatch.setattr("sys.stdin", io.StringIO("n\n"))
    assert _calibrate(config, "synthetic:dx=1,dy=0.5") == 0
    out = capsys.readouterr().out
    assert "-origin_mm = [-350.0, -200.0, -75.0]" in out and "+origin_mm = [-351.0" in out
    assert "nothing written" in out and config.read_text() == before
    monkeypatch.setattr("sys.stdin", io.StringIO("y\n"))
    assert _calibrate(config, "synthetic:dx=1,dy=0.5") == 0
    assert "+origin_mm" in capsys.readouterr().out and config.read_text() != before
    assert "# GRBL machine position (MPos, after homing)" in config.read_text()  # comments kept


def test_rig_calibrate_names_a_hole_off_the_plate(capsys, config):
    assert _calibrate(config, "synthetic", "--hole", "4,40") == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "outside the 10 x 34 plate" in error[0]


def _raster(port: str, config: Path, *extra: str) -> int:
    args = ["rig", "raster", "--port", port, "--camera", "synthetic", "--plate", "c01"]
    args += _trust(port)
    return main([*args, "--config", str(config), "--step", "10", "--area", "100,150,20,60", *extra])


@pytest.mark.slow
def test_rig_raster_records_resumes_and_replays(tmp_path, capsys, config):
    raster = tmp_path / "raster"
    # 6 x 5 presses; the link drops in the 13th (2 lines at connect, 1 setup, 6 + 5 x 5 ...).
    assert _raster("fake://?speed=0&homed=1&disconnect_at=62", config, "--out", str(raster)) == 2
    err = capsys.readouterr().err
    assert "link to GRBL was lost" in err or "lost" in err
    recorded = RunDirectory.open(raster).readable_touches()
    assert 0 < recorded < 30
    assert _raster("fake://?speed=0", config, "--resume", str(raster), "--home") == 0
    out = capsys.readouterr().out
    assert f"raster: 30 presses at 10 mm -> {raster} ({recorded} were recorded before)" in out
    assert f"palpate rig --replay {raster}" in out
    assert RunDirectory.open(raster).touch_positions().shape == (30, 2)

    run = tmp_path / "replayed"
    args = ["rig", "--replay", str(raster), "--budget", "3,1,1", "--out", str(run)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "replaying 30 presses" in out and "radius 7.07 mm" in out
    assert f"rig: 5 presses -> {run}" in out and "AP end" in out
    assert re.search(r"replay: answered from \d+ of 5 presses off a recorded point; mean", out)
    assert RunDirectory.open(run).config["rig"]["identity"]["rig"] == "ReplayRig"

    sweep = tmp_path / "sweep"
    bench = ["bench", "--replay", str(raster), "--inline", "--seeds", "1", "--budget", "3,1,1"]
    assert main([*bench, "--out", str(sweep), "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "2 episodes (1 configuration x 2 policies x 1 seed)" in out
    assert "proposed" in out and "random" in out
    stored = RunDirectory.open(sweep / "episodes" / "replay-raster" / "random" / "s0")
    assert stored.config["rig"]["identity"]["source"] == str(raster)

    far = ["rig", "--replay", str(raster), "--replay-radius", "0.5", "--budget", "3,1,1"]
    assert main([*far, "--out", str(tmp_path / "far")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "no recorded press within 0.50 mm" in error[0]


def test_a_machine_never_homed_is_not_pressed_and_every_resume_says_why_it_trusts(
    tmp_path, capsys, config
):
    """Unlocked with $X after power-up: Idle, MPos counted from power-up; palpate must not press."""
    port = "fake://?speed=0&power_up=unlocked"
    run = tmp_path / "run"
    assert _rig(port, run, config) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "no reason to trust GRBL's position" in error[0]
    assert error[0].endswith("--home") and not (run / "touches").exists()
    assert _rig(f"{port}&disconnect_at=12", run, config, "--home") == 2  # homes, then stops
    capsys.readouterr()
    assert json.loads((run / "run.json").read_text())["rig"]["position_trust"]["homed"] is True
    assert _rig(port, None, config, "--resume", str(run)) == 2  # a new process: no reason yet
    assert "no reason to trust" in capsys.readouterr().err
    resume = ("--resume", str(run), "--trust-position", "homed in the last session")
    assert _rig(port, None, config, *resume) == 0, capsys.readouterr().err
    sessions = json.loads((run / "rig_sessions.json").read_text())
    assert [s["position_trust"]["reason"] for s in sessions] == ["homed in the last session"]


@pytest.mark.parametrize("tool", ["calibrate", "raster"])
def test_the_rig_tools_that_move_need_a_reason_to_trust_the_position(
    tmp_path, capsys, config, tool
):
    port = "fake://?speed=0&power_up=homing_late"
    if tool == "calibrate":
        assert _calibrate(config, "synthetic", port=port) == 2
    else:
        assert _raster(port, config, "--out", str(tmp_path / "raster")) == 2
    assert "no reason to trust GRBL's position" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("port", "extra"),
    [
        ("fake://?speed=0&alarm_at=4", ("--home",)),  # ALARM:1 right after homing
        ("fake://?speed=0&alarm_at=5", ("--home",)),  # issue 25's: not "no status report"
        ("fake://?speed=0&homed=1&alarm_at=4", ()),  # ALARM:1 as the reference frame is taken
        ("fake://?speed=0&set=20:0&set=130:100", ("--home", "--beyond-travel")),  # ALARM:9
    ],
)
def test_every_stop_that_loses_the_position_says_to_home(tmp_path, capsys, config, port, extra):
    assert _rig(port, tmp_path / "run", config, *extra) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    # Each stops before the first press: nothing to continue, the command that starts it homes.
    assert re.search(r"ALARM:[19]", error) and "nothing ran; home it and start with" in error
    again = shlex.split(error.split("start with: ", 1)[1])
    assert "--home" in again and not (tmp_path / "run" / "origin.json").exists()


def test_a_status_reply_read_late_by_a_loaded_host_does_not_stop_the_run(tmp_path, capsys, config):
    run = tmp_path / "run"
    port = "fake://?speed=0&homed=1&status_delay_at=4&status_delay_s=1.3"  # in the first press
    assert _rig(port, run, config) == 0, capsys.readouterr().err
    assert f"rig: {TOTAL} presses -> {run}" in capsys.readouterr().out


def test_rig_check_says_idle_proves_no_homing(capsys):
    assert main(["rig", "check", "--port", "fake://?speed=0&power_up=homing_late"]) == 0
    out = capsys.readouterr().out
    assert "state     Idle  (Idle says nothing of homing: palpate rig homes with --home)" in out


def test_rig_check_names_grblhal_settings_beyond_grbl(capsys):
    port = "fake://?speed=0&homed=1&firmware=grblhal&set=14:0&set=44:4&set=142:0.5&set=999:1"
    assert main(["rig", "check", "--port", port]) == 0
    out = capsys.readouterr().out
    assert re.search(r"\$14=0\s+invert control pins, mask", out)
    assert re.search(r"\$44=4\s+homing cycle 1 axes, mask", out)
    assert re.search(r"\$142=0.5\s+Z-axis motor current", out)
    assert re.search(r"\$999=1\s+grblHAL setting not in palpate's table", out)  # never blank


@pytest.mark.parametrize(
    "port, camera, message",
    [
        ("/dev/ttyUSB9-none", "synthetic", "cannot open /dev/ttyUSB9-none: No such file"),
        ("fake://?speeds=0", "synthetic", "cannot open fake://?speeds=0: bad fake:// option: "),
        ("fake://?speed=0&homed=1", "7", "cannot open camera 7"),
    ],
)
def test_a_port_or_camera_that_does_not_open_leaves_no_run(tmp_path, capsys, port, camera, message):
    run = tmp_path / "run"
    argv = ["rig", "--port", port, "--camera", camera, "--plate", "c01", "--home"]
    assert main([*argv, "--budget", "2,0,0", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"palpate: error: {message}") and err.count("\n") == 1
    assert "camera" in message or err.count(port) == 1  # once, not again in pyserial's text
    assert "continue with" not in err and not (run / "origin.json").exists()


def test_a_start_refused_before_the_first_press_repeats_every_option_typed(
    tmp_path, capsys, config
):
    run = tmp_path / "F"
    typed = ["--budget", "8,8,8", "--no-images", "--snapshot-every", "3", "--seed", "2"]
    port = "fake://?speed=0&alarm_at=4"  # ALARM:1 right after homing: nothing ran
    argv = ["rig", "--port", port, "--camera", "synthetic", "--config", str(config)]
    assert main([*argv, "--plate", "c01", "--home", "--out", str(run), *typed]) == 2
    error = capsys.readouterr().err.strip()
    command = shlex.split(error.split("start with: ", 1)[1])
    assert command[:2] == ["palpate", "rig"] and command.count("--home") == 1
    assert command[command.index("--port") + 1] == "fake://?speed=0"  # the fault left out
    assert command[-len(typed) :] == typed  # every option typed, as typed


@pytest.mark.parametrize(
    "fault",
    [
        "disconnect_at=22",  # the link drops in the fourth press
        "alarm_at=30",  # ALARM:1: the position is lost
        "alarm_at=24&alarm_code=4",  # ALARM:4 after its line's ok: the next line's error:9
        "alarm_at=30&alarm_code=2",  # a soft-limit stop
    ],
)
def test_the_printed_command_carries_the_record_and_runs_the_same_experiment(
    tmp_path, capsys, config, fault
):
    typed = ["--seed", "2", "--no-images", "--snapshot-every", "2", "--theta", "25,10"]
    whole = tmp_path / "whole"
    assert _rig("fake://?speed=0&homed=1", whole, config, *typed) == 0, capsys.readouterr().err
    run = tmp_path / "run"
    assert _rig(f"fake://?speed=0&homed=1&{fault}", run, config, *typed) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "GRBL error:9" not in error  # ALARM:4 is named as itself
    command = shlex.split(error.split("continue with: ", 1)[1])
    assert command[:4] == ["palpate", "rig", "--resume", str(run)] and command[-1] == "--home"
    for option in ("--seed", "--snapshot-every", "--theta", "--budget"):
        assert option in command, option
    assert "--no-images" in command and command[command.index("--config") + 1] == str(config)
    origin = json.loads((run / "origin.json").read_text())
    assert origin["options"]["snapshot_every"] == 2 and origin["seed"] == 2
    assert main([*command[1:], "--snapshot-every", "3"]) == 2  # given again, it must agree
    assert "was recorded with --snapshot-every 2" in capsys.readouterr().err
    assert main(command[1:]) == 0, capsys.readouterr().err
    assert f"rig: {TOTAL} presses -> {run}" in capsys.readouterr().out
    assert _press_points(run) == _press_points(whole)
    assert RunDirectory.open(run).stores_images() is False
    assert sorted(p.name for p in (run / "watch").glob("*.png")) == sorted(
        p.name for p in (whole / "watch").glob("*.png")
    )


def test_a_bare_resume_takes_the_connection_and_options_from_the_record(tmp_path, capsys, config):
    run = tmp_path / "run"
    assert _rig("fake://?speed=0&homed=1&disconnect_at=22", run, config, "--seed", "3") == 2
    capsys.readouterr()
    assert main(["rig", "--resume", str(run), "--home"]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert f"rig: {TOTAL} presses -> {run}" in out and "on fake://?speed=0&homed=1" in out
    other = tmp_path / "other.toml"
    other.write_text(config.read_text())
    assert main(["rig", "--resume", str(run), "--home", "--config", str(other)]) == 2
    assert f"was recorded with --config {config}" in capsys.readouterr().err
