"""Exports read back exactly: robomimic-style HDF5 with h5py, the LeRobot dataset with pyarrow.

Also tests `cli.export`, `explore.runs.export_hdf5`, `explore.runs.export_depth`,
`explore.runs.export_lerobot` and `explore.runs.export_rows` (no test files of their own).
"""

import dataclasses
import json

import numpy as np
import pytest

from palpate.cli import main
from palpate.explore import ConfigurationError, DataError
from palpate.explore.episode import run_episode
from palpate.explore.method.policies import ProposedPolicy
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.runs.export import export_run
from palpate.explore.runs.export_depth import decode_residual, encode_residual
from palpate.explore.runs.export_hdf5 import read_depth_mm, read_points_mm, read_reference_mm
from palpate.explore.runs.export_lerobot import TASK
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.views.operator import ScriptedOperator, SteeredPolicy
from tests.explore.analytic_rig import DiscRig, cluster_centres

h5py = pytest.importorskip("h5py", reason="exports need the [export] extra")
parquet = pytest.importorskip("pyarrow.parquet", reason="exports need the [export] extra")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "run"
    policy = SteeredPolicy(ProposedPolicy(), ScriptedOperator(["100,30"]), RunDirectory(path))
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
    out = export_run(run_dir, tmp_path / "run.h5", "hdf5", compression, depth="mm")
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


def _numpy_decode(code, kind, reference, step_mm):
    """The residual's recipe (the attribute ``decode``) in numpy alone, not palpate's code."""
    r = (code >> np.uint32(1)).astype(np.int32) ^ -(code & np.uint32(1)).astype(np.int32)
    f = np.cumsum(np.cumsum(r, axis=1, dtype=np.int32), axis=1, dtype=np.int32)
    f = np.cumsum(np.cumsum(f, axis=0, dtype=np.int32), axis=0, dtype=np.int32)
    if kind == "steps":
        return reference + f.astype(np.float32) * np.float32(step_mm)
    if kind == "absolute":
        return f.astype(np.float32) * np.float32(step_mm)
    assert kind == "bits"
    return (f.view(np.uint32) + reference.view(np.uint32)).view(np.float32)


def test_hdf5_residual_layout_rebuilds_depth_bit_for_bit_from_the_file_alone(run_dir, tmp_path):
    out = export_run(run_dir, tmp_path / "run.h5", "hdf5")  # the default layout
    _, touches, steps = _recorded(run_dir)
    stacked = np.stack([touch.depth for touch in touches])
    with h5py.File(out, "r") as h5:
        demo = h5["data/demo_0"]
        assert "depth_mm" not in demo["obs"] and "reference_depth_mm" not in demo
        code = demo["obs/depth_residual"]
        assert code.dtype == np.uint32 and code.shape == stacked.shape
        assert code.chunks == (1, *stacked.shape[1:]) and code.compression == "gzip"
        attrs = dict(code.attrs)
        assert "cumsum" in attrs["decode"] and attrs["reference"] == "reference_depth_residual"
        kinds = [k.decode() for k in demo["obs/depth_kind"][()]]
        assert attrs["bits_presses"] == kinds.count("bits") and len(kinds) == len(steps)
        ref_code = demo["reference_depth_residual"]
        reference = _numpy_decode(
            ref_code[()], ref_code.attrs["kind"], np.zeros(ref_code.shape, np.float32), 0.01
        )
        assert _same_bits(reference, touches[0].reference)
        for t, kind in enumerate(kinds):
            image = _numpy_decode(code[t], kind, reference, attrs["step_mm"])
            assert _same_bits(image, stacked[t]), (t, kind)
        assert _same_bits(read_depth_mm(demo), stacked)
        assert _same_bits(read_depth_mm(demo, 2), stacked[2])
        assert _same_bits(read_reference_mm(demo), touches[0].reference)
        points = demo["cloud/points_residual"]
        bits = (points[()] >> np.uint32(1)).astype(np.int32) ^ -(points[()] & np.uint32(1)).astype(
            np.int32
        )
        cloud = np.cumsum(np.cumsum(bits, axis=0, dtype=np.int32), axis=0, dtype=np.int32)
        offsets = demo["cloud/offsets"][()]
        for t, touch in enumerate(touches):
            expected = np.asarray(touch.cloud, np.float32).reshape(-1, 3)
            assert _same_bits(cloud.view(np.float32)[offsets[t] : offsets[t + 1]], expected)
        assert _same_bits(read_points_mm(demo), cloud.view(np.float32))
        np.testing.assert_array_equal(demo["obs/valid"][()], [x.valid for x in touches])


