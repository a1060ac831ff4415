"""A run as a LeRobot v3.0 dataset: ``meta/`` (info, stats, tasks, episodes) and one Parquet file.

One frame per press: ``action`` (where it pressed), ``observation.state``, ``observation.depth``
as fixed-size float32 arrays, reward and done; features in Hugging Face ``Features`` terms.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from palpate import __version__
from palpate.explore.runs.export_hdf5 import rewards
from palpate.explore.runs.export_rows import PressRow, library, scalar_columns
from palpate.explore.runs.journal import RunDirectory, to_json

__all__ = ["CODEBASE_VERSION", "DATA_PATH", "FPS", "TASK", "features", "write_lerobot"]

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
# Presses are events, not a clock: one frame per press, and the rig's own time in rig_time_s.
FPS = 1
TASK = "press the foam and map the beads hidden under it"
ROWS_PER_GROUP = (
    8  # Parquet row groups of 8 depth images (13 MB raw): a reader's memory stays small
)


def features(rows: Sequence[PressRow]) -> dict[str, dict[str, Any]]:
    """``info.json``'s features: dtype, shape and names of every column."""
    out: dict[str, dict[str, Any]] = {
        "action": _spec("float64", (2,), ["x_mm", "y_mm"]),
        "observation.state": _spec("float64", (3,), ["x_mm", "y_mm", "press_depth_mm"]),
    }
    if _images(rows):
        shape = tuple(np.asarray(rows[0].touch.depth).shape)
        out["observation.depth"] = _spec("float32", shape, ["height", "width"])
        out["observation.valid"] = _spec("bool", shape, ["height", "width"])
    out |= {
        "observation.clusters": _spec("int64", (1,)),
        "next.reward": _spec("float64", (1,)),
        "next.done": _spec("bool", (1,)),
        "phase": _spec("string", (1,)),
        "chosen_by": _spec("string", (1,)),
        "theta": _spec("float64", (2,), ["length_mm", "amplitude"]),
        "travel_mm": _spec("float64", (1,)),
        "rig_time_s": _spec("float64", (1,)),
    }
    for name in _metric_names(rows):
        out[f"metrics.{name}"] = _spec("float64", (1,))
    out |= {
        "timestamp": _spec("float32", (1,)),
        "frame_index": _spec("int64", (1,)),
        "episode_index": _spec("int64", (1,)),
        "index": _spec("int64", (1,)),
        "task_index": _spec("int64", (1,)),
    }
    return out


def _spec(dtype: str, shape: tuple[int, ...], names: list[str] | None = None) -> dict[str, Any]:
    return {"dtype": dtype, "shape": list(shape), "names": names}


def _images(rows: Sequence[PressRow]) -> bool:
    return all(row.touch.depth is not None and row.touch.valid is not None for row in rows)


def _metric_names(rows: Sequence[PressRow]) -> list[str]:
    return sorted({name for row in rows for name in (row.record.metrics or {})})


def _columns(rows: Sequence[PressRow]) -> dict[str, np.ndarray]:
    """Every feature's values, (T, *shape) arrays (scalars as (T,))."""
    scalars = scalar_columns(rows)
    t = len(rows)
    columns: dict[str, np.ndarray] = {
        "action": np.array([(r.record.x, r.record.y) for r in rows], dtype=np.float64),
        "observation.state": np.array(
            [(r.touch.x, r.touch.y, r.touch.press_depth_mm) for r in rows], dtype=np.float64
        ),
    }
    if _images(rows):
        columns["observation.depth"] = np.stack([np.asarray(r.touch.depth) for r in rows])
        columns["observation.valid"] = np.stack([np.asarray(r.touch.valid) for r in rows])
    done = np.zeros(t, dtype=bool)
    done[-1] = True
    columns |= {
        "observation.clusters": np.array([r.touch.observations.felt for r in rows], np.int64),
        "next.reward": rewards(rows),
        "next.done": done,
        "phase": np.array(scalars["phase"], dtype=object),
        "chosen_by": np.array(scalars["chosen_by"], dtype=object),
        "theta": np.array([r.record.theta for r in rows], dtype=np.float64),
        "travel_mm": np.array(scalars["travel_mm"], dtype=np.float64),
        "rig_time_s": np.array(scalars["rig_time_s"], dtype=np.float64),
    }
    for name in _metric_names(rows):
        values = [(r.record.metrics or {}).get(name) for r in rows]
        columns[f"metrics.{name}"] = np.array(
            [math.nan if v is None else v for v in values], dtype=np.float64
        )
    frames = np.arange(t, dtype=np.int64)
    columns |= {
        "timestamp": (frames / FPS).astype(np.float32),
        "frame_index": frames,
        "episode_index": np.zeros(t, dtype=np.int64),
        "index": frames,
        "task_index": np.zeros(t, dtype=np.int64),
    }
    return columns


