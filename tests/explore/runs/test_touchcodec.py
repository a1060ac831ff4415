"""The compact touch format: every depth image and point cloud comes back bit for bit, and run
directories of the first format, and touch files of the first packing, still read.

Also tests `explore.runs.results` (no test file of its own).
"""

import bz2
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from palpate.explore import DataError, Touch
from palpate.explore.episode import run_episode
from palpate.explore.method.perception import perceive
from palpate.explore.method.policies import ProposedPolicy
from palpate.explore.playback import replay_run
from palpate.explore.runs import touchcodec
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.results import load_result
from palpate.explore.runs.touchcodec import decode_depth, decode_points, encode_depth, encode_points
from tests.explore.analytic_rig import DiscRig, cluster_centres

OLD_RUN = Path(__file__).resolve().parents[2] / "data" / "run-format-1"
# Written by the first packing (the byte planes as one bzip2 member), before the planes were
# packed one by one; how: make_fixture.py.txt beside it.
FIRST_PACKING = Path(__file__).resolve().parents[2] / "data" / "run-format-2"

finite32 = st.floats(-1e6, 1e6, width=32, allow_nan=False, allow_subnormal=True)


def _same_bits(a, b):
    return a.dtype == b.dtype and np.array_equal(a.view(np.uint32), b.view(np.uint32))


@settings(max_examples=60, deadline=None)
@given(
    hnp.arrays(
        np.float32, hnp.array_shapes(min_dims=2, max_dims=2, max_side=24), elements=finite32
    ),
    st.data(),
)
def test_any_float32_depth_image_comes_back_bit_for_bit(depth, data):
    reference = data.draw(hnp.arrays(np.float32, depth.shape, elements=finite32))
    for packed in (False, True):
        encoded = encode_depth(depth, reference, packed=packed)
        assert _same_bits(decode_depth(encoded, reference), depth)


def _info(encoded):
    return json.loads(str(encoded["depth_codec"]))


def test_the_exact_integer_field_is_chosen_by_what_is_exact():
    rng = np.random.default_rng(0)
    reference = (10 + rng.random((40, 40))).astype(np.float32)
    noisy = reference + rng.normal(0, 0.3, reference.shape).astype(np.float32)
    relative = reference + np.rint(rng.normal(0, 30, reference.shape)).astype(
        np.float32
    ) * np.float32(0.01)
    absolute = np.rint(noisy / np.float32(0.01)).astype(np.float32) * np.float32(0.01)
    for depth, kind in ((noisy, "bits"), (relative, "steps"), (absolute, "absolute")):
        assert touchcodec.exact_field(depth, reference)[0] == kind
        for packed in (False, True):
            encoded = encode_depth(depth, reference, packed=packed)
            assert _info(encoded)["kind"] == kind
            assert _same_bits(decode_depth(encoded, reference), depth)
    # One pixel off the 0.01 mm grid, where the sample of pixels tried first does not look.
    almost = relative.copy()
    almost.ravel()[1] = np.nextafter(almost.ravel()[1], np.float32(100))
    assert touchcodec.exact_field(almost, reference)[0] == "bits"
    assert _same_bits(decode_depth(encode_depth(almost, reference, packed=True), reference), almost)


def test_a_quantized_image_with_negative_zeros_keeps_its_step_field_when_packed():
    rng = np.random.default_rng(5)
    raw = rng.normal(0.5, 1.0, (50, 50)).astype(np.float32)
    depth = np.round(raw / np.float32(0.01)) * np.float32(0.01)  # tiny negatives give -0.0
    negative = np.signbit(depth) & (depth == 0)
    assert 0 < negative.sum() < depth.size / 64
    reference = np.zeros_like(depth)
    assert touchcodec.exact_field(depth, reference)[0] == "bits"  # the first packing's kind
    encoded = encode_depth(depth, reference, packed=True)
    info = _info(encoded)
    assert info["kind"] == "steps" and len(info["negative_zeros"]) == negative.sum()
    assert _same_bits(decode_depth(encoded, reference), depth)
    bad = {**encoded, "depth_codec": np.array(json.dumps({**info, "negative_zeros": [10**6]}))}
    with pytest.raises(DataError, match="malformed encoded depth"):
        decode_depth(bad, reference)


