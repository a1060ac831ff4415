"""One reader for the JSON Lines files palpate appends to (runs.files.read_jsonl) and its policy;
the ``.npz`` archives built at once or member by member."""

import io
import zipfile

import numpy as np
import pytest

from palpate.explore import DataError
from palpate.explore.runs.files import NpzArchive, fsync_append, npz_bytes, read_jsonl


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


def test_a_missing_file_reads_as_empty(tmp_path):
    lines = read_jsonl(tmp_path / "none.jsonl")
    assert lines.records == [] and lines.damaged == [] and lines.first_damage is None


def test_appended_lines_read_back_with_their_numbers(tmp_path):
    path = tmp_path / "log.jsonl"
    for i in range(3):
        fsync_append(path, b'{"i": %d}\n' % i)
    lines = read_jsonl(path)
    assert lines.records == [(1, {"i": 0}), (2, {"i": 1}), (3, {"i": 2})]
    assert lines.values() == lines.before_damage() == [{"i": 0}, {"i": 1}, {"i": 2}]


def test_a_damaged_line_is_named_and_skipped_and_the_reader_chooses_what_follows(tmp_path):
    path = _write(tmp_path / "log.jsonl", b'{"i": 0}\n\n{"i": 1\n[1, 2]\n\xff\n{"i": 4}\n')
    lines = read_jsonl(path)
    assert [number for number, _ in lines.damaged] == [3, 4, 5]  # the blank line 2 is no record
    assert "unreadable line" in lines.first_damage[1]
    assert "not a JSON object" in lines.damaged[1][1]
    assert lines.before_damage() == [{"i": 0}]  # a log trusts nothing after a gap
    assert lines.values() == [{"i": 0}, {"i": 4}]  # a set loses the damaged lines only


def test_a_last_line_without_its_newline_is_torn_even_when_it_parses(tmp_path):
    path = _write(tmp_path / "log.jsonl", b'{"i": 0}\n{"i": 1}')
    lines = read_jsonl(path)
    assert lines.damaged == [(2, "last line cut short (no newline)")]
    assert lines.values() == [{"i": 0}]


def test_a_record_the_parser_refuses_is_damaged(tmp_path):
    def parse(value):
        if "key" not in value:
            raise DataError("no key")
        return value["key"]

    path = _write(tmp_path / "set.jsonl", b'{"key": "a"}\n{"other": 1}\n{"key": "b"}\n')
    lines = read_jsonl(path, parse)
    assert lines.values() == ["a", "b"]
    assert lines.damaged == [(2, "unreadable line (no key)")]


@pytest.mark.parametrize("name", ["steps", "decisions"])
def test_the_run_directory_logs_keep_what_precedes_the_first_damage(tmp_path, name):
    from palpate.explore.runs.journal import RunDirectory

    run = RunDirectory(tmp_path / "run")
    run.path.mkdir()
    file = "steps.jsonl" if name == "steps" else "operator.jsonl"
    _write(run.path / file, b'{"index": 0}\nnot json\n{"index": 2}\n')
    if name == "steps":
        log = run.read_steps()
        assert log.records == [{"index": 0}] and log.damaged_line == 2
    else:
        assert run.read_decisions() == [{"index": 0}]


def test_an_archive_built_member_by_member_is_npz_bytes_and_numpy_reads_it():
    arrays = {"a": np.arange(12.0).reshape(3, 4), "b": np.frombuffer(b"packed", np.uint8)}
    archive = NpzArchive(zipfile.ZIP_BZIP2)
    archive.add("a", arrays["a"])
    archive.add("b", arrays["b"], stored=True)
    data = archive.close()
    assert data == npz_bytes(arrays, zipfile.ZIP_BZIP2, stored=("b",))
    with zipfile.ZipFile(io.BytesIO(data)) as opened:
        assert opened.getinfo("a.npy").compress_type == zipfile.ZIP_BZIP2
        assert opened.getinfo("b.npy").compress_type == zipfile.ZIP_STORED
    loaded = np.load(io.BytesIO(data))
    assert all(np.array_equal(loaded[name], array) for name, array in arrays.items())
