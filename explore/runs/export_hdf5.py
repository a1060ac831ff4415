"""A run as an HDF5 file in robomimic's layout: ``data/demo_0`` with (T, ...) arrays in time.

Observations under ``obs/``, ``actions`` (T, 2), ``rewards``, ``dones``, the run's options and the
environment's arguments as JSON attributes, the reference image once; chunked and compressed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from palpate import __version__
from palpate.explore.errors import ConfigurationError
from palpate.explore.runs.export_rows import PressRow, library, scalar_columns
from palpate.explore.runs.journal import RunDirectory, to_json

__all__ = ["COMPRESSIONS", "FORMAT", "NO_DATA_CE", "write_hdf5"]

FORMAT = "palpate-robomimic"
COMPRESSIONS = ("gzip", "lzf", "blosc2-zstd")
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
    run: RunDirectory, rows: Sequence[PressRow], path: Path, compression: str = "gzip"
) -> None:
    """Write ``rows`` of ``run`` to ``path`` (see the module docstring for the layout)."""
    h5py = library("h5py")
    packed = _filters(compression)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as out:
        out.attrs.update(
            {"format": FORMAT, "format_version": 1, "palpate": __version__, "frame": FRAME}
        )
        data = out.create_group("data")
        data.attrs["total"] = len(rows)
        data.attrs["env_args"] = to_json(env_args(run))
        demo = data.create_group("demo_0")
        _episode_attrs(demo, run, len(rows))
        _steps(demo, rows, packed)
        _observations(demo.create_group("obs"), rows, packed)
        _ragged(demo, rows, packed)
        reference = rows[0].touch.reference
        if reference is not None:
            image = demo.create_dataset("reference_depth_mm", data=reference, **packed)
            image.attrs["units"] = "mm; the sensor's depth with nothing pressed, once per run"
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
    kwargs = packed if np.asarray(data).size > 1 else {}
    group.create_dataset(name, data=data, **kwargs).attrs["units"] = units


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
        metrics.create_dataset(name, data=series)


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


def _observations(obs: Any, rows: Sequence[PressRow], packed: dict[str, Any]) -> None:
    """``obs/<key>``: (T, ...) arrays of what each press sensed."""
    position = np.array([(row.touch.x, row.touch.y) for row in rows], dtype=np.float64)
    _dataset(obs, "position_mm", position, "mm (x, y) of the sensor axis", packed)
    depth_mm = np.array([row.touch.press_depth_mm for row in rows], dtype=np.float64)
    _dataset(obs, "press_depth_mm", depth_mm, "mm below the foam surface", packed)
    felt = np.array([row.touch.observations.felt for row in rows], dtype=np.int64)
    _dataset(obs, "clusters", felt, "clusters perception detected", packed)
    if all(row.touch.depth is not None for row in rows):
        images = [row.touch.depth for row in rows]
        first = np.asarray(images[0])
        chunks = (1, *first.shape)  # one press per chunk: a reader of one press reads one
        stack = obs.create_dataset(
            "depth_mm", shape=(len(rows), *first.shape), dtype=np.float32, chunks=chunks, **packed
        )
        valid = obs.create_dataset(
            "valid", shape=(len(rows), *first.shape), dtype=bool, chunks=chunks, **packed
        )
        for t, row in enumerate(rows):
            stack[t] = row.touch.depth
            valid[t] = row.touch.valid
        stack.attrs["units"] = "mm, float32 as recorded (bit for bit)"
        valid.attrs["units"] = "bool, pixels the sensor measured"


def _ragged(demo: Any, rows: Sequence[PressRow], packed: dict[str, Any]) -> None:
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
    _dataset(cloud, "points_mm", np.concatenate(clouds), "mm (x, y, deformation)", packed)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    _dataset(cloud, "offsets", offsets, "press t is points_mm[offsets[t]:offsets[t+1]]", packed)


def _truth(demo: Any, run: RunDirectory, packed: dict[str, Any]) -> None:
    truth = run.read_truth()
    if truth is None:
        return
    grid = demo.create_group("truth")
    grid.attrs["units"] = "xs, ys and height in mm; masks bool, indexed [iy, ix]"
    for name in ("beads", "clusters", "height"):
        grid.create_dataset(name, data=getattr(truth, name), **packed)
    grid.create_dataset("xs", data=truth.grid.xs).attrs["units"] = "mm"
    grid.create_dataset("ys", data=truth.grid.ys).attrs["units"] = "mm"
