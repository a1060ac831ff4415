"""A run as an HDF5 file in robomimic's layout: ``data/demo_0`` with (T, ...) arrays in time.

Observations under ``obs/``, ``actions`` (T, 2), ``rewards``, ``dones``, the run's options and the
environment's arguments as JSON attributes, the reference image and valid mask once; chunked and
compressed. Depth as float32 ``obs/depth_mm`` or, smaller, ``obs/depth_residual`` (`export_depth`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from palpate import __version__
from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.runs.export_depth import (
    DECODE,
    DECODE_POINTS,
    decode_points_residual,
    decode_residual,
    encode_points_residual,
    encode_residual,
)
from palpate.explore.runs.export_rows import PressRow, library, scalar_columns
from palpate.explore.runs.journal import RunDirectory, to_json
from palpate.explore.runs.touchcodec import STEP_MM

__all__ = [
    "COMPRESSIONS",
    "DEPTHS",
    "FORMAT",
    "NO_DATA_CE",
    "read_depth_mm",
    "read_reference_mm",
    "write_hdf5",
]

FORMAT = "palpate-robomimic"
COMPRESSIONS = ("gzip", "lzf", "blosc2-zstd")
# residual: the exact integer field's residual, about a third of float32's bytes (BENCHMARKS.md 4);
# mm: float32 depth a reader takes as it is.
DEPTHS = ("residual", "mm")
REFERENCE_RESIDUAL = "reference_depth_residual"
NEGATIVE_ZEROS = "depth_negative_zeros"
VALID_ONCE = "valid_once"
# 2: a step field's -0.0 pixels named in obs/depth_negative_zeros (a reader of version 1 would
# give them as +0.0), the valid mask once in obs/valid_once with obs/valid a virtual view of it.
FORMAT_VERSION = 2
# HDF5 1.10's file format (what every h5py wheel since 2.8 reads): chunks indexed by a fixed
# array rather than a B-tree, compact groups; 120 kB less a 64-press file, and the virtual
# ``obs/valid`` needs 1.10 anyway.
LIBVER = ("v110", "latest")
_WHOLE_BYTES = 1 << 24  # an array up to 16 MB is one chunk (`_whole`)
_COLUMN_ROWS = 1 << 20  # point cloud rows a chunk: 4 MB of one column, whole on most runs
_NEGATIVE_ZEROS_UNITS = (
    "(press, flat pixel index) of each pixel to set to -0.0 after decoding (a quantizing "
    "sensor rounds a small negative depth to -0.0, which a step field gives as +0.0)"
)
GZIP_RESIDUAL_LEVEL = 9
NO_DATA_CE = math.log(2.0)  # the map before any press (p = 0.5 everywhere): the first reward's base
GYM_ENV_TYPE = 2  # robomimic's EnvType.GYM_TYPE: the env is built with gymnasium.make
FRAME = "workspace: origin at the plate's corner, x along the long side, y the short side, mm"


def _filters(compression: str) -> dict[str, Any]:
    """h5py dataset keywords of ``compression`` (every one lossless).

    Raises:
        ConfigurationError: An unknown compression, or Blosc2 without hdf5plugin.
    """
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    if compression == "lzf":
        return {"compression": "lzf", "shuffle": True}
    if compression == "blosc2-zstd":
        try:
            import hdf5plugin
        except ImportError:
            raise ConfigurationError(
                "blosc2-zstd needs hdf5plugin (pip install 'palpate[export-blosc]'), and so "
                "does every reader of the file"
            ) from None
        return dict(hdf5plugin.Blosc2("zstd", 5, hdf5plugin.Blosc2.SHUFFLE))
    raise ConfigurationError(
        f"unknown HDF5 compression {compression!r}; use {', '.join(COMPRESSIONS)}"
    )


def rewards(rows: Sequence[PressRow], mask: str = "clusters") -> np.ndarray:
    """Each press's drop in cross-entropy of the map against the truth (the env's reward).

    The first press's drop is from the no-data map (ln 2); NaN where the run did not measure
    the cross-entropy at a press or at the one before (a sweep measures at checkpoints only).
    """
    ce = np.array([_metric(row, f"ce_{mask}") for row in rows], dtype=np.float64)
    before = np.concatenate([[NO_DATA_CE], ce[:-1]])
    return before - ce


def _metric(row: PressRow, name: str) -> float:
    value = (row.record.metrics or {}).get(name)
    return math.nan if value is None else float(value)


def env_args(run: RunDirectory) -> dict[str, Any]:
    """The ``env_args`` robomimic reads: the env's name, type and keyword arguments."""
    config = run.config
    return {
        "env_name": "palpate/EmbeddedBeads-v0",
        "type": GYM_ENV_TYPE,
        "env_kwargs": {
            "budget": config.get("budget"),
            "settings": config.get("settings"),
            "workspace": config.get("workspace"),
            "rig": config.get("rig"),
            "seed": config.get("seed"),
        },
    }


