"""Depth images as one uint32 residual image each, what the HDF5 export stores by default.

The touch codec's exact integer field, its second differences and a zigzag, in int32 arithmetic
(modulo 2**32), so that a generic filter (gzip + shuffle) packs what float32 noise defeats.
"""

from __future__ import annotations

import numpy as np

from palpate.explore.errors import DataError
from palpate.explore.runs.touchcodec import STEP_MM, exact_field32, second_differences32

__all__ = [
    "DECODE",
    "DECODE_POINTS",
    "KINDS",
    "decode_points_residual",
    "decode_residual",
    "encode_points_residual",
    "encode_residual",
]

KINDS = ("steps", "absolute", "bits")
DECODE = (
    "r = (code >> 1).astype(int32) ^ -(code & 1).astype(int32); "
    "f = cumsum(cumsum(cumsum(cumsum(r, 1), 1), 0), 0) in int32 (wrapping) over (H, W); "
    "steps: depth_mm = reference_depth_mm + f.astype(float32) * float32(step_mm); "
    "absolute: depth_mm = f.astype(float32) * float32(step_mm); "
    "bits: depth_mm = (f.view(uint32) + reference_depth_mm.view(uint32)).view(float32); "
    "then each (press, flat pixel index) of negative_zeros is set to -0.0 (a quantizing sensor's "
    "rounding of a small negative depth, which a step field gives as +0.0); "
    "every operation in float32 or wrapping 32-bit integers, which gives the recorded bits; "
    "the reference image itself is coded so against a zero reference image"
)

DECODE_POINTS = (
    "r = (code >> 1).astype(int32) ^ -(code & 1).astype(int32); "
    "points_mm = cumsum(cumsum(r, 0), 0) in int32 (wrapping), viewed as float32"
)


def _zigzag(residual: np.ndarray) -> np.ndarray:
    # Small residuals of either sign get zero high bytes, which shuffle + gzip remove.
    return ((residual << 1) ^ (residual >> 31)).view(np.uint32)


def _unzigzag(code: np.ndarray) -> np.ndarray:
    return (code >> np.uint32(1)).astype(np.int32) ^ -(code & np.uint32(1)).astype(np.int32)


def encode_points_residual(points: np.ndarray) -> np.ndarray:
    """A float32 (N, C) array (point clouds in image order) as uint32 zigzagged residuals.

    Second differences along N of each column's bit patterns, in wrapping int32.
    """
    bits = np.ascontiguousarray(points, dtype=np.float32).view(np.int32)
    pad = np.zeros((2, *bits.shape[1:]), np.int32)
    return _zigzag(np.diff(bits, n=2, axis=0, prepend=pad))


def decode_points_residual(code: np.ndarray) -> np.ndarray:
    """The float32 array `encode_points_residual` gave ``code`` for, bit for bit."""
    field = _unzigzag(np.asarray(code, dtype=np.uint32))
    for _ in range(2):
        field = np.cumsum(field, axis=0, dtype=np.int32)
    return field.view(np.float32)


def encode_residual(depth: np.ndarray, reference: np.ndarray) -> tuple[str, np.ndarray, np.ndarray]:
    """The kind of ``depth``'s exact field, its zigzagged second differences and -0.0 pixels.

    The field is the touch codec's (`exact_field32`): a step field may leave up to one pixel in
    64 +0.0 where the depth is -0.0, and names them, as a touch file does, rather than falling
    to the bits field (several times larger).

    Args:
        depth: A float32 (H, W) depth image, mm.
        reference: The run's reference image, same shape.

    Returns:
        The kind, the uint32 (H, W) code, and the int64 flat indices of the pixels that decode
        as +0.0 and are -0.0 (`decode_residual`'s ``negative_zeros``).
    """
    kind, wrapped, zeros = exact_field32(depth, reference)  # int32 modulo 2**32
    return kind, _zigzag(second_differences32(wrapped)), zeros.astype(np.int64)


def decode_residual(
    kind: str,
    code: np.ndarray,
    reference: np.ndarray,
    negative_zeros: np.ndarray | None = None,
) -> np.ndarray:
    """The float32 depth image `encode_residual` gave ``code`` for, bit for bit.

    Args:
        kind: The field's kind (`KINDS`).
        code: The uint32 (H, W) code.
        reference: The reference image it was coded against.
        negative_zeros: Flat indices of the pixels that are -0.0 (`encode_residual`'s third).

    Raises:
        DataError: An unknown kind, a code not of the reference's shape, or -0.0 pixels
            outside the image.
    """
    depth = _decode_field(kind, code, reference)
    if negative_zeros is not None and np.size(negative_zeros):
        where = np.asarray(negative_zeros, dtype=np.int64).ravel()
        if where.min() < 0 or where.max() >= depth.size:
            raise DataError(f"negative zeros outside the image {depth.shape}")
        depth.ravel()[where] = np.float32(-0.0)
    return depth


def _decode_field(kind: str, code: np.ndarray, reference: np.ndarray) -> np.ndarray:
    code = np.asarray(code, dtype=np.uint32)
    reference = np.ascontiguousarray(reference, dtype=np.float32)
    if code.shape != reference.shape:
        raise DataError(
            f"depth residual {code.shape} does not match the reference {reference.shape}"
        )
    field = _unzigzag(code)
    for axis in (1, 1, 0, 0):
        field = np.cumsum(field, axis=axis, dtype=np.int32)
    if kind == "steps":
        return reference + field.astype(np.float32) * STEP_MM
    if kind == "absolute":
        return field.astype(np.float32) * STEP_MM
    if kind == "bits":
        return (field.view(np.uint32) + reference.view(np.uint32)).view(np.float32)
    raise DataError(f"unknown depth field kind {kind!r}; known: {', '.join(KINDS)}")