def _arrow(pa: Any, values: np.ndarray, spec: dict[str, Any]) -> Any:
    """``values`` as an Arrow column: scalars plain, arrays as fixed-size lists (no offsets)."""
    if spec["dtype"] == "string":
        return pa.array(list(values), type=pa.string())
    shape = spec["shape"]
    if shape == [1]:
        return pa.array(values)
    array = pa.array(np.ascontiguousarray(values).reshape(-1))
    for size in reversed(shape):
        array = pa.FixedSizeListArray.from_arrays(array, size)
    return array


def _card_features(spec: dict[str, dict[str, Any]]) -> str:
    """The dataset card's ``features:`` in the Hub's YAML (what ``datasets`` rebuilds)."""
    lines = []
    for name, feature in spec.items():
        dtype, shape = feature["dtype"], feature["shape"]
        lines.append(f"  - name: {name}")
        if shape == [1]:
            lines.append(f"    dtype: {dtype}")
        elif len(shape) == 1:
            lines += [f"    sequence: {dtype}", f"    length: {shape[0]}"]
        else:
            lines += [
                "    dtype:",
                f"      array{len(shape)}_d:",
                f"        shape: {json.dumps(shape)}",
                f"        dtype: {dtype}",
            ]
    return "\n".join(lines)


_REDUCTIONS = (("min", np.min), ("max", np.max), ("mean", np.mean), ("std", np.std))


def _stats(values: np.ndarray, spec: dict[str, Any]) -> dict[str, list[Any]] | None:
    """min, max, mean, std and count per element, over every pixel for an image (shape (1,)).

    NaN (a metric not measured at a press) is left out; a statistic of nothing is null.
    """
    if spec["dtype"] == "string":
        return None
    data = np.asarray(values, dtype=np.float64)
    # An image gets one number per statistic, as LeRobot keeps one per colour channel.
    data = data.reshape(-1, 1) if data.ndim > 2 else data.reshape(len(data), -1)
    out: dict[str, list[Any]] = {name: [] for name, _ in _REDUCTIONS}
    for column in data.T:
        finite = column[~np.isnan(column)]
        for name, reduce in _REDUCTIONS:
            out[name].append(float(reduce(finite)) if finite.size else None)
    out["count"] = [len(values)]
    return out


def write_lerobot(run: RunDirectory, rows: Sequence[PressRow], folder: Path) -> None:
    """Write ``rows`` of ``run`` as a LeRobot v3.0 dataset in ``folder`` (one episode)."""
    pa = library("pyarrow")
    parquet = library("pyarrow.parquet")
    spec = features(rows)
    columns = _columns(rows)
    table = pa.table({name: _arrow(pa, columns[name], spec[name]) for name in spec})
    data = folder / DATA_PATH.format(chunk_index=0, file_index=0)
    data.parent.mkdir(parents=True)
    # Byte-stream split is Parquet's shuffle: the depth images pack as HDF5's gzip+shuffle
    # does (0.74 MB a press against 1.07 without); floats get no dictionary, strings do.
    strings = [name for name, f in spec.items() if f["dtype"] == "string"]
    floats = [
        name + ".list.element" * (len(f["shape"]) if f["shape"] != [1] else 0)
        for name, f in spec.items()
        if f["dtype"] in ("float32", "float64")
    ]
    parquet.write_table(
        table,
        data,
        compression="zstd",
        row_group_size=ROWS_PER_GROUP,
        use_byte_stream_split=floats,
        use_dictionary=strings,
    )
    meta = folder / "meta"
    meta.mkdir()
    stats = {name: s for name in spec if (s := _stats(columns[name], spec[name])) is not None}
    (meta / "stats.json").write_text(json.dumps(stats, indent=1) + "\n")
    _write_episodes(pa, parquet, meta, len(rows), stats)
    _write_tasks(pa, parquet, meta)
    info = _info(run, spec, len(rows))
    (meta / "info.json").write_text(json.dumps(info, indent=4) + "\n")
    _write_extras(run, rows, meta / "palpate")
    (folder / "README.md").write_text(_card(run, spec, len(rows)))