def write_hdf5(
    run: RunDirectory,
    rows: Sequence[PressRow],
    path: Path,
    compression: str = "gzip",
    depth: str = "residual",
) -> None:
    """Write ``rows`` of ``run`` to ``path`` (see the module docstring for the layout).

    Args:
        run: The run directory.
        rows: Its presses (`export_rows.press_rows`).
        path: The file to write.
        compression: One of `COMPRESSIONS`.
        depth: One of `DEPTHS`: how the depth images are stored.

    Raises:
        ConfigurationError: An unknown compression or depth layout (before anything is written).
    """
    if depth not in DEPTHS:
        raise ConfigurationError(f"unknown depth layout {depth!r}; use {' or '.join(DEPTHS)}")
    h5py = library("h5py")
    packed = _filters(compression)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w", libver=LIBVER) as out:
        out.attrs.update(
            {
                "format": FORMAT,
                "format_version": FORMAT_VERSION,
                "palpate": __version__,
                "frame": FRAME,
            }
        )
        data = out.create_group("data")
        data.attrs["total"] = len(rows)
        data.attrs["env_args"] = to_json(env_args(run))
        demo = data.create_group("demo_0")
        _episode_attrs(demo, run, len(rows))
        _steps(demo, rows, packed)
        _observations(demo.create_group("obs"), rows, packed, depth)
        _ragged(demo, rows, packed, depth)
        reference = rows[0].touch.reference
        if reference is not None:
            _reference(demo, reference, packed, depth)
        _truth(demo, run, packed)
        # robomimic's filter keys: which demos make which split.
        out.create_dataset("mask/train", data=np.array([b"demo_0"]))


def _episode_attrs(demo: Any, run: RunDirectory, samples: int) -> None:
    config = run.config
    demo.attrs.update(
        {
            "num_samples": samples,
            "seed": int(config.get("seed", 0)),
            "policy": str(config.get("policy", {}).get("name", "")),
            "run_id": str(config.get("run_id", "")),
            "run_json": to_json(config),
        }
    )


def _dataset(group: Any, name: str, data: np.ndarray, units: str, packed: dict) -> None:
    group.create_dataset(name, data=data, **_whole(data, packed)).attrs["units"] = units


def _whole(data: np.ndarray, packed: dict[str, Any]) -> dict[str, Any]:
    """Filters for a small array: one chunk (at gzip -9), not h5py's tiles.

    A tile is compressed alone and indexed: on a 64-press file the per-press series and the
    truth grids took 87 kB in h5py's tiles at gzip -4, 20 kB as one chunk at -9.
    """
    data = np.asarray(data)
    if data.size <= 1:
        return {}
    if data.nbytes > _WHOLE_BYTES:
        return packed
    return {**_level9(packed), "chunks": data.shape}


def _steps(demo: Any, rows: Sequence[PressRow], packed: dict[str, Any]) -> None:
    """The per-press arrays outside ``obs``: actions, rewards, dones, the bookkeeping."""
    actions = np.array([(row.record.x, row.record.y) for row in rows], dtype=np.float64)
    _dataset(demo, "actions", actions, "mm (x, y) of the press asked for, workspace frame", packed)
    _dataset(demo, "rewards", rewards(rows), "nats: drop in CE (clusters mask)", packed)
    dones = np.zeros(len(rows), dtype=np.uint8)
    dones[-1] = 1
    _dataset(demo, "dones", dones, "1 at the last press", packed)
    columns = scalar_columns(rows)
    strings = h5py_strings()
    for name in ("phase", "chosen_by"):
        demo.create_dataset(name, data=np.array(columns.pop(name), dtype=object), dtype=strings)
    for name, values in columns.items():
        if name not in ("index", "x_mm", "y_mm", "press_depth_mm"):
            _dataset(demo, name, np.asarray(values), _UNITS.get(name, ""), packed)
    meta = np.array([to_json(row.touch.meta) for row in rows], dtype=object)
    demo.create_dataset("meta_json", data=meta, dtype=strings)
    metrics = demo.create_group("metrics")
    metrics.attrs["units"] = "ce_* nats, iou_* and var_* unitless, mse_height mm^2, NaN: unmeasured"
    names = sorted({name for row in rows for name in (row.record.metrics or {})})
    for name in names:
        series = np.array([_metric(row, name) for row in rows], dtype=np.float64)
        metrics.create_dataset(name, data=series, **_whole(series, packed))