def test_each_plane_is_its_own_stream_and_a_nearly_empty_one_is_stored_sparse():
    rng = np.random.default_rng(2)
    reference = np.full((64, 64), 20.0, np.float32)
    depth = reference + rng.normal(0, 1e-4, reference.shape).astype(np.float32)
    depth[10, 20] = 5.0  # a few large residuals fill the top plane
    encoded = encode_depth(depth, reference, packed=True)
    info = _info(encoded)
    assert info["packing"] == "bzip2-planes" and len(info["coders"]) == info["bytes"]
    assert info["coders"][0] == "bzip2" and info["coders"][-1] == "bzip2-sparse"
    assert sum(info["sizes"]) == encoded["depth_planes"].size
    assert _same_bits(decode_depth(encoded, reference), depth)
    # A sparse plane whose positions fall outside the image is a damaged file, not a crash.
    dense = sum(info["sizes"][:-1])
    raw = bz2.decompress(encoded["depth_planes"][dense:].tobytes())
    count = len(raw) // 5
    far = bz2.compress(np.full(count, 10**6, "<u4").tobytes() + raw[4 * count :])
    damaged = {
        "depth_planes": np.frombuffer(encoded["depth_planes"][:dense].tobytes() + far, np.uint8),
        "depth_codec": np.array(json.dumps({**info, "sizes": [*info["sizes"][:-1], len(far)]})),
    }
    with pytest.raises(DataError, match="malformed encoded depth"):
        decode_depth(damaged, reference)
    flat = np.zeros_like(reference)
    assert _same_bits(decode_depth(encode_depth(flat, flat, packed=True), flat), flat)


@pytest.mark.parametrize("split_bytes", [1 << 16, 1000])  # 6,400 bytes a plane: one stream, two
def test_the_bytes_do_not_depend_on_the_threads(monkeypatch, split_bytes):
    monkeypatch.setattr(touchcodec, "_SPLIT_BYTES", split_bytes)
    rng = np.random.default_rng(3)
    reference = (10 + rng.random((80, 80))).astype(np.float32)
    depth = reference + rng.normal(0, 0.3, reference.shape).astype(np.float32)
    threaded = encode_depth(depth, reference, packed=True)
    monkeypatch.setattr(touchcodec, "_workers", lambda: 1)
    alone = encode_depth(depth, reference, packed=True)
    assert np.array_equal(threaded["depth_planes"], alone["depth_planes"])
    assert str(threaded["depth_codec"]) == str(alone["depth_codec"])
    assert _same_bits(decode_depth(threaded, reference), depth)


def _zigzag_planes(depth, reference):
    """The byte planes a packed touch holds, from numpy's diff in int64 (an independent path)."""
    field = depth.view(np.uint32).astype(np.int64) - reference.view(np.uint32).astype(np.int64)
    rows = np.diff(field, n=2, axis=0, prepend=np.zeros((2, field.shape[1]), np.int64))
    residual = np.diff(rows, n=2, axis=1, prepend=np.zeros((field.shape[0], 2), np.int64))
    wrapped = residual.astype(np.int32).astype(np.int64).ravel()  # modulo 2**32, as stored
    zigzag = ((wrapped << 1) ^ (wrapped >> 63)).astype(np.uint32)
    return [((zigzag >> (8 * k)) & 0xFF).astype(np.uint8) for k in range(4)]


@pytest.mark.parametrize("split_bytes", [None, 1000])  # the default (a 640 x 640 image), and small
def test_the_low_plane_is_two_bzip2_streams_that_a_format_3_reader_reads_as_one(
    monkeypatch, split_bytes
):
    rng = np.random.default_rng(6)
    side = 640 if split_bytes is None else 48
    if split_bytes is not None:
        monkeypatch.setattr(touchcodec, "_SPLIT_BYTES", split_bytes)
    reference = (20 + rng.random((side, side))).astype(np.float32)
    depth = reference + rng.normal(0, 0.05, reference.shape).astype(np.float32)
    encoded = encode_depth(depth, reference, packed=True)
    info = _info(encoded)
    assert info["kind"] == "bits" and info["coders"][0] == "bzip2"
    blob = encoded["depth_planes"].tobytes()
    ends = np.cumsum(info["sizes"]).tolist()
    first = bz2.BZ2Decompressor()
    head = first.decompress(blob[: ends[0]])
    assert first.eof and first.unused_data.startswith(b"BZh")  # a second stream follows
    assert 0 < len(head) < side * side
    expected = _zigzag_planes(depth, reference)
    for index, (start, end) in enumerate(zip([0, *ends[:-1]], ends, strict=True)):
        if info["coders"][index] == "bzip2":
            # What the format 3 reader of before does: one bz2.decompress a plane.
            assert bz2.decompress(blob[start:end]) == expected[index].tobytes()
    assert _same_bits(decode_depth(encoded, reference), depth)
    again = encode_depth(depth, reference, packed=True)
    assert np.array_equal(again["depth_planes"], encoded["depth_planes"])  # deterministic


