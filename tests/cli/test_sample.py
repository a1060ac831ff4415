"""`palpate sample` and the sample data: every command it suggests works on the copy.

Also tests benchmarks/samples.py's output (the shipped ``assets/samples/``): regenerate it with
that script when the run format changes.
"""

import importlib.util
import shlex

import numpy as np
import pytest

from palpate.assets import asset_path
from palpate.cli import main
from palpate.cli.sample import copy_sample, next_commands
from palpate.explore.runs.export_hdf5 import read_depth_mm
from palpate.explore.runs.journal import RUN_FORMAT_VERSION, RunDirectory
from palpate.sim.plate import BeadConfiguration

REGENERATE = "the sample is stale: regenerate it with python benchmarks/samples.py"


def _has(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    out = tmp_path_factory.mktemp("sample")
    return copy_sample(out)


def test_the_shipped_run_is_a_current_finished_run_whose_records_are_its_own():
    run = RunDirectory.open(asset_path("samples", "run"))
    assert run.config["version"] == RUN_FORMAT_VERSION, REGENERATE
    assert run.is_complete()
    records = run.read_steps().records
    assert len(records) == run.touch_count() == 12
    assert all("touch_sha256" in r and r["run_id"] == run.config["run_id"] for r in records)
    assert run.consistent_steps(records) == (12, "")
    assert run.stores_images()
    assert {r["phase"] for r in records} == {"prior", "exploration", "mapping"}
    assert not list(run.path.glob(".palpate.lock")) and not (run.path / "watch").exists()


def test_the_shipped_data_stays_small():
    total = sum(p.stat().st_size for p in asset_path("samples").rglob("*") if p.is_file())
    assert total < 2_000_000


def test_sample_copies_and_prints_the_commands_then_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "my sample"
    assert main(["sample", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"sample: a 12-press run of c01 -> {out / 'run'}")
    for command in next_commands(out / "run", out / "plate.jpg"):
        assert f"  {command}\n" in printed
        assert shlex.split(command)[0] == "palpate"
    assert shlex.quote(str(out / "run")) in printed  # a path with a space stays one word
    shipped = asset_path("samples", "run", "steps.jsonl").read_bytes()
    assert (out / "run" / "steps.jsonl").read_bytes() == shipped
    assert main(["sample", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"palpate: error: {out / 'run'} already exists; choose another --out"]


def test_report_reads_the_sample(sample, capsys):
    run, _ = sample
    assert main(["report", str(run)]) == 0
    table = capsys.readouterr().out.splitlines()
    row = next(line for line in table if line.startswith("proposed "))
    assert row.split()[1] == "12"
    if _has("matplotlib"):  # the plot extra: the topography after the mapping presses
        assert list((run / "figures").glob("fig8_*.png"))


@pytest.mark.skipif(not _has("h5py"), reason="needs the [export] extra (h5py)")
def test_export_hdf5_holds_every_press_of_the_sample(sample, capsys):
    import h5py

    run, _ = sample
    assert main(["export", str(run), "--format", "hdf5", "--out", str(run.with_suffix(".h5"))]) == 0
    with h5py.File(run.with_suffix(".h5"), "r") as f:
        assert f["data/demo_0"].attrs["num_samples"] == 12
        assert f["data/demo_0/obs/depth_residual"].shape == (12, 640, 640)
        depth = read_depth_mm(f["data/demo_0"])
    touches = RunDirectory.open(run)
    expected = np.stack([touches.read_touch(i).depth for i in range(12)])
    assert np.array_equal(depth.view(np.uint32), expected.view(np.uint32))
    on_disk = sum(p.stat().st_size for p in run.rglob("*") if p.is_file())
    assert run.with_suffix(".h5").stat().st_size <= on_disk  # issue 23's target, lossless


@pytest.mark.skipif(not _has("rerun"), reason="needs the [viz] extra (rerun-sdk)")
def test_view_writes_the_sample_as_a_recording(sample, capsys):
    run, _ = sample
    rrd = run.with_suffix(".rrd")
    assert main(["view", str(run), "--to", str(rrd)]) == 0
    assert capsys.readouterr().out.strip() == f"view: run (12 presses) -> {rrd}"
    assert rrd.stat().st_size > 100_000  # depth images are in it, not just the curves


def test_replay_answers_a_new_episode_from_the_sample(sample, capsys):
    run, _ = sample
    out = run.with_name("replayed")
    argv = ["rig", "--replay", str(run), "--budget", "4,4,4", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "replay: answered from" in printed and f"rig: 12 presses -> {out}" in printed
    answered = RunDirectory.open(out).read_steps().records
    sources = [RunDirectory.open(out).read_touch(i).meta["replay"]["press"] for i in range(12)]
    assert len(answered) == 12 and set(sources) <= set(range(12))


def test_from_photo_reads_the_sample_photo_as_its_plate(sample, capsys):
    _, photo = sample
    plate = photo.with_suffix(".txt")
    assert main(["configs", "from-photo", str(photo), "--out", str(plate)]) == 0
    assert "plate located by tags 0 and 1: 340 holes" in capsys.readouterr().out
    c01 = BeadConfiguration.read(asset_path("configurations", "c01.txt"))
    assert BeadConfiguration.read(plate) == c01