def h5py_strings() -> Any:
    """h5py's variable-length UTF-8 string type."""
    return library("h5py").string_dtype("utf-8")


_UNITS = {
    "mm_per_px": "mm per pixel of the depth image",
    "rotation_deg": "degrees, image rotation",
    "theta_length_mm": "mm, the classifier's kernel length after the press",
    "theta_amplitude": "the classifier's kernel amplitude after the press",
    "travel_mm": "mm travelled so far",
    "rig_time_s": "s of rig time so far",
}


def _observations(obs: Any, rows: Sequence[PressRow], packed: dict[str, Any], depth: str) -> None:
    """``obs/<key>``: (T, ...) arrays of what each press sensed."""
    position = np.array([(row.touch.x, row.touch.y) for row in rows], dtype=np.float64)
    _dataset(obs, "position_mm", position, "mm (x, y) of the sensor axis", packed)
    depth_mm = np.array([row.touch.press_depth_mm for row in rows], dtype=np.float64)
    _dataset(obs, "press_depth_mm", depth_mm, "mm below the foam surface", packed)
    felt = np.array([row.touch.observations.felt for row in rows], dtype=np.int64)
    _dataset(obs, "clusters", felt, "clusters perception detected", packed)
    if all(row.touch.depth is not None for row in rows):
        shape = np.asarray(rows[0].touch.depth).shape
        chunks = (1, *shape)  # one press per chunk: a reader of one press reads one
        if depth == "mm":
            _depth_mm(obs, rows, chunks, packed)
        else:
            _depth_residual(obs, rows, chunks, packed)
        _valid(obs, rows, chunks, packed)


def _valid(obs: Any, rows: Sequence[PressRow], chunks: tuple[int, ...], packed: dict) -> None:
    """``obs/valid`` (T, H, W) bool; the mask once, and ``obs/valid`` a view of it, if one.

    A sensor's valid mask is the same every press: stored once, with ``obs/valid`` an HDF5
    virtual dataset mapping every press to it (any HDF5 reader since 1.10 reads it as the
    stack, no plugin), it takes 2 kB rather than 4 kB a press.
    """
    first = np.asarray(rows[0].touch.valid, dtype=bool)
    units = "bool, pixels the sensor measured"
    if all(np.array_equal(np.asarray(row.touch.valid, dtype=bool), first) for row in rows):
        h5py = library("h5py")
        once = obs.create_dataset(VALID_ONCE, data=first, chunks=first.shape, **_level9(packed))
        once.attrs["units"] = f"{units}, the same every press (obs/valid maps every press here)"
        layout = h5py.VirtualLayout(shape=(len(rows), *first.shape), dtype=bool)
        source = h5py.VirtualSource(".", once.name, shape=first.shape)  # ".": this file
        for t in range(len(rows)):
            layout[t] = source
        valid = obs.create_virtual_dataset("valid", layout)
    else:
        valid = obs.create_dataset(
            "valid", shape=(len(rows), *first.shape), dtype=bool, chunks=chunks, **packed
        )
        for t, row in enumerate(rows):
            valid[t] = row.touch.valid
    valid.attrs["units"] = units


def _depth_mm(obs: Any, rows: Sequence[PressRow], chunks: tuple[int, ...], packed: dict) -> None:
    stack = obs.create_dataset(
        "depth_mm", shape=(len(rows), *chunks[1:]), dtype=np.float32, chunks=chunks, **packed
    )
    for t, row in enumerate(rows):
        stack[t] = row.touch.depth
    stack.attrs["units"] = "mm, float32 as recorded (bit for bit)"


