"""Lossless compact depth images: an exact integer field, second differences, byte planes.

The field is the depth in 0.01 mm steps (against the reference, or absolute) when that is exact,
else the difference of the float32 bit patterns (always exact); its second differences along both
axes are zigzagged into the fewest byte planes, which the ``.npz`` deflate then shrinks.
Decoding is integer arithmetic, so every depth image comes back bit for bit (chosen by measurement:
``benchmarks/storage.py``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np

from palpate.explore.errors import DataError

__all__ = [
    "CODE_KEY",
    "IMAGE_KEYS",
    "STEP_MM",
    "decode_arrays",
    "decode_depth",
    "decode_points",
    "encode_arrays",
    "encode_depth",
    "encode_points",
    "exact_field",
]

CODE_KEY = "depth_code"
_INFO_KEY = "depth_codec"
IMAGE_KEYS = ("depth", CODE_KEY, _INFO_KEY, "reference", "valid")  # what a touch's images are
_ENCODED = "__code"  # suffix of a float32 raster stored by `encode_arrays`
STEP_MM = np.float32(0.01)  # a sensor that reports depth in 0.01 mm is stored as such


def encode_depth(depth: np.ndarray, reference: np.ndarray) -> dict[str, np.ndarray]:
    """Arrays that `decode_depth` turns back into ``depth`` exactly (float32 (H, W) mm)."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    reference = np.ascontiguousarray(reference, dtype=np.float32)
    kind, field = exact_field(depth, reference)
    planes, width = _pack(_second_differences(field))
    info = {"kind": kind, "shape": list(depth.shape), "bytes": width}
    return {CODE_KEY: planes, _INFO_KEY: np.array(json.dumps(info))}


def decode_depth(arrays: Mapping[str, np.ndarray], reference: np.ndarray) -> np.ndarray:
    """The depth image `encode_depth` stored, float32 mm, bit for bit.

    Raises:
        DataError: The arrays are not an encoded depth image of ``reference``'s shape.
    """
    try:
        info = json.loads(str(arrays[_INFO_KEY]))
        shape, kind, width = tuple(info["shape"]), info["kind"], int(info["bytes"])
        field = _integrate(_unpack(arrays[CODE_KEY], width).reshape(shape))
    except (KeyError, ValueError, TypeError) as error:
        raise DataError(f"malformed encoded depth image ({error!r})") from None
    reference = np.asarray(reference, dtype=np.float32)
    if reference.shape != shape:
        raise DataError(
            f"encoded depth image {shape} does not match the reference {reference.shape}"
        )
    if kind == "steps":
        return _from_steps(field, reference)
    if kind == "absolute":
        return _from_steps(field, None)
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
    relative = np.rint((depth - reference) / STEP_MM)
    if _fits(relative):
        steps = relative.astype(np.int64)  # checked as stored: an integer has no -0.0
        if _same_bits(_from_steps(steps, reference), depth):
            return "steps", steps
    absolute = np.rint(depth / STEP_MM)
    if _fits(absolute):
        steps = absolute.astype(np.int64)
        if _same_bits(_from_steps(steps, None), depth):
            return "absolute", steps
    return "bits", _bits(depth) - _bits(reference)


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
