"""Exports read back exactly with h5py alone and with pyarrow alone.

Also tests `cli.export` (no test file of its own).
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


def test_hdf5_holds_every_press_exactly(run_dir, tmp_path):
    out = export_run(run_dir, tmp_path / "run.h5", "hdf5")
    run, touches, steps = _recorded(run_dir)
    with h5py.File(out, "r") as h5:
        assert h5.attrs["format"] == "palpate-export" and h5.attrs["presses"] == len(steps)
        assert json.loads(h5.attrs["run_json"])["seed"] == 2
        for touch, step in zip(touches, steps, strict=True):
            group = h5[f"presses/{step['index']:05d}"]
            assert (group.attrs["x_mm"], group.attrs["y_mm"]) == (touch.x, touch.y)
            assert group.attrs["phase"] == step["phase"]
            assert group["depth"].attrs["units"] == "mm"
            np.testing.assert_array_equal(group["depth"][()], touch.depth)
            np.testing.assert_array_equal(group["valid"][()], touch.valid)
            np.testing.assert_array_equal(group["labels"][()], touch.observations.labels)
            np.testing.assert_array_equal(group["observations"][()], touch.observations.xy)
            np.testing.assert_array_equal(group["cloud"][()], touch.cloud)
            assert dict(group["metrics"].attrs) | {"units": None} == step["metrics"] | {
                "units": None
            }
        assert [h5[f"presses/{i:05d}"].attrs["chosen_by"] for i in range(len(steps))][3] == (
            "operator"
        )
        np.testing.assert_array_equal(h5["truth/clusters"][()], run.read_truth().clusters)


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


def test_an_output_that_cannot_be_written_is_one_line_of_palpates(run_dir, tmp_path, capsys):
    """Not h5py's 'Unable to synchronously create file (... flags = 13, o_flags = 242)'."""
    (tmp_path / "a-file").write_text("")
    for out, says in [
        ("/proc/x.h5", "--out /proc/x.h5: cannot write there ("),
        (str(tmp_path / "a-file" / "x.h5"), f"{tmp_path / 'a-file'} is a file, not a directory"),
    ]:
        assert main(["export", str(run_dir), "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.startswith("palpate: error: ") and says in err and err.count("\n") == 1, err
        assert "Errno" not in err and "o_flags" not in err
