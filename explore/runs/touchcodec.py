"""Lossless compact depth images: an exact integer field, second differences, byte planes.

The field is the depth in 0.01 mm steps (against the reference, or absolute) when that is exact,
else the difference of the float32 bit patterns (always exact); its second differences along both
axes are zigzagged into the fewest byte planes. A touch file packs each plane as its own bzip2
stream (the low plane as two, concatenated), compressed in parallel threads while the caller writes
the rest of the file (`PLANES_KEY`, `start_encode_depth`); files written before that hold the
planes as one array that the ``.npz`` member's compression packs (`CODE_KEY`), and still read.
Decoding is integer arithmetic, so every depth image comes back bit for bit (chosen by
measurement: ``benchmarks/storage.py``).
"""

from __future__ import annotations

import bz2
import json
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, ClassVar, TypeVar

import numpy as np

from palpate.explore.errors import DataError

__all__ = [
    "CODE_KEY",
    "IMAGE_KEYS",
    "PACKING",
    "PLANES_KEY",
    "STEP_MM",
    "decode_arrays",
    "decode_depth",
    "decode_points",
    "encode_arrays",
    "encode_depth",
    "encode_points",
    "exact_field",
    "exact_field32",
    "second_differences32",
    "start_encode_depth",
]

CODE_KEY = "depth_code"  # the byte planes as one array (the first packing: whole-member bzip2)
PLANES_KEY = "depth_planes"  # each byte plane its own bzip2 stream, concatenated
_INFO_KEY = "depth_codec"
IMAGE_KEYS = ("depth", CODE_KEY, PLANES_KEY, _INFO_KEY, "reference", "valid")  # a touch's images
PACKING = "bzip2-planes"  # the `PLANES_KEY` packing's tag in the info record
_ENCODED = "__code"  # suffix of a float32 raster stored by `encode_arrays`
STEP_MM = np.float32(0.01)  # a sensor that reports depth in 0.01 mm is stored as such
# A plane with fewer nonzero bytes than 1 in _SPARSE (the top plane of a bits field, mostly) is
# stored as its nonzero positions and values: bzip2 spends 2.5 ms on 400 kB of zeros.
_SPARSE = 64
# A dense plane past _SPLIT_BYTES is two bzip2 streams, the first _SPLIT of it (`_streams`).
_SPLIT_BYTES = 1 << 16
_SPLIT = 0.75
_SAMPLE = 61  # a step field is first tried on every 61st pixel: most images are refused there
_NEGATIVE_ZEROS = 64  # a packed step field may fix up to 1 pixel in 64 to -0.0