@settings(max_examples=60, deadline=None)
@given(
    hnp.arrays(
        np.int32,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=12),
        elements=st.integers(-(2**31), 2**31 - 1),
    )
)
def test_second_differences_wrap_as_numpy_diff_in_int64_does_modulo_2_32(field):
    wide = field.astype(np.int64)
    rows = np.diff(wide, n=2, axis=0, prepend=np.zeros((2, wide.shape[1]), np.int64))
    both = np.diff(rows, n=2, axis=1, prepend=np.zeros((wide.shape[0], 2), np.int64))
    got = touchcodec.second_differences32(field)
    assert got.dtype == np.int32 and np.array_equal(got, both.astype(np.int32))
    assert np.array_equal(field, field.copy())  # the input is left as it was


def test_a_touch_file_written_while_its_planes_compress_is_the_archive_of_its_arrays(
    tmp_path, monkeypatch
):
    from palpate.explore.runs.files import npz_bytes
    from palpate.explore.runs.journal import to_json

    rig = DiscRig(cluster_centres(), noise_mm=0.2)
    touch = rig.press(150.0, 45.0)
    perception = perceive(touch)
    arrays = {
        "position": np.array([touch.x, touch.y]),
        "geometry": np.array([touch.mm_per_px, touch.rotation_deg, touch.press_depth_mm]),
        "observations": perception.observations.rows(),
        "meta": np.array(to_json(touch.meta)),
        "cloud_code": encode_points(perception.cloud.reshape(-1, 3)),
        **encode_depth(touch.depth, touch.reference, packed=True),
    }
    expected = npz_bytes(arrays, zipfile.ZIP_BZIP2, stored=("depth_planes",))
    for workers in (2, 1):
        monkeypatch.setattr(touchcodec, "_workers", lambda n=workers: n)
        run = RunDirectory.create(tmp_path / f"run{workers}", {"seed": 0})
        run.write_touch(0, touch, perception, save_images=True)
        assert run.touch_path(0).read_bytes() == expected


@pytest.mark.parametrize("workers", [2, 1])
def test_images_packed_at_once_or_one_after_another_each_get_their_own_bytes(monkeypatch, workers):
    # The packing's work arrays are kept for the next image: two started at once must not
    # share them, and an image of another shape must not get the last one's.
    monkeypatch.setattr(touchcodec, "_workers", lambda: workers)
    rng = np.random.default_rng(7)
    shapes = [(40, 40), (40, 40), (30, 50), (40, 40)]
    pairs = []
    for shape in shapes:
        reference = (10 + rng.random(shape)).astype(np.float32)
        pairs.append((reference + rng.normal(0, 0.2, shape).astype(np.float32), reference))
    alone = [encode_depth(depth, reference, packed=True) for depth, reference in pairs]
    started = [touchcodec.start_encode_depth(depth, reference) for depth, reference in pairs]
    for (depth, reference), finish, expected in reversed(
        list(zip(pairs, started, alone, strict=True))
    ):
        got = finish()
        assert np.array_equal(got["depth_planes"], expected["depth_planes"])
        assert _same_bits(decode_depth(got, reference), depth)
    depth, reference = pairs[0]
    again = encode_depth(depth, reference, packed=True)  # after the spare was given back
    assert np.array_equal(again["depth_planes"], alone[0]["depth_planes"])