def _depth_residual(
    obs: Any, rows: Sequence[PressRow], chunks: tuple[int, ...], packed: dict
) -> None:
    """``obs/depth_residual`` (T, H, W) uint32 and ``obs/depth_kind`` (T,) (`export_depth`)."""
    shape = (len(rows), *chunks[1:])
    filters = _residual_filters(packed)
    stack = obs.create_dataset(
        "depth_residual", shape=shape, dtype=np.uint32, chunks=chunks, **filters
    )
    # Against the one reference the file holds (the first press's), whatever each press's is:
    # the bits kind is exact against any reference, so the file decodes by itself.
    reference = rows[0].touch.reference
    if reference is None:
        raise DataError("the presses have depth images but no reference image to code them by")
    kinds, zeros = [], []
    for t, row in enumerate(rows):
        kind, stack[t], where = encode_residual(np.asarray(row.touch.depth), reference)
        kinds.append(kind)
        zeros.append(np.stack([np.full_like(where, t), where], axis=1))
    stack.attrs.update(
        {
            "units": "zigzagged second differences (rows, then columns) of each press's exact "
            "integer depth field; obs/depth_kind says which field; the float32 depth_mm, bit for "
            "bit, is palpate.explore.runs.export_hdf5.read_depth_mm(demo) or the recipe in decode",
            "decode": DECODE,
            "step_mm": np.float32(STEP_MM),
            "reference": REFERENCE_RESIDUAL,
            "bits_presses": kinds.count("bits"),
        }
    )
    pixels = np.concatenate(zeros).reshape(-1, 2)
    _dataset(obs, NEGATIVE_ZEROS, pixels, _NEGATIVE_ZEROS_UNITS, packed)
    strings = h5py_strings()
    kind = obs.create_dataset("depth_kind", data=np.array(kinds, dtype=object), dtype=strings)
    kind.attrs["units"] = (
        "steps: STEP_MM steps against the reference; absolute: STEP_MM steps; bits: float32 bit "
        "patterns against the reference's (an image with no exact step field, always exact)"
    )


def _reference(demo: Any, reference: np.ndarray, packed: dict[str, Any], depth: str) -> None:
    """The reference image once: float32, or (``residual``) coded against zeros as depth is."""
    units = "the sensor's depth with nothing pressed, once per run"
    if depth == "mm":
        demo.create_dataset("reference_depth_mm", data=reference, **packed)
        demo["reference_depth_mm"].attrs["units"] = f"mm; {units}"
        return
    kind, code, zeros = encode_residual(reference, np.zeros_like(reference))
    # One chunk: the residual compresses better whole than in h5py's (80, 80) tiles.
    filters = {**_residual_filters(packed), "chunks": code.shape}
    image = demo.create_dataset(REFERENCE_RESIDUAL, data=code, **filters)
    image.attrs.update(
        {
            "kind": kind,
            "negative_zeros": zeros,  # flat indices, as obs/depth_negative_zeros's second column
            "units": f"{units}, coded as obs/depth_residual against a zero image (read it with "
            "read_reference_mm, or the decode recipe there with reference_depth_mm = 0)",
        }
    )


def _residual_filters(packed: dict[str, Any]) -> dict[str, Any]:
    # gzip -9: 5 % smaller than -4 on the residuals, at 0.3 s an image (BENCHMARKS.md 4).
    return _level9(packed)


def _level9(packed: dict[str, Any]) -> dict[str, Any]:
    return (
        {**packed, "compression_opts": GZIP_RESIDUAL_LEVEL}
        if packed.get("compression") == "gzip"
        else packed
    )


def read_reference_mm(demo: Any) -> np.ndarray:
    """The float32 reference image (mm) of an exported demo group, bit for bit.

    Raises:
        DataError: The group holds no reference image.
    """
    if "reference_depth_mm" in demo:
        return np.asarray(demo["reference_depth_mm"][()])
    if REFERENCE_RESIDUAL not in demo:
        raise DataError(f"{demo.name} holds no reference image (the run kept no images)")
    image = demo[REFERENCE_RESIDUAL]
    code = np.asarray(image[()])
    zeros = np.asarray(image.attrs.get("negative_zeros", []), dtype=np.int64)
    kind = _text(image.attrs["kind"])
    return decode_residual(kind, code, np.zeros(code.shape, np.float32), zeros)


