"""Run directories (runs.journal): layout, synced records, damaged files, resume checks.

Also tests `explore.runs.compatibility` (no test file of its own).
"""

import json
import zipfile

import numpy as np
import pytest

from palpate.explore import ConfigurationError, DataError, Touch, TruncatedRecordError
from palpate.explore.method.perception import perceive
from palpate.explore.runs.journal import RunDirectory, check_compatible, load_npz


def _touch(x=10.0, y=20.0, bump=3.0):
    reference = np.full((32, 32), 20.0, dtype=np.float32)
    depth = reference.copy()
    depth[10:20, 10:20] -= bump
    return Touch(x, y, depth, reference, 0.5, np.ones((32, 32), bool), 12.0, 0.0, {"k": 1})


def test_touch_round_trip_with_and_without_images(tmp_path):
    run = RunDirectory.create(tmp_path / "run", {"seed": 1})
    touch = _touch()
    perception = perceive(touch)
    run.write_touch(0, touch, perception, save_images=True)
    run.write_touch(1, _touch(x=30.0), perceive(_touch(x=30.0)), save_images=False)
    reopened = RunDirectory.open(tmp_path / "run")
    first = reopened.read_touch(0)
    assert (first.x, first.y) == (10.0, 20.0) and first.meta == {"k": 1}
    np.testing.assert_array_equal(first.depth, touch.depth)
    np.testing.assert_array_equal(first.reference, touch.reference)
    np.testing.assert_array_equal(first.observations.labels, [1])
    np.testing.assert_array_equal(first.cloud, perception.cloud)
    rebuilt = first.to_touch()
    np.testing.assert_array_equal(rebuilt.valid, touch.valid)
    second = reopened.read_touch(1)
    assert second.depth is None
    np.testing.assert_array_equal(second.cloud, perceive(_touch(x=30.0)).cloud)
    with pytest.raises(DataError, match="without images"):
        second.to_touch()
    # bzip2 where the depth planes are (packed already, so stored), deflate's fastest level where
    # the cloud is all there is.
    for index, method in ((0, zipfile.ZIP_BZIP2), (1, zipfile.ZIP_DEFLATED)):
        with zipfile.ZipFile(run.touch_path(index)) as archive:
            methods = {info.filename: info.compress_type for info in archive.infolist()}
        planes = methods.pop("depth_planes.npy", None)
        assert set(methods.values()) == {method}
        assert planes == (zipfile.ZIP_STORED if index == 0 else None)


def test_create_refuses_a_directory_that_holds_a_run(tmp_path):
    RunDirectory.create(tmp_path, {"seed": 1})
    with pytest.raises(ConfigurationError, match="already holds a run"):
        RunDirectory.create(tmp_path, {"seed": 1})


def test_open_rejects_non_runs_and_bad_json(tmp_path):
    with pytest.raises(DataError, match=r"no run\.json"):
        RunDirectory.open(tmp_path)
    (tmp_path / "run.json").write_text('{"format": "palpate-run",\n "version": ')
    with pytest.raises(DataError, match=r"run.json:2:\d+: not valid JSON"):
        RunDirectory.open(tmp_path)
    (tmp_path / "run.json").write_text('{"format": "other"}')
    with pytest.raises(DataError, match="not a palpate run"):
        RunDirectory.open(tmp_path)


def test_steps_are_appended_and_a_cut_last_line_is_reported(tmp_path):
    run = RunDirectory.create(tmp_path, {"seed": 1})
    for i in range(3):
        run.append_step({"index": i})
    data = run.steps_path.read_bytes()
    run.steps_path.write_bytes(data[:-4])  # power cut in the middle of the third line
    log = run.read_steps()
    assert [r["index"] for r in log.records] == [0, 1]
    assert log.damaged_line == 3 and "cut short" in log.reason


def test_an_unreadable_line_keeps_everything_before_it(tmp_path):
    run = RunDirectory.create(tmp_path, {"seed": 1})
    run.steps_path.write_bytes(b'{"index": 0}\n{"index": \x00\n{"index": 2}\n')
    log = run.read_steps()
    assert [r["index"] for r in log.records] == [0] and log.damaged_line == 2


def test_rewrite_steps_keeps_the_old_file(tmp_path):
    run = RunDirectory.create(tmp_path, {"seed": 1})
    run.append_step({"index": 0})
    run.append_step({"index": 1})
    run.rewrite_steps([{"index": 0}])
    backups = list(tmp_path.glob("steps.jsonl.*"))
    assert len(backups) == 1 and backups[0].read_text().count("\n") == 2
    assert run.read_steps().records == [{"index": 0}]


def test_damaged_touch_files_are_detected_and_counted_out(tmp_path):
    run = RunDirectory.create(tmp_path, {"seed": 1})
    for i in range(3):
        run.write_touch(i, _touch(x=10.0 + i), perceive(_touch()), save_images=False)
    path = run.touch_path(2)
    path.write_bytes(path.read_bytes()[:50])
    with pytest.raises(TruncatedRecordError, match="damaged or truncated"):
        run.read_touch(2)
    assert run.readable_touches() == 2


def test_npz_files_with_pickles_are_refused(tmp_path):
    path = tmp_path / "evil.npz"
    np.savez(path, payload=np.array([{"a": 1}], dtype=object))
    with pytest.raises(DataError):
        load_npz(path)
    assert zipfile.is_zipfile(path)


def test_check_compatible_names_the_differing_key():
    check_compatible({"a": {"b": [1, 2.0]}}, {"a": {"b": (1, 2)}}, "run")
    with pytest.raises(ConfigurationError, match=r"run\.a\.b = 1 \(now 2\)"):
        check_compatible({"a": {"b": 1}}, {"a": {"b": 2}}, "run")


def test_check_compatible_names_every_difference_in_one_short_line():
    plate = "\n".join(["." * 34] * 10) + "\n"
    edited = plate[:40] + "o" + plate[41:]  # line 2, column 6
    stored = {"seed": 1, "rig": {"configuration": plate}, "budget": {"mapping": 4}}
    current = {"seed": 2, "rig": {"configuration": edited}, "budget": {"mapping": 5}}
    with pytest.raises(ConfigurationError) as error:
        check_compatible(stored, current, "run")
    message = str(error.value)
    assert "run.seed = 1 (now 2)" in message and "run.budget.mapping = 4 (now 5)" in message
    assert "run.rig.configuration = another text (now differing from line 2, column 6)" in message
    assert "\n" not in message and len(message) < 300


def test_run_json_is_plain_json(tmp_path):
    RunDirectory.create(tmp_path, {"seed": np.int64(3), "theta": np.array([1.0, 2.0])})
    config = json.loads((tmp_path / "run.json").read_text())
    assert config["seed"] == 3 and config["theta"] == [1.0, 2.0]
    assert config["format"] == "palpate-run"


def test_run_json_that_is_not_utf8_is_a_data_error_at_its_line(tmp_path):
    RunDirectory.create(tmp_path, {"seed": 1})
    text = (tmp_path / "run.json").read_bytes()
    (tmp_path / "run.json").write_bytes(text.replace(b'"seed": 1', b'"seed": "\xff"'))
    with pytest.raises(DataError, match=r"run\.json:\d+: not UTF-8 text"):
        RunDirectory.open(tmp_path)