def _info(run: RunDirectory, spec: dict[str, dict[str, Any]], frames: int) -> dict[str, Any]:
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": str(run.config.get("rig", {}).get("rig", "palpate")),
        "total_episodes": 1,
        "total_frames": frames,
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": FPS,
        "splits": {"train": "0:1"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": spec,
    }


def _write_episodes(
    pa: Any, parquet: Any, meta: Path, frames: int, stats: dict[str, dict[str, list[Any]]]
) -> None:
    """``meta/episodes``: where the episode's frames are, its task and its statistics."""
    row: dict[str, Any] = {
        "episode_index": 0,
        "tasks": [TASK],
        "length": frames,
        "data/chunk_index": 0,
        "data/file_index": 0,
        "dataset_from_index": 0,
        "dataset_to_index": frames,
        "meta/episodes/chunk_index": 0,
        "meta/episodes/file_index": 0,
    }
    for name, values in stats.items():
        for stat, numbers in values.items():
            row[f"stats/{name}/{stat}"] = numbers
    table = pa.Table.from_pylist([row])
    path = meta.parent / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True)
    parquet.write_table(table, path)


def _write_tasks(pa: Any, parquet: Any, meta: Path) -> None:
    """``meta/tasks.parquet``: the task's text as the (pandas) index, its ``task_index``."""
    table = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([TASK])})
    pandas = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": "task",
                "field_name": "task",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    parquet.write_table(
        table.replace_schema_metadata({"pandas": json.dumps(pandas)}), meta / "tasks.parquet"
    )


def _write_extras(run: RunDirectory, rows: Sequence[PressRow], folder: Path) -> None:
    """What LeRobot has no place for: the reference image (once) and the run's options."""
    folder.mkdir(parents=True)
    reference = rows[0].touch.reference
    if reference is not None:
        np.save(folder / "reference_depth_mm.npy", np.asarray(reference))
    (folder / "run.json").write_text(to_json(run.config) + "\n")


def _card(run: RunDirectory, spec: dict[str, dict[str, Any]], presses: int) -> str:
    """The dataset card the Hub and ``datasets.load_dataset`` read: YAML, then prose."""
    policy = run.config.get("policy", {}).get("name", "")
    return (
        "---\nconfigs:\n- config_name: default\n  data_files:\n  - split: train\n"
        "    path: data/*/*.parquet\ndataset_info:\n  features:\n"
        f"{_card_features(spec)}\ntags:\n- LeRobot\n- tactile\n---\n\n"
        f"# palpate run ({policy}, seed {run.config.get('seed')})\n\n"
        f"A LeRobot {CODEBASE_VERSION} dataset of one episode, {presses} frames, one per press "
        f"(fps {FPS} is a count, not a clock: `rig_time_s` is the rig's time). `action` is the "
        "press asked for (mm), `observation.state` where the sensor pressed and how deep, "
        "`observation.depth` the sensor's depth image (mm, float32 as recorded), "
        "`observation.valid` its measured pixels, `next.reward` the drop in cross-entropy of the "
        "map (nats), `metrics.*` the map's metrics after the press (NaN where not measured). "
        "The reference depth image is `meta/palpate/reference_depth_mm.npy` and the run's "
        f"options `meta/palpate/run.json`. Exported by palpate {__version__}.\n"
    )
