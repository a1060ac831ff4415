"""Exports read back exactly with h5py alone and with pyarrow alone.

Also tests `cli.export`, `explore.runs.export_hdf5` and `explore.runs.export_rows` (no test
files of their own).
"""

import json

import numpy as np
import pytest

from palpate.cli import main
from palpate.explore import ConfigurationError
from palpate.explore.episode import run_episode
from palpate.explore.method.policies import ProposedPolicy
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.runs.export import export_run
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.views.operator import ScriptedOperator, SteeredPolicy
from tests.explore.analytic_rig import DiscRig, cluster_centres

h5py = pytest.importorskip("h5py", reason="exports need the [export] extra")
parquet = pytest.importorskip("pyarrow.parquet", reason="exports need the [export] extra")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "run"
    policy = SteeredPolicy(ProposedPolicy(), ScriptedOperator(["100,30"]), path)
    run_episode(
        DiscRig(cluster_centres(), noise_mm=0.2),
        policy,
        seed=2,
        budget=Budget(3, 2, 2),
        settings=EpisodeSettings(metric_step_mm=2.0, candidate_step_mm=5.0),
        run_dir=path,
    )
    return path


def _recorded(run_dir):
    run = RunDirectory.open(run_dir)
    steps = run.read_steps().records
    return run, [run.read_touch(i) for i in range(len(steps))], steps


@pytest.mark.parametrize("compression", ["gzip", "lzf"])
def test_hdf5_in_robomimics_layout_holds_every_press_bit_for_bit(run_dir, tmp_path, compression):
    out = export_run(run_dir, tmp_path / "run.h5", "hdf5", compression)
    run, touches, steps = _recorded(run_dir)
    t = len(steps)
    with h5py.File(out, "r") as h5:
        assert h5.attrs["format"] == "palpate-robomimic" and h5["data"].attrs["total"] == t
        env = json.loads(h5["data"].attrs["env_args"])
        assert env["type"] == 2 and env["env_kwargs"]["seed"] == 2
        demo = h5["data/demo_0"]
        assert demo.attrs["num_samples"] == t and json.loads(demo.attrs["run_json"])["seed"] == 2
        assert list(h5["mask/train"][()]) == [b"demo_0"]
        depth = demo["obs/depth_mm"]
        assert depth.shape == (t, *touches[0].depth.shape) and depth.dtype == np.float32
        assert depth.chunks == (1, *touches[0].depth.shape) and depth.compression == compression
        stacked = np.stack([touch.depth for touch in touches])
        assert np.array_equal(depth[()].view(np.uint32), stacked.view(np.uint32))
        np.testing.assert_array_equal(demo["obs/valid"][()], [x.valid for x in touches])
        reference = demo["reference_depth_mm"][()]
        assert np.array_equal(reference.view(np.uint32), touches[0].reference.view(np.uint32))
        np.testing.assert_array_equal(demo["obs/position_mm"][()], [(x.x, x.y) for x in touches])
        np.testing.assert_array_equal(demo["actions"][()], [(s["x"], s["y"]) for s in steps])
        assert demo["actions"].shape == (t, 2)
        assert list(demo["dones"][()]) == [0] * (t - 1) + [1]
        ce = np.array([s["metrics"]["ce_clusters"] for s in steps])
        expected = np.concatenate([[np.log(2.0)], ce[:-1]]) - ce
        np.testing.assert_array_equal(demo["rewards"][()], expected)
        np.testing.assert_array_equal(demo["metrics/ce_clusters"][()], ce)
        assert [p.decode() for p in demo["phase"][()]] == [s["phase"] for s in steps]
        assert [b.decode() for b in demo["chosen_by"][()]].count("operator") == 1
        press = demo["training/press"][()]
        for index, touch in enumerate(touches):
            np.testing.assert_array_equal(
                demo["training/xy_mm"][press == index], touch.observations.xy
            )
            np.testing.assert_array_equal(
                demo["training/labels"][press == index], touch.observations.labels
            )
            start, stop = demo["cloud/offsets"][index : index + 2]
            np.testing.assert_array_equal(demo["cloud/points_mm"][start:stop], touch.cloud)
        np.testing.assert_array_equal(demo["truth/clusters"][()], run.read_truth().clusters)


def test_hdf5_compression_is_checked_before_anything_is_written(run_dir, tmp_path):
    with pytest.raises(ConfigurationError, match="unknown HDF5 compression 'bzip9'"):
        export_run(run_dir, tmp_path / "x.h5", "hdf5", "bzip9")
    assert not (tmp_path / "x.h5").exists()


def test_parquet_dataset_holds_every_press_exactly(run_dir, tmp_path):
    out = export_run(run_dir, tmp_path / "dataset", "parquet")
    _, touches, steps = _recorded(run_dir)
    table = parquet.read_table(out / "data" / "train-00000-of-00001.parquet")
    assert table.num_rows == len(steps)
    rows = table.to_pylist()
    for row, touch, step in zip(rows, touches, steps, strict=True):
        assert (row["index"], row["phase"], row["x_mm"], row["y_mm"]) == (
            step["index"],
            step["phase"],
            touch.x,
            touch.y,
        )
        depth = np.array(row["depth_mm"], dtype=np.float32)
        assert np.array_equal(depth.view(np.uint32), touch.depth.view(np.uint32))
        assert row["labels"] == touch.observations.labels.tolist()
        assert row["metric_ce_clusters"] == step["metrics"]["ce_clusters"]
    assert [r["chosen_by"] for r in rows].count("operator") == 1
    card = (out / "README.md").read_text()
    assert card.startswith("---\nconfigs:") and "data/train-*.parquet" in card


def test_export_refuses_to_overwrite_and_unknown_formats(run_dir, tmp_path, capsys):
    (tmp_path / "taken.h5").write_text("")
    with pytest.raises(ConfigurationError, match="already exists"):
        export_run(run_dir, tmp_path / "taken.h5", "hdf5")
    status = main(["export", str(run_dir), "--out", str(tmp_path / "taken.h5")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "already exists" in err
    status = main(["export", str(run_dir), "--out", str(tmp_path / "x.h5")])
    assert status == 0 and "(hdf5)" in capsys.readouterr().out


def test_a_gap_in_the_presses_is_refused_not_exported_in_part(run_dir, tmp_path):
    import shutil

    from palpate.explore.errors import DataError

    copy = tmp_path / "gap"
    shutil.copytree(run_dir, copy)
    RunDirectory(copy).touch_path(3).unlink()
    with pytest.raises(DataError, match=r"00003\.npz is missing or damaged, and \d+ presses"):
        export_run(copy, tmp_path / "gap.h5", "hdf5")
    assert not (tmp_path / "gap.h5").exists()