def encode_depth(
    depth: np.ndarray, reference: np.ndarray, packed: bool = False
) -> dict[str, np.ndarray]:
    """Arrays that `decode_depth` turns back into ``depth`` exactly (float32 (H, W) mm).

    Args:
        depth: The depth image, mm.
        reference: The reference image it is encoded against, mm.
        packed: Compress each byte plane as its own bzip2 stream, the planes in parallel
            threads (a touch file's form: its member is then stored as is). Else the planes
            are one uint8 array that the ``.npz`` member's compression packs (a raster's form).
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    reference = np.ascontiguousarray(reference, dtype=np.float32)
    if not packed:
        kind, field = exact_field(depth, reference)
        planes, width = _pack(_second_differences(field))
        info = {"kind": kind, "shape": list(depth.shape), "bytes": width}
        return {CODE_KEY: planes, _INFO_KEY: np.array(json.dumps(info))}
    return start_encode_depth(depth, reference)()


def start_encode_depth(
    depth: np.ndarray, reference: np.ndarray
) -> Callable[[], dict[str, np.ndarray]]:
    """Start ``encode_depth(depth, reference, packed=True)``; calling the result waits for it.

    The planes compress on the thread pool meanwhile, so that a caller writes the rest of a
    touch file while they do (with one CPU they compress when the result is called). The
    arrays are those `encode_depth` gives, the same bytes either way.
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    reference = np.ascontiguousarray(reference, dtype=np.float32)
    work = _Workspace.take(depth.shape)
    kind, field, zeros = _field32(depth, reference, out=work.field)
    columns = _zigzag_in_place(_second_differences_in_place(field, work.scratch), work.scratch)
    top = int(columns.max()) if columns.size else 0
    width = max(1, (top.bit_length() + 7) // 8)
    coders: list[str] = []
    streams: list[list[Callable[[], bytes]]] = []
    # Plane by plane as each is cut out: the low plane, the costliest, starts first.
    for index in range(width):
        plane = work.planes[index]
        np.copyto(plane, columns.view(np.uint8).reshape(-1, 4)[:, index])
        coders.append(_coder(plane))
        streams.append(
            [_start(_compress_chunk, c) for c in _streams(coders[-1], plane, index == 0)]
        )
    shape = list(depth.shape)

    def finish() -> dict[str, np.ndarray]:
        blobs = [[stream() for stream in plane] for plane in streams]
        work.give_back()  # every stream is done with the planes
        info: dict[str, Any] = {
            "kind": kind,
            "shape": shape,
            "bytes": width,
            "packing": PACKING,
            "coders": coders,
            "sizes": [sum(len(blob) for blob in plane) for plane in blobs],
        }
        if zeros.size:
            info["negative_zeros"] = zeros.tolist()
        joined = b"".join(blob for plane in blobs for blob in plane)
        return {
            PLANES_KEY: np.frombuffer(joined, np.uint8),
            _INFO_KEY: np.array(json.dumps(info)),
        }

    return finish


def decode_depth(arrays: Mapping[str, np.ndarray], reference: np.ndarray) -> np.ndarray:
    """The depth image `encode_depth` stored, float32 mm, bit for bit (either packing).

    Raises:
        DataError: The arrays are not an encoded depth image of ``reference``'s shape.
    """
    try:
        info = json.loads(str(arrays[_INFO_KEY]))
        shape, kind, width = tuple(info["shape"]), info["kind"], int(info["bytes"])
        packing = info.get("packing")
        zeros = np.asarray(info.get("negative_zeros", []), dtype=np.int64)
        if packing == PACKING:
            residual = _unpack_planes(arrays[PLANES_KEY], info, int(np.prod(shape)))
            field = _integrate32(residual.reshape(shape))
            if zeros.size and not (
                zeros.ndim == 1 and 0 <= zeros.min() <= zeros.max() < field.size
            ):
                raise ValueError(f"negative zeros outside the image {shape}")
        elif packing is None:
            field = _integrate(_unpack(arrays[CODE_KEY], width).reshape(shape))
        else:
            raise DataError(f"unknown depth packing {packing!r}")
    except (KeyError, ValueError, TypeError, IndexError, OSError, EOFError) as error:
        raise DataError(f"malformed encoded depth image ({error!r})") from None
    reference = np.ascontiguousarray(reference, dtype=np.float32)
    if reference.shape != shape:
        raise DataError(
            f"encoded depth image {shape} does not match the reference {reference.shape}"
        )
    if kind in ("steps", "absolute"):
        depth = _from_steps(field, reference if kind == "steps" else None)
        if zeros.size:
            depth.ravel()[zeros] = np.float32(-0.0)
        return depth
    if kind == "bits" and packing is not None:
        return (field.view(np.uint32) + reference.view(np.uint32)).view(np.float32)
    if kind == "bits":
        return (field + _bits(reference)).astype(np.uint32).view(np.float32)
    raise DataError(f"unknown depth encoding {kind!r}")


def encode_points(points: np.ndarray) -> np.ndarray:
    """A float32 ``(k, c)`` array (a point cloud) as one exact uint8 blob.

    Second differences along k of each column's bit patterns, in byte planes: a cloud listed in
    image order changes smoothly in every column.
    """
    points = np.ascontiguousarray(points, dtype=np.float32)
    field = points.view(np.int32).astype(np.int64)
    residual = np.diff(field, n=2, axis=0, prepend=np.zeros((2, field.shape[1]), np.int64))
    planes, width = _pack(residual)
    header = np.array([width, *points.shape], dtype=np.int64)
    return np.concatenate([header.view(np.uint8), planes.ravel()])


def decode_points(blob: np.ndarray) -> np.ndarray:
    """The array `encode_points` stored, float32, bit for bit."""
    blob = np.asarray(blob, dtype=np.uint8)
    width, rows, columns = (int(v) for v in blob[:24].view(np.int64))
    residual = _unpack(blob[24:], width).reshape(rows, columns)
    field = np.cumsum(np.cumsum(residual, axis=0), axis=0)
    return field.astype(np.int32).view(np.float32).reshape(rows, columns)


def encode_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``arrays`` with every float32 2-D raster encoded exactly (maps, a reference image)."""
    out: dict[str, np.ndarray] = {}
    for name, array in arrays.items():
        array = np.asarray(array)
        if array.dtype == np.float32 and array.ndim == 2:
            encoded = encode_depth(array, np.zeros_like(array))
            out[name + _ENCODED] = encoded[CODE_KEY]
            out[name + _ENCODED + "_info"] = encoded[_INFO_KEY]
        else:
            out[name] = array
    return out


def decode_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays `encode_arrays` stored, bit for bit (plain arrays pass through)."""
    out: dict[str, np.ndarray] = {}
    for name, array in arrays.items():
        if name.endswith(_ENCODED + "_info"):
            continue
        if name.endswith(_ENCODED):
            info = arrays[name + "_info"]
            shape = tuple(json.loads(str(info))["shape"])
            encoded = {CODE_KEY: array, _INFO_KEY: info}
            out[name.removesuffix(_ENCODED)] = decode_depth(encoded, np.zeros(shape, np.float32))
        else:
            out[name] = array
    return out


# ---------------------------------------------------------------------- the integer field


def exact_field(depth: np.ndarray, reference: np.ndarray) -> tuple[str, np.ndarray]:
    """An exact integer field of ``depth`` and its kind, the most compact that is exact.

    0.01 mm steps against the reference, else absolute 0.01 mm steps (a sensor that quantizes its
    output), else the differences of the float32 bit patterns (always exact). Kinds: ``steps``
    (``reference + field * STEP_MM`` in float32), ``absolute`` (``field * STEP_MM``), ``bits``
    (``field`` plus the reference's bit patterns, viewed as float32).
    """
    kind, steps, _ = _step_field(depth, reference)
    if steps is not None:
        return kind, steps.astype(np.int64)
    return "bits", _bits(depth) - _bits(reference)


def exact_field32(depth: np.ndarray, reference: np.ndarray) -> tuple[str, np.ndarray, np.ndarray]:
    """`exact_field` as int32 (wrapping), with the flat indices of the pixels to set to -0.0.

    What a touch file packs: a step field that gives +0.0 where the depth is -0.0 (up to one
    pixel in 64) keeps the step field and names those pixels, rather than falling to the bits
    field. Args and kinds as `exact_field`.
    """
    return _field32(
        np.ascontiguousarray(depth, dtype=np.float32),
        np.ascontiguousarray(reference, dtype=np.float32),
    )


def _field32(
    depth: np.ndarray, reference: np.ndarray, out: np.ndarray | None = None
) -> tuple[str, np.ndarray, np.ndarray]:
    """`exact_field` as int32 in wrapping arithmetic (a bits field is exact modulo 2**32).

    A step field may leave a few pixels +0.0 where the depth is -0.0 (a quantizing sensor
    rounds a small negative depth to -0.0): their flat indices come third, to be set after
    decoding, rather than losing the step field to the bits (five times larger there). The
    field is written into ``out`` (int32, the depth's shape) when given, else a new array.
    """
    field = np.empty(depth.shape, np.int32) if out is None else out
    kind, steps, zeros = _step_field(depth, reference, _NEGATIVE_ZEROS)
    if steps is not None:
        np.copyto(field, steps, casting="unsafe")  # whole numbers below 2**31: exact
        return kind, field, zeros
    np.subtract(depth.view(np.uint32), reference.view(np.uint32), out=field.view(np.uint32))
    return "bits", field, zeros


def _step_field(
    depth: np.ndarray, reference: np.ndarray, negative_zeros: int = 0
) -> tuple[str, np.ndarray | None, np.ndarray]:
    """The 0.01 mm steps (float32 integers) that reproduce ``depth`` exactly, and their kind.

    Against the reference, else absolute; ``("bits", None, ...)`` when neither is exact. Up to
    one pixel in ``negative_zeros`` may be -0.0 where the steps give +0.0: their flat indices
    come third (none when ``negative_zeros`` is 0). Each kind is tried on every `_SAMPLE`-th
    pixel first: a pixel that is not exact there refuses the whole image just as the full test
    would, at a fiftieth of its cost.
    """
    flat_depth, flat_reference = depth.ravel(), reference.ravel()
    sample = slice(None, None, _SAMPLE)
    none = np.zeros(0, np.int64)
    for kind, base, flat_base in (
        ("steps", reference, flat_reference),
        ("absolute", None, None),
    ):
        few = flat_depth[sample]
        few_base = None if flat_base is None else flat_base[sample]
        if _exact_steps(few, few_base, negative_zeros) is None:
            continue
        found = _exact_steps(depth, base, negative_zeros)
        if found is not None:
            return kind, *found
    return "bits", None, none


def _exact_steps(
    depth: np.ndarray, base: np.ndarray | None, negative_zeros: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """The steps of ``depth`` and the flat indices of the -0.0 pixels they give as +0.0.

    None if the steps are not exact otherwise, or (``negative_zeros`` 0) if any pixel is such,
    or more than one pixel in ``negative_zeros``.
    """
    steps = _steps_of(depth, base)
    if steps is None:
        return None
    got, want = _from_steps(steps, base).view(np.uint32).ravel(), depth.view(np.uint32).ravel()
    if np.array_equal(got, want):
        return steps, np.zeros(0, np.int64)
    if not negative_zeros:
        return None
    wrong = np.flatnonzero(got != want)
    sign = np.uint32(0x80000000)
    if wrong.size * negative_zeros > want.size or not (
        np.all(want[wrong] == sign) and np.all(got[wrong] == 0)
    ):
        return None
    return steps, wrong


def _steps_of(depth: np.ndarray, base: np.ndarray | None) -> np.ndarray | None:
    """``depth`` (less ``base``) in 0.01 mm steps as float32 integers; None past int32."""
    steps = np.rint((depth if base is None else depth - base) / STEP_MM)
    # Checked as stored: an integer has no -0.0, so the round trip compares bit patterns.
    return steps + np.float32(0) if _fits(steps) else None


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    # Bit patterns, not values: -0.0 and 0.0 are equal numbers but not the same record.
    return bool(np.array_equal(a.view(np.uint32), b.view(np.uint32)))


def _fits(steps: np.ndarray) -> bool:
    return steps.size == 0 or float(np.abs(steps).max()) < 2**31


def _bits(image: np.ndarray) -> np.ndarray:
    return image.view(np.uint32).astype(np.int64)


def _from_steps(steps: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
    scaled = steps.astype(np.float32) * STEP_MM
    return scaled if reference is None else reference + scaled


def _second_differences(field: np.ndarray) -> np.ndarray:
    """Second differences along rows then columns, zero-padded so that `_integrate` inverts them."""
    pad = np.zeros((2, field.shape[1]), np.int64)
    rows = np.diff(field, n=2, axis=0, prepend=pad)
    return np.diff(rows, n=2, axis=1, prepend=np.zeros((field.shape[0], 2), np.int64))


def _integrate(residual: np.ndarray) -> np.ndarray:
    field = np.cumsum(np.cumsum(residual, axis=1), axis=1)
    return np.cumsum(np.cumsum(field, axis=0), axis=0)


def second_differences32(field: np.ndarray) -> np.ndarray:
    """Second differences of an int32 (H, W) field along both axes, wrapping (mod 2**32).

    As ``np.diff(n=2)`` along rows then columns with two zeros before each.
    """
    field = np.array(field, dtype=np.int32)
    return _second_differences_in_place(field, np.empty_like(field))


def _second_differences_in_place(field: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """`second_differences32` written over ``field`` (C-contiguous), ``scratch`` overwritten.

    A touch write's fresh 1.6 MB arrays cost it as much in page faults as in arithmetic.
    """
    _second_difference(field, scratch, field.shape[1])
    _second_difference(scratch, field, 1)
    # In the flat array a row's first two pixels follow the row before: they see zeros instead.
    field[:, :1] = scratch[:, :1]
    if field.shape[1] >= 2:
        np.subtract(scratch[:, 1], scratch[:, 0], out=field[:, 1])
        np.subtract(field[:, 1], scratch[:, 0], out=field[:, 1])
    return field


def _second_difference(values: np.ndarray, out: np.ndarray, step: int) -> None:
    """``out[k] = v[k] - 2 v[k - step] + v[k - 2 step]`` over the flat arrays, zeros before."""
    v, o = values.reshape(-1), out.reshape(-1)
    n, s = v.size, step
    if n > 2 * s:
        np.subtract(v[2 * s :], v[s:-s], out=o[2 * s :])
        np.subtract(o[2 * s :], v[s:-s], out=o[2 * s :])
        np.add(o[2 * s :], v[: -2 * s], out=o[2 * s :])
    first, second = min(n, s), min(n, 2 * s)
    o[:first] = v[:first]
    if second > first:
        np.subtract(v[first:second], v[: second - first], out=o[first:second])
        np.subtract(o[first:second], v[: second - first], out=o[first:second])


def _integrate32(residual: np.ndarray) -> np.ndarray:
    field = np.cumsum(np.cumsum(residual, axis=1, dtype=np.int32), axis=1, dtype=np.int32)
    return np.cumsum(np.cumsum(field, axis=0, dtype=np.int32), axis=0, dtype=np.int32)


# ---------------------------------------------------------------------- byte planes


def _pack(values: np.ndarray) -> tuple[np.ndarray, int]:
    """Zigzag ``values`` (small of either sign -> small) into the fewest byte planes."""
    flat = values.astype(np.int64).ravel()
    zigzag = ((flat << 1) ^ (flat >> 63)).astype(np.uint64)
    top = int(zigzag.max()) if zigzag.size else 0
    width = max(1, (top.bit_length() + 7) // 8)
    planes = zigzag.view(np.uint8).reshape(-1, 8)[:, :width].T
    return np.ascontiguousarray(planes), width


def _unpack(planes: np.ndarray, width: int) -> np.ndarray:
    planes = np.asarray(planes, dtype=np.uint8).reshape(width, -1)
    full = np.zeros((planes.shape[1], 8), np.uint8)
    full[:, :width] = planes.T
    zigzag = full.view(np.uint64).ravel()
    return ((zigzag >> np.uint64(1)).astype(np.int64)) ^ -((zigzag & np.uint64(1)).astype(np.int64))


def _zigzag_in_place(values: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """Int32 ``values`` zigzagged (small of either sign -> small), as uint32, over themselves."""
    sign = np.right_shift(values, 31, out=scratch)
    np.left_shift(values, 1, out=values)
    np.bitwise_xor(values, sign, out=values)
    return values.view(np.uint32)


class _Workspace:
    """The arrays one packing works in, kept for the next image of the same shape.

    A touch write's fresh 1.6 MB arrays cost it as much in page faults as in arithmetic (770
    a press); one packed image at a time takes the spare (`take`) and puts it back when its
    streams are done (`give_back`), so two at once never share one. The spare holds 12 bytes a
    pixel (4.9 MB for a 640 x 640 image) for the life of the process.
    """

    _spare: ClassVar[list[_Workspace]] = []  # at most one; list.pop and append are atomic

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.field = np.empty(shape, np.int32)
        self.scratch = np.empty(shape, np.int32)
        self.planes = np.empty((4, self.field.size), np.uint8)

    @classmethod
    def take(cls, shape: tuple[int, ...]) -> _Workspace:
        """The spare workspace if it has this shape, else a new one."""
        try:
            work = cls._spare.pop()
        except IndexError:
            return cls(shape)
        return work if work.field.shape == shape else cls(shape)

    def give_back(self) -> None:
        """Keep this workspace for the next image (its arrays are no one's now)."""
        if not self._spare:
            self._spare.append(self)


def _coder(plane: np.ndarray) -> str:
    """A plane's coder: ``bzip2-sparse`` (its nonzero positions and values) when nearly empty."""
    return "bzip2-sparse" if np.count_nonzero(plane) * _SPARSE < plane.size else "bzip2"


def _streams(coder: str, plane: np.ndarray, low: bool) -> list[tuple[str, np.ndarray]]:
    """What to compress for a plane: its bytes, or (sparse) its nonzero ones, in bzip2 streams.

    The ``low`` plane, dense and past `_SPLIT_BYTES` (of a 640 x 640 image), is two streams,
    `_SPLIT` of it first, so that two CPUs share it: alone it was the write's critical path
    (30 of 50 ms CPU), the other planes all on the second CPU. ``bz2.decompress`` reads
    concatenated streams as one, so the file is run format 3 as before, for 1 % more bytes.
    """
    cut = int(plane.size * _SPLIT)
    if not low or coder == "bzip2-sparse" or plane.size <= _SPLIT_BYTES or cut >= plane.size:
        return [(coder, plane)]
    return [(coder, plane[:cut]), (coder, plane[cut:])]


def _compress_chunk(chunk: tuple[str, np.ndarray]) -> bytes:
    """One bzip2 stream: of a plane's bytes, or (sparse) of its nonzero positions and values."""
    coder, plane = chunk
    if coder == "bzip2-sparse":
        where = np.flatnonzero(plane)
        gaps = np.diff(where, prepend=-1).astype("<u4")
        data = gaps.tobytes() + plane[where].tobytes()
        return bz2.compress(data, _block_level(len(data)))
    return bz2.compress(plane.data, _block_level(plane.size))


def _block_level(size: int) -> int:
    """The smallest bzip2 level (100 kB blocks) whose one block holds ``size`` bytes, at most 9.

    The stream is level 9's but for the level digit in its header, when one block holds it
    (bzip2's first run-length step may grow the data by a quarter, hence the margin); the
    smaller block's work arrays are allocated and freed in place where level 9's 7.6 MB went back
    to the system after each stream: 900 page faults less a press, 3 ms CPU.
    """
    return min(9, max(1, -(-(size + size // 4 + 19) // 100_000)))


def _unpack_planes(blob: np.ndarray, info: Mapping[str, Any], pixels: int) -> np.ndarray:
    """The int32 residual that `start_encode_depth` packed into ``blob``."""
    coders, sizes = list(info["coders"]), [int(n) for n in info["sizes"]]
    data = np.asarray(blob, dtype=np.uint8).tobytes()
    if len(coders) != len(sizes) or not 1 <= len(sizes) <= 4 or sum(sizes) != len(data):
        raise ValueError(f"plane sizes {sizes} do not add up to {len(data)} bytes")
    ends = np.cumsum(sizes).tolist()
    starts = [0, *ends[:-1]]
    chunks = [(str(c), data[a:b], pixels) for c, a, b in zip(coders, starts, ends, strict=True)]
    zigzag = np.zeros((pixels, 4), np.uint8)
    for index, plane in enumerate(_map(_decompress_plane, chunks)):
        zigzag[:, index] = plane
    values = zigzag.view(np.uint32).ravel()
    return (values >> np.uint32(1)).view(np.int32) ^ -(values & np.uint32(1)).view(np.int32)


def _decompress_plane(chunk: tuple[str, bytes, int]) -> np.ndarray:
    coder, blob, pixels = chunk
    raw = bz2.decompress(blob)
    if coder == "bzip2":
        plane = np.frombuffer(raw, np.uint8)
    elif coder == "bzip2-sparse":
        count = len(raw) // 5
        where = np.cumsum(np.frombuffer(raw[: 4 * count], "<u4").astype(np.int64)) - 1
        plane = np.zeros(pixels, np.uint8)
        plane[where] = np.frombuffer(raw[4 * count :], np.uint8)
    else:
        raise ValueError(f"unknown plane coder {coder!r}")
    if plane.size != pixels:
        raise ValueError(f"a plane of {plane.size} bytes for {pixels} pixels")
    return plane


# ---------------------------------------------------------------------- threads

_T = TypeVar("_T")
_R = TypeVar("_R")
_MAX_THREADS = 4  # a depth image has at most five streams, the last a small one
_POOLS: dict[int, ThreadPoolExecutor] = {}  # by process id: a forked child starts its own


def _workers() -> int:
    """CPUs this process may run on (``taskset`` counts): bzip2 releases the GIL."""
    sched = getattr(os, "sched_getaffinity", None)
    return len(sched(0)) if sched is not None else os.cpu_count() or 1


def _pool() -> ThreadPoolExecutor | None:
    """The process's thread pool; None when only one CPU is free (threads would only queue)."""
    workers = min(_MAX_THREADS, _workers())
    if workers <= 1:
        return None
    pid = os.getpid()
    pool = _POOLS.get(pid)
    if pool is None:
        _POOLS.clear()  # a parent's pool has no threads in this process
        pool = _POOLS[pid] = ThreadPoolExecutor(workers, thread_name_prefix="touchcodec")
    return pool


def _map(function: Callable[[_T], _R], items: Sequence[_T]) -> list[_R]:
    """``[function(item) for item in items]``, on a thread pool when more than one CPU is free."""
    pool = _pool()
    if pool is None or len(items) <= 1:
        return [function(item) for item in items]
    return list(pool.map(function, items))


def _start(function: Callable[[_T], _R], item: _T) -> Callable[[], _R]:
    """Start ``function(item)`` on the pool; calling the result waits for its value.

    With one CPU free nothing starts: calling the result computes it, in the caller.
    """
    pool = _pool()
    if pool is None:
        return lambda: function(item)
    return pool.submit(function, item).result