@pytest.mark.parametrize("kind", ["steps", "absolute", "bits"])
def test_each_kind_of_exact_field_round_trips_through_the_residual(kind):
    rng = np.random.default_rng(7)
    reference = (10.0 + rng.normal(0, 0.3, (24, 20))).astype(np.float32)
    steps = rng.integers(-400, 400, reference.shape)
    if kind == "steps":
        depth = reference + steps.astype(np.float32) * np.float32(0.01)
    elif kind == "absolute":
        depth = steps.astype(np.float32) * np.float32(0.01)
    else:  # noise in the low mantissa bits, a sign change, -0.0, NaN: no step field is exact
        depth = reference + rng.normal(0, 0.05, reference.shape).astype(np.float32)
        depth[0, :3] = [-1.5, np.float32(-0.0), np.nan]
    found, code, zeros = encode_residual(depth, reference)
    assert found == kind and code.dtype == np.uint32 and zeros.size == 0
    assert _same_bits(decode_residual(found, code, reference), depth)
    assert _same_bits(_numpy_decode(code, found, reference, 0.01), depth)


def test_an_unknown_depth_layout_is_refused_and_the_cli_offers_both(run_dir, tmp_path, capsys):
    with pytest.raises(ConfigurationError, match="unknown depth layout 'png'"):
        export_run(run_dir, tmp_path / "x.h5", "hdf5", depth="png")
    assert not (tmp_path / "x.h5").exists()
    status = main(["export", str(run_dir), "--out", str(tmp_path / "m.h5"), "--depth", "mm"])
    assert status == 0
    with h5py.File(tmp_path / "m.h5", "r") as h5:
        assert h5["data/demo_0/obs/depth_mm"].dtype == np.float32
        assert "depth_residual" not in h5["data/demo_0/obs"]
    with pytest.raises(SystemExit) as exit_:
        main(["export", str(run_dir), "--depth", "png", "--out", str(tmp_path / "y")])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "invalid choice: 'png'" in err and err.count("\n") == 1


def test_hdf5_compression_is_checked_before_anything_is_written(run_dir, tmp_path):
    with pytest.raises(ConfigurationError, match="unknown HDF5 compression 'bzip9'"):
        export_run(run_dir, tmp_path / "x.h5", "hdf5", "bzip9")
    assert not (tmp_path / "x.h5").exists()


@pytest.fixture(scope="module")
def lerobot_dir(run_dir, tmp_path_factory):
    return export_run(run_dir, tmp_path_factory.mktemp("lerobot") / "dataset", "lerobot")


def _same_bits(a, b):
    return np.array_equal(np.asarray(a).view(np.uint32), np.asarray(b).view(np.uint32))