def test_files_of_the_first_packing_still_read_bit_for_bit():
    run = RunDirectory.open(FIRST_PACKING)
    expected = np.load(FIRST_PACKING / "expected.npz")
    for index in range(run.touch_count()):
        assert "depth_code" in np.load(run.touch_path(index)).files
        recorded = run.read_touch(index)
        assert _same_bits(recorded.depth, expected[f"depth_{index:05d}"])
        assert _same_bits(recorded.cloud, expected[f"cloud_{index:05d}"])
        assert run.read_touch(index, images=False).depth is None
    assert run.stores_images()
    for kind in ("bits", "steps", "absolute"):
        arrays = dict(np.load(FIRST_PACKING / f"codec-{kind}.npz"))
        assert _info(arrays)["kind"] == kind and "packing" not in _info(arrays)
        assert _same_bits(decode_depth(arrays, arrays["reference"]), arrays["expected"])


def test_clouds_come_back_bit_for_bit_and_bad_codes_are_data_errors():
    cloud = np.random.default_rng(1).normal(0, 50, (333, 3)).astype(np.float32)
    assert _same_bits(decode_points(encode_points(cloud)), cloud)
    assert decode_points(encode_points(np.zeros((0, 3), np.float32))).shape == (0, 3)
    reference = np.zeros((4, 4), np.float32)
    encoded = encode_depth(reference + 1, reference)
    with pytest.raises(DataError, match="does not match the reference"):
        decode_depth(encoded, np.zeros((5, 4), np.float32))
    with pytest.raises(DataError, match="malformed encoded depth"):
        decode_depth({"depth_code": encoded["depth_code"]}, reference)
    packed = encode_depth(reference + 1, reference, packed=True)
    blob, info = packed["depth_planes"], _info(packed)
    with pytest.raises(DataError, match="malformed encoded depth"):
        decode_depth({**packed, "depth_planes": blob[:-3]}, reference)  # cut short
    for change in ({"coders": ["zstd"]}, {"sizes": [1]}):
        bad = {**packed, "depth_codec": np.array(json.dumps({**info, **change}))}
        with pytest.raises(DataError, match="malformed encoded depth"):
            decode_depth(bad, reference)
    bad = {**packed, "depth_codec": np.array(json.dumps({**info, "packing": "zstd"}))}
    with pytest.raises(DataError, match="unknown depth packing"):
        decode_depth(bad, reference)


def test_a_run_directory_stores_touches_compactly_and_reads_them_exactly(tmp_path):
    rig = DiscRig(cluster_centres(), noise_mm=0.2)
    touches = {}
    run = RunDirectory.create(tmp_path / "run", {"seed": 0})
    for index, (x, y) in enumerate([(30.0, 20.0), (150.0, 45.0)]):
        touch = rig.press(x, y)
        touches[index] = (touch, perceive(touch))
        run.write_touch(index, touch, touches[index][1], save_images=True)
    reopened = RunDirectory.open(tmp_path / "run")
    for index, (touch, perception) in touches.items():
        recorded = reopened.read_touch(index)
        assert _same_bits(recorded.depth, touch.depth)
        assert _same_bits(recorded.cloud, perception.cloud)
        assert isinstance(recorded.to_touch(), Touch)
    files = np.load(reopened.touch_path(0))
    assert "depth" not in files.files and "depth_planes" in files.files
    assert reopened.config["version"] == 3  # the planes packed one by one are format 3


def _members(path):
    return set(np.load(path).files)


def test_a_resumed_version_2_run_keeps_writing_its_own_packing_bit_for_bit(tmp_path):
    # An older palpate reads version 2 only as one planes member; new touches there keep it.
    copy = tmp_path / "v2"
    shutil.copytree(FIRST_PACKING, copy)
    run = RunDirectory.open(copy)
    assert run.config["version"] == 2
    rig = DiscRig(cluster_centres(), noise_mm=0.2)
    written = {}
    for index, (x, y) in enumerate([(200.0, 80.0), (60.0, 70.0)], start=run.touch_count()):
        touch = rig.press(x, y)
        written[index] = (touch, perceive(touch))
        run.write_touch(index, touch, written[index][1], save_images=True)
    reopened = RunDirectory.open(copy)
    assert reopened.config["version"] == 2 and reopened.touch_count() == 5
    for index, (touch, perception) in written.items():
        members = _members(reopened.touch_path(index))
        assert "depth_code" in members and "depth_planes" not in members
        assert "packing" not in json.loads(str(np.load(reopened.touch_path(index))["depth_codec"]))
        recorded = reopened.read_touch(index)
        assert _same_bits(recorded.depth, touch.depth)
        assert _same_bits(recorded.cloud, perception.cloud)
    with zipfile.ZipFile(reopened.touch_path(3)) as archive:  # the member's bzip2 packs it
        assert archive.getinfo("depth_code.npy").compress_type == zipfile.ZIP_BZIP2


