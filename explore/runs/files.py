"""Files that survive a crash and read without executing anything: synced writes, JSON, ``.npz``.

A failed write is a `StorageError` naming its file (a full disk's own message leaves it out).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
import zlib
from collections.abc import Callable, Collection, Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np

from palpate.explore.errors import DataError, StorageError, TruncatedRecordError

__all__ = [
    "JsonLines",
    "NpzArchive",
    "fsync_append",
    "fsync_write",
    "load_npz",
    "npz_bytes",
    "read_json_file",
    "read_jsonl",
    "storage",
    "to_json",
]

TMP = ".tmp"

T = TypeVar("T")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON-serializable")


def to_json(value: Any, indent: int | None = None) -> str:
    """Serialize ``value`` as strict JSON (no NaN), numpy scalars and arrays included."""
    return json.dumps(value, default=_json_default, allow_nan=False, indent=indent)


@contextmanager
def storage(path: Path) -> Iterator[None]:
    """Turn a failed write into a `StorageError` that names ``path`` (a full disk does not)."""
    try:
        yield
    except StorageError:
        raise
    except OSError as error:
        raise StorageError(f"{path}: cannot write ({error.strerror or error})") from error


def fsync_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: a synced temporary file renamed into place.

    Raises:
        StorageError: The write failed (the temporary file is removed, ``path`` is untouched).
    """
    tmp = path.with_name(path.name + TMP)
    try:
        with storage(path):
            with open(tmp, "wb") as out:
                out.write(data)
                out.flush()
                os.fsync(out.fileno())
            os.replace(tmp, path)
    finally:
        with suppress(OSError):
            tmp.unlink(missing_ok=True)


def fsync_append(path: Path, line: bytes) -> None:
    """Append one line to ``path``, synced before returning (`StorageError` if it fails)."""
    with storage(path), open(path, "ab") as out:
        out.write(line)
        out.flush()
        os.fsync(out.fileno())


def read_json_file(path: Path) -> Any:
    """A JSON file's value; bytes that are not UTF-8 or not JSON are a `DataError` at its line."""
    raw = path.read_bytes()
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as error:
        line = raw[: error.start].count(b"\n") + 1
        raise DataError(f"{path}:{line}: not UTF-8 text (byte {error.start})") from None
    except json.JSONDecodeError as error:
        raise DataError(
            f"{path}:{error.lineno}:{error.colno}: not valid JSON ({error.msg})"
        ) from None


def npz_bytes(
    arrays: Mapping[str, np.ndarray],
    method: int = zipfile.ZIP_DEFLATED,
    level: int | None = None,
    stored: Collection[str] = (),
) -> bytes:
    """An ``.npz`` archive of ``arrays`` whose members are compressed with ``method``.

    `numpy.load` reads any method `zipfile` knows, at any ``level`` (None: the method's
    default). Touches with images use bzip2 (on the encoded depth planes of a 640 x 640 image
    it packs a touch file 4.5 times; deflate 3.6 times at level 1, 4.0 at level 9:
    ``benchmarks/storage.py``). The arrays named in ``stored`` are written uncompressed: they
    are compressed already (a touch's depth planes, packed in parallel threads).
    """
    archive = NpzArchive(method, level)
    for name, array in arrays.items():
        archive.add(name, array, stored=name in stored)
    return archive.close()


class NpzArchive:
    """An ``.npz`` archive built in memory one member at a time: `npz_bytes` in steps.

    A touch write adds its first members while its depth planes compress in other threads.

    Args:
        method: The members' zip method (`npz_bytes`).
        level: Its level (None: the method's default).
    """

    def __init__(self, method: int = zipfile.ZIP_DEFLATED, level: int | None = None) -> None:
        self._buffer = io.BytesIO()
        self._archive = zipfile.ZipFile(self._buffer, "w", compression=method, compresslevel=level)

    def add(self, name: str, array: np.ndarray, stored: bool = False) -> None:
        """Add ``array`` as member ``name.npy``, uncompressed if ``stored`` (compressed already)."""
        member_name: str | zipfile.ZipInfo = f"{name}.npy"
        if stored:
            member_name = zipfile.ZipInfo(f"{name}.npy")  # 1980-01-01, as zipfile dates all
            member_name.compress_type = zipfile.ZIP_STORED
        with self._archive.open(member_name, "w", force_zip64=True) as member:
            np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)

    def close(self) -> bytes:
        """The archive's bytes (no member can be added after)."""
        self._archive.close()
        return self._buffer.getvalue()


def load_npz(path: Path, skip: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read the arrays of an ``.npz`` file (all but ``skip``) without unpickling anything.

    Raises:
        TruncatedRecordError: The file is cut short or damaged.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files if name not in skip}
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, KeyError, OSError) as error:
        if isinstance(error, FileNotFoundError):
            raise
        raise TruncatedRecordError(f"{path}: damaged or truncated .npz file ({error})") from None


@dataclass
class JsonLines(Generic[T]):
    """What `read_jsonl` read of a JSON Lines file: its records and its damaged lines.

    Attributes:
        path: The file.
        records: (1-based line number, record) of every readable line, in file order.
        damaged: (1-based line number, what is wrong) of every damaged or torn line.
    """

    path: Path
    records: list[tuple[int, T]] = field(default_factory=list)
    damaged: list[tuple[int, str]] = field(default_factory=list)

    @property
    def first_damage(self) -> tuple[int, str] | None:
        """The first damaged line (number, reason), or None."""
        return self.damaged[0] if self.damaged else None

    def values(self) -> list[T]:
        """Every readable record (for a set of records, where one damaged line loses only it)."""
        return [record for _, record in self.records]

    def before_damage(self) -> list[T]:
        """The records before the first damaged line (for a log, whose order is its meaning)."""
        stop = self.damaged[0][0] if self.damaged else None
        return [record for number, record in self.records if stop is None or number < stop]


def _object(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError("not a JSON object")
    return value


def read_jsonl(path: Path, parse: Callable[[Any], Any] = _object) -> JsonLines[Any]:
    """Read a JSON Lines file that palpate appends to, with one policy for damage.

    Every line is appended whole and synced (`fsync_append`), so a line can only be torn by a
    crash during its append, and then it is the last and has no newline. The policy: a blank
    line is no record; a line that is not UTF-8 JSON, that ``parse`` refuses (``ValueError``,
    ``DataError``, ``KeyError``, ``TypeError``), or that lacks its newline is damaged: it is
    named with its reason and skipped, never raised and never rewritten here. Whether the
    records after a damaged line still count is the reader's call (`JsonLines.before_damage`
    for a log, `JsonLines.values` for a set). A missing file reads as empty.

    Args:
        path: The file.
        parse: Turns one decoded JSON value into a record (default: it must be an object).
    """
    out: JsonLines[Any] = JsonLines(Path(path))
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return out
    lines = data.split(b"\n")
    tail = lines.pop()  # empty when the file ends with its newline
    for number, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            out.records.append((number, parse(json.loads(raw.decode("utf-8")))))
        except (ValueError, DataError, KeyError, TypeError) as error:  # UnicodeDecodeError too
            out.damaged.append((number, f"unreadable line ({error})"))
    if tail.strip():
        out.damaged.append((len(lines) + 1, "last line cut short (no newline)"))
    return out