def test_lerobot_layout_holds_every_press_in_fixed_size_columns(run_dir, lerobot_dir):
    _, touches, steps = _recorded(run_dir)
    t = len(steps)
    info = json.loads((lerobot_dir / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 1
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (1, t, 1)
    features = info["features"]
    assert features["observation.depth"] == {
        "dtype": "float32",
        "shape": list(touches[0].depth.shape),
        "names": ["height", "width"],
    }
    assert features["action"]["shape"] == [2] and features["index"]["dtype"] == "int64"
    data = lerobot_dir / info["data_path"].format(chunk_index=0, file_index=0)
    table = parquet.read_table(data)
    assert set(table.column_names) == set(features)
    depth_type = table.schema.field("observation.depth").type
    assert depth_type.list_size == touches[0].depth.shape[0]  # fixed-size, not nested lists
    assert depth_type.value_type.list_size == touches[0].depth.shape[1]
    columns = table.to_pydict()
    assert columns["frame_index"] == list(range(t)) == columns["index"]
    assert set(columns["episode_index"]) == {0} and set(columns["task_index"]) == {0}
    assert columns["timestamp"] == [float(i) for i in range(t)]
    assert columns["next.done"] == [False] * (t - 1) + [True]
    assert columns["action"] == [[s["x"], s["y"]] for s in steps]
    assert columns["phase"] == [s["phase"] for s in steps]
    depth = table.column("observation.depth").combine_chunks().flatten().flatten()
    stacked = np.stack([touch.depth for touch in touches])
    assert _same_bits(depth.to_numpy().reshape(stacked.shape), stacked)
    reference = np.load(lerobot_dir / "meta" / "palpate" / "reference_depth_mm.npy")
    assert _same_bits(reference, touches[0].reference)
    episodes = parquet.read_table(lerobot_dir / "meta/episodes/chunk-000/file-000.parquet")
    episode = episodes.to_pylist()[0]
    assert (episode["length"], episode["dataset_from_index"], episode["dataset_to_index"]) == (
        t,
        0,
        t,
    )
    assert episode["data/chunk_index"] == 0 and episode["tasks"] == [TASK]
    tasks = parquet.read_table(lerobot_dir / "meta" / "tasks.parquet").to_pylist()
    assert tasks == [{"task_index": 0, "task": TASK}]
    stats = json.loads((lerobot_dir / "meta" / "stats.json").read_text())
    xs = [s["x"] for s in steps]
    assert stats["action"]["min"][0] == min(xs) and stats["action"]["count"] == [t]
    assert stats["observation.depth"]["mean"][0] == pytest.approx(float(np.mean(stacked)), 1e-6)
    card = (lerobot_dir / "README.md").read_text()
    assert "- name: observation.depth\n    dtype:\n      array2_d:" in card


def test_datasets_loads_the_lerobot_export_with_the_cards_features(run_dir, lerobot_dir):
    datasets = pytest.importorskip("datasets", reason="the round trip needs `datasets`")
    _, touches, steps = _recorded(run_dir)
    loaded = datasets.load_dataset(str(lerobot_dir), split="train")  # the card's YAML
    assert isinstance(loaded.features["observation.depth"], datasets.Array2D)
    assert loaded.features["observation.depth"].shape == touches[0].depth.shape
    files = str(lerobot_dir / "data" / "*" / "*.parquet")
    by_parquet = datasets.load_dataset(
        "parquet", data_files=files, features=loaded.features, split="train"
    )
    stacked = np.stack([x.depth for x in touches])
    for frames in (loaded.with_format("numpy"), by_parquet.with_format("numpy")):
        assert _same_bits(frames["observation.depth"], stacked)
    # Without the card, the fixed-size lists still come back as (T, H, W) arrays.
    plain = datasets.load_dataset("parquet", data_files=files, split="train")
    assert _same_bits(plain.with_format("numpy")["observation.depth"], stacked)
    # Python values, not the numpy format (which hands float64 back as float32).
    scalars = loaded.select_columns(["action", "phase", "next.reward"]).to_dict()
    assert scalars["action"] == [[s["x"], s["y"]] for s in steps]
    assert scalars["phase"] == [s["phase"] for s in steps]


def test_lerobots_dataset_class_reads_the_export(run_dir, lerobot_dir):
    # Passes with lerobot 0.4.4 (Python 3.11, torch 2.14.1) and 0.6.1 (Python 3.12, torch 2.11),
    # both of dataset format v3.0.
    lerobot = pytest.importorskip(
        "lerobot.datasets.lerobot_dataset", reason="LeRobot (and PyTorch) not installed"
    )
    _, touches, steps = _recorded(run_dir)
    dataset = lerobot.LeRobotDataset("palpate/run", root=lerobot_dir)
    assert dataset.num_frames == len(steps) and dataset.num_episodes == 1
    assert lerobot.CODEBASE_VERSION == "v3.0"
    info = json.loads((lerobot_dir / "meta" / "info.json").read_text())

    def shapes(features):
        return {k: (v["dtype"], tuple(v["shape"])) for k, v in features.items()}

    assert shapes(dataset.features) == shapes(info["features"])
    assert dataset.features["observation.depth"]["shape"] == touches[0].depth.shape
    for index, (touch, step) in enumerate(zip(touches, steps, strict=True)):
        frame = dataset[index]
        assert _same_bits(frame["observation.depth"].numpy(), touch.depth)
        assert np.array_equal(frame["observation.valid"].numpy(), touch.valid)
        assert int(frame["frame_index"]) == index and int(frame["episode_index"]) == 0
        # LeRobot hands a policy float64 columns as float32 tensors.
        np.testing.assert_array_equal(frame["action"].numpy(), np.float32([step["x"], step["y"]]))
        assert frame["task"] == TASK and frame["phase"] == step["phase"]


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


def test_a_run_without_images_exports_its_presses_and_no_image_keys(tmp_path):
    run_dir = tmp_path / "run"
    settings = EpisodeSettings(metric_step_mm=4.0, candidate_step_mm=10.0, save_images=False)
    rig = DiscRig(cluster_centres(), noise_mm=0.2)
    run_episode(
        rig, ProposedPolicy(), seed=1, budget=Budget(2, 1, 0), settings=settings, run_dir=run_dir
    )
    with h5py.File(export_run(run_dir, tmp_path / "r.h5", "hdf5"), "r") as h5:
        demo = h5["data/demo_0"]
        assert set(demo["obs"]) == {"clusters", "position_mm", "press_depth_mm"}
        assert "reference_depth_mm" not in demo and demo.attrs["num_samples"] == 3
    folder = export_run(run_dir, tmp_path / "lr", "lerobot")
    features = json.loads((folder / "meta" / "info.json").read_text())["features"]
    assert "observation.depth" not in features and "observation.state" in features
    assert parquet.read_table(folder / "data/chunk-000/file-000.parquet").num_rows == 3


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


def test_presses_with_another_reference_still_decode_against_the_one_stored(run_dir, tmp_path):
    """The file holds one reference; a press recorded against another is coded against it."""
    import dataclasses

    from palpate.explore.runs.export_hdf5 import write_hdf5
    from palpate.explore.runs.export_rows import press_rows

    run = RunDirectory.open(run_dir)
    rows = press_rows(run)
    moved = dataclasses.replace(rows[1].touch, reference=rows[1].touch.reference + 0.37)
    rows[1] = dataclasses.replace(rows[1], touch=moved)
    write_hdf5(run, rows, tmp_path / "r.h5")
    with h5py.File(tmp_path / "r.h5", "r") as h5:
        demo = h5["data/demo_0"]
        assert _same_bits(read_depth_mm(demo), np.stack([row.touch.depth for row in rows]))
        assert _same_bits(read_reference_mm(demo), rows[0].touch.reference)


def _quantized(depth, negative_zeros):
    """``depth`` as a sensor reporting 0.01 mm steps gives it, with pixels of -0.0."""
    image = np.rint(np.asarray(depth, np.float32) / np.float32(0.01)).astype(np.float32)
    image = image * np.float32(0.01)
    image.ravel()[negative_zeros] = np.float32(-0.0)
    return image


@pytest.mark.parametrize("share", [1, 200])
def test_a_quantized_image_with_negative_zeros_keeps_its_step_field_and_its_bits(share):
    # A quantizing sensor rounds a small negative depth to -0.0, which a step field gives as
    # +0.0: a few are named, as a touch file names them (up to one in 64); all: the bits field.
    rng = np.random.default_rng(5)
    depth = rng.normal(0, 0.5, (128, 128))
    where = rng.choice(depth.size, depth.size // share, replace=False)
    image = _quantized(depth, where)
    kind, code, zeros = encode_residual(image, np.zeros_like(image))
    assert (kind == "bits") == (share == 1)
    if kind != "bits":
        negative = np.flatnonzero(np.signbit(image) & (image == 0))  # rint gives some too
        assert set(where) <= set(negative) and zeros.tolist() == negative.tolist()
    assert _same_bits(decode_residual(kind, code, np.zeros_like(image), zeros), image)
    with pytest.raises(DataError, match="negative zeros outside"):
        decode_residual("absolute", code, np.zeros_like(image), np.array([image.size]))


class _QuantizingRig(DiscRig):
    """A disc rig whose depth comes in 0.01 mm steps, with -0.0 in its corners (outside the
    valid disc: perception does not see them)."""

    def press(self, x, y):
        touch = super().press(x, y)
        side = touch.depth.shape[1]
        corners = np.array([0, side - 1, touch.depth.size - side, touch.depth.size - 1])
        return dataclasses.replace(touch, depth=_quantized(touch.depth, corners))


def test_hdf5_of_a_quantized_run_stores_its_negative_zeros_and_reads_back_bit_for_bit(tmp_path):
    path = tmp_path / "run"
    rig = _QuantizingRig(cluster_centres(), noise_mm=0.2)
    settings = EpisodeSettings(metric_step_mm=2.0, candidate_step_mm=5.0)
    budget = Budget(2, 1, 1)
    run_episode(rig, ProposedPolicy(), seed=1, budget=budget, settings=settings, run_dir=path)
    _, touches, _ = _recorded(path)
    assert all(np.signbit(t.depth[0, 0]) and t.depth[0, 0] == 0 for t in touches)
    out = export_run(path, tmp_path / "run.h5", "hdf5")
    with h5py.File(out, "r") as h5:
        demo = h5["data/demo_0"]
        kinds = {k.decode() for k in demo["obs/depth_kind"][()]}
        assert "bits" not in kinds
        assert len(demo["obs/depth_negative_zeros"]) > 0
        stacked = np.stack([t.depth for t in touches])
        assert _same_bits(read_depth_mm(demo), stacked)
        assert _same_bits(read_depth_mm(demo, -1), stacked[-1])
        assert demo["obs/valid"].is_virtual  # one mask, every press a view of it
        np.testing.assert_array_equal(demo["obs/valid"][()], [t.valid for t in touches])