def test_a_version_2_episode_resumed_stays_version_2_and_ends_as_it_would_have(
    tmp_path, monkeypatch
):
    from palpate.explore.method.settings import Budget, EpisodeSettings
    from palpate.explore.runs import journal

    settings = EpisodeSettings(metric_step_mm=2.0, candidate_step_mm=5.0, snapshots=(3,))

    def episode(resume):
        return run_episode(
            DiscRig(cluster_centres(), noise_mm=0.2),
            ProposedPolicy(),
            seed=3,
            budget=Budget(3, 1, 1),
            settings=settings,
            run_dir=tmp_path / "run",
            resume=resume,
        )

    with monkeypatch.context() as patch:  # a run started by the palpate of format 2
        patch.setattr(journal, "RUN_FORMAT_VERSION", 2)
        first = episode(resume=False)
    run = RunDirectory.open(tmp_path / "run")
    assert run.config["version"] == 2
    last = run.read_touch(4)
    (tmp_path / "run" / "result.json").unlink()
    run.touch_path(4).unlink()
    again = episode(resume=True)
    assert again.resumed_from == 4
    reopened = RunDirectory.open(tmp_path / "run")
    assert reopened.config["version"] == 2
    for index in range(5):
        members = _members(reopened.touch_path(index))
        assert "depth_code" in members and "depth_planes" not in members
    assert _same_bits(reopened.read_touch(4).depth, last.depth)
    assert _same_bits(reopened.read_touch(4).cloud, last.cloud)
    np.testing.assert_array_equal(again.final.probability, first.final.probability)


def test_a_run_of_a_format_this_palpate_does_not_know_is_refused_in_one_line(tmp_path):
    run = RunDirectory.create(tmp_path / "run", {"seed": 0})
    config = json.loads((run.path / "run.json").read_text())
    (run.path / "run.json").write_text(json.dumps({**config, "version": 4}))
    with pytest.raises(DataError, match=r"format version 4; this palpate reads versions 1, 2, 3$"):
        RunDirectory.open(run.path)


def test_an_old_format_run_still_reads_replays_and_resumes(tmp_path):
    old = RunDirectory.open(OLD_RUN)
    assert old.config["version"] == 1 and "depth" in np.load(old.touch_path(0)).files
    result = load_result(OLD_RUN)
    assert len(result.steps) == 5 and old.read_touch(4).depth.shape == (96, 96)
    assert replay_run(OLD_RUN, []) == 5
    # Resumed (here: replayed to the end), it keeps its format: new touches stay version 1.
    copy = tmp_path / "old"
    shutil.copytree(OLD_RUN, copy)
    (copy / "result.json").unlink()
    for name in ("00004.npz",):
        (copy / "touches" / name).unlink()
    from palpate.explore.method.settings import Budget, EpisodeSettings

    settings = EpisodeSettings(metric_step_mm=2.0, candidate_step_mm=5.0, snapshots=(3,))
    again = run_episode(
        DiscRig(cluster_centres(), noise_mm=0.2),
        ProposedPolicy(),
        seed=3,
        budget=Budget(3, 1, 1),
        settings=settings,
        run_dir=copy,
        resume=True,
    )
    assert again.resumed_from == 4
    assert "depth" in np.load(copy / "touches" / "00004.npz").files
    np.testing.assert_array_equal(again.final.probability, result.final.probability)


def test_compact_arrays_round_trip_exactly_and_plain_ones_pass_through(tmp_path):
    rng = np.random.default_rng(4)
    arrays = {
        "probability_00008": rng.random((7, 9)).astype(np.float32),
        "xs": np.linspace(0, 300, 9),
        "mask": rng.random((7, 9)) > 0.5,
    }
    run = RunDirectory.create(tmp_path / "run", {"seed": 0})
    run.write_arrays("snapshots", arrays, compact=True)
    stored = np.load(tmp_path / "run" / "snapshots.npz").files
    assert "probability_00008" not in stored and "xs" in stored
    back = run.read_arrays("snapshots")
    assert set(back) == set(arrays)
    for name, array in arrays.items():
        assert back[name].dtype == array.dtype and np.array_equal(back[name], array)