def read_depth_mm(demo: Any, index: int | slice = slice(None)) -> np.ndarray:
    """The float32 depth images (mm) of an exported demo group, bit for bit as recorded.

    Args:
        demo: The h5py group ``data/demo_0`` (or any demo) of a palpate export.
        index: Which presses (an int gives one (H, W) image, a slice a (T, H, W) stack).

    Raises:
        DataError: The group holds no depth images.
    """
    obs = demo["obs"]
    if "depth_mm" in obs:
        return np.asarray(obs["depth_mm"][index])
    if "depth_residual" not in obs:
        raise DataError(f"{demo.name} holds no depth images (the run kept none)")
    reference = read_reference_mm(demo)
    codes, kinds = obs["depth_residual"][index], obs["depth_kind"][index]
    # Files written before the -0.0 pixels were named hold none (their fields are bits there).
    zeros = np.asarray(obs[NEGATIVE_ZEROS][()] if NEGATIVE_ZEROS in obs else np.zeros((0, 2)))
    zeros = zeros.astype(np.int64).reshape(-1, 2)
    presses = range(obs["depth_kind"].shape[0])
    if isinstance(index, int):
        press = presses[index]
        return decode_residual(_text(kinds), codes, reference, zeros[zeros[:, 0] == press, 1])
    images = [
        decode_residual(_text(k), c, reference, zeros[zeros[:, 0] == press, 1])
        for press, k, c in zip(presses[index], kinds, codes, strict=True)
    ]
    return np.stack(images) if images else np.zeros((0, *reference.shape), np.float32)


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _ragged(demo: Any, rows: Sequence[PressRow], packed: dict[str, Any], depth: str) -> None:
    """Training points and point clouds: one array each, with the press each row belongs to."""
    training = demo.create_group("training")
    xy = [row.touch.observations.xy for row in rows]
    labels = [row.touch.observations.labels for row in rows]
    counts = np.array([len(a) for a in xy], dtype=np.int64)
    _dataset(training, "xy_mm", np.concatenate(xy).reshape(-1, 2), "mm (x, y)", packed)
    _dataset(training, "labels", np.concatenate(labels), "1 felt, 0 nothing", packed)
    _dataset(training, "press", np.repeat(np.arange(len(rows)), counts), "press index", packed)
    cloud = demo.create_group("cloud")
    clouds = [np.asarray(row.touch.cloud, dtype=np.float32).reshape(-1, 3) for row in rows]
    sizes = np.array([len(c) for c in clouds], dtype=np.int64)
    points = np.concatenate(clouds)
    if depth == "mm":
        # h5py's tiles, not one chunk: shuffle across the interleaved columns packs worse.
        stored = cloud.create_dataset("points_mm", data=points, **(packed if len(points) else {}))
        stored.attrs["units"] = "mm (x, y, deformation)"
    else:
        code = encode_points_residual(points)
        # One column a chunk: x, y on the pixel grid leave near-zero residuals, the deformation not.
        column = (min(len(code), _COLUMN_ROWS), 1)
        kwargs = {**_residual_filters(packed), "chunks": column} if len(code) > 1 else {}
        stored = cloud.create_dataset("points_residual", data=code, **kwargs)
        stored.attrs.update(
            {
                "units": "points_mm (mm: x, y, deformation), coded: read_points_mm or decode",
                "decode": DECODE_POINTS,
            }
        )
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    _dataset(cloud, "offsets", offsets, "press t is points_mm[offsets[t]:offsets[t+1]]", packed)


def read_points_mm(demo: Any) -> np.ndarray:
    """Every press's point cloud, (N, 3) float32 mm, bit for bit (``cloud/offsets`` splits it)."""
    cloud = demo["cloud"]
    if "points_mm" in cloud:
        return np.asarray(cloud["points_mm"][()])
    return decode_points_residual(np.asarray(cloud["points_residual"][()]))


def _truth(demo: Any, run: RunDirectory, packed: dict[str, Any]) -> None:
    truth = run.read_truth()
    if truth is None:
        return
    grid = demo.create_group("truth")
    grid.attrs["units"] = "xs, ys and height in mm; masks bool, indexed [iy, ix]"
    for name in ("beads", "clusters", "height"):
        array = getattr(truth, name)
        grid.create_dataset(name, data=array, **_whole(array, packed))
    grid.create_dataset("xs", data=truth.grid.xs).attrs["units"] = "mm"
    grid.create_dataset("ys", data=truth.grid.ys).attrs["units"] = "mm"
