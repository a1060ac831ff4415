"""Exports of a run directory for other tools: an HDF5 file, or a Hugging Face-style dataset.

HDF5 through h5py (one group per press: depth image, pose, labels, metrics; units as attributes);
Parquet through pyarrow (one row per press, the layout the `datasets` library loads). Both are the
optional extra ``[export]`` and are imported only here, when an export is asked for.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from palpate import __version__
from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.runs.journal import RecordedTouch, RunDirectory, to_json
from palpate.explore.runs.results import StepRecord

__all__ = ["FORMATS", "INSTALL_HINT", "PressRow", "export_run", "press_rows"]

FORMATS = ("hdf5", "parquet")
INSTALL_HINT = "exports need h5py and pyarrow: pip install 'palpate[export]'"
EXPORT_FORMAT = "palpate-export"


@dataclass(frozen=True, eq=False)
class PressRow:
    """One press as exported: the recorded touch, its step record, and who chose it."""

    touch: RecordedTouch
    record: StepRecord
    by: str


def press_rows(run: RunDirectory) -> list[PressRow]:
    """Every press with both a readable touch and a step record, in order.

    Raises:
        DataError: A press in the middle is missing or damaged while later ones are recorded
            (exporting the presses before it would drop the rest without a word).
    """
    log = run.read_steps()
    if log.damaged_line is not None:
        raise DataError(
            f"{run.steps_path}:{log.damaged_line}: {log.reason}; nothing exported (resume the "
            "run to measure the presses again)"
        )
    raw = log.records
    decisions = {int(d["index"]): str(d.get("by", "operator")) for d in run.read_decisions()}
    readable = run.readable_touches(images=bool(run.stores_images()))
    if after := run.touches_after(readable):
        raise DataError(
            f"{_unreadable(run, readable)}, and {len(after)} presses are "
            f"recorded after it; nothing exported (resume the run with --repress to press them "
            "again, or export a copy without the presses after the gap)"
        )
    _refuse_partial(run, raw, readable)
    records = [StepRecord.from_json(r) for r in raw]
    return [
        PressRow(run.read_touch(i), records[i], decisions.get(i, "policy")) for i in range(readable)
    ]


def _unreadable(run: RunDirectory, index: int) -> str:
    """``touches/00003.npz is missing or damaged``, with why when it is there but unreadable."""
    path = run.touch_path(index)
    try:
        if path.is_file():
            run.read_touch(index, images=bool(run.stores_images()))
    except DataError as error:  # its reason may name another file (a missing reference.npz)
        return f"{path} is missing or damaged ({error})"
    return f"{path} is missing or damaged"


def _refuse_partial(run: RunDirectory, records: list[dict[str, Any]], readable: int) -> None:
    """Refuse a run whose records, touches and ground truth do not all agree (none exported).

    Raises:
        DataError: Naming the file: a record that is not its press's, a press without a record
            or a damaged last touch, a ground truth run.json records but not on disk.
    """
    belong, why = run.consistent_steps(records)
    if belong < len(records):
        raise DataError(f"{why}; nothing exported (resume the run to measure it again)")
    if readable < run.touch_count():
        raise DataError(
            f"{_unreadable(run, readable)}; nothing exported (resume the run to press it again)"
        )
    if len(records) < readable:
        raise DataError(
            f"{run.steps_path}: {readable - len(records)} of {readable} presses have no record; "
            "nothing exported (resume the run to measure them again)"
        )
    if run.config.get("ground_truth") and not (run.path / "truth.npz").is_file():
        raise DataError(
            f"{run.path / 'truth.npz'} is missing (run.json records a ground truth); nothing "
            "exported (resume the run to write it again)"
        )


def export_run(run_dir: str | Path, out: str | Path, fmt: str) -> Path:
    """Export ``run_dir`` to ``out`` as ``hdf5`` (a file) or ``parquet`` (a dataset directory).

    Raises:
        ConfigurationError: An unknown format, the library is missing, or ``out`` exists.
        DataError: ``run_dir`` is not a run directory, or holds no press.
    """
    if fmt not in FORMATS:
        raise ConfigurationError(f"unknown export format {fmt!r}; use {' or '.join(FORMATS)}")
    out = Path(out)
    if out.exists():
        raise ConfigurationError(f"{out} already exists; choose another path")
    run = RunDirectory.open(run_dir)
    rows = press_rows(run)
    if not rows:
        raise DataError(f"{run.path} holds no recorded press to export")
    if fmt == "hdf5":
        _write_hdf5(run, rows, out)
    else:
        _write_parquet(run, rows, out)
    return out


# ---------------------------------------------------------------------- HDF5


def _write_hdf5(run: RunDirectory, rows: list[PressRow], path: Path) -> None:
    h5py = _library("h5py")
    packed = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as out:
        out.attrs.update(
            {
                "format": EXPORT_FORMAT,
                "palpate": __version__,
                "run_json": to_json(run.config),
                "seed": int(run.config.get("seed", 0)),
                "policy": str(run.config.get("policy", {}).get("name", "")),
                "presses": len(rows),
                "frame": "workspace: origin at the plate's corner, x long side, y short side, mm",
            }
        )
        for row in rows:
            group = out.create_group(f"presses/{row.record.index:05d}")
            _press_group(group, row, packed)
        truth = run.read_truth()
        if truth is not None:
            grid = out.create_group("truth")
            grid.attrs["units"] = "xs, ys and height in mm; masks bool, indexed [iy, ix]"
            for name in ("beads", "clusters", "height"):
                grid.create_dataset(name, data=getattr(truth, name), **packed)
            grid.create_dataset("xs", data=truth.grid.xs).attrs["units"] = "mm"
            grid.create_dataset("ys", data=truth.grid.ys).attrs["units"] = "mm"


def _scalars(row: PressRow) -> dict[str, Any]:
    """A press's scalar fields, units in their names (both exports' columns)."""
    touch, record = row.touch, row.record
    return {
        "index": record.index,
        "phase": record.phase,
        "chosen_by": row.by,
        "x_mm": touch.x,
        "y_mm": touch.y,
        "press_depth_mm": touch.press_depth_mm,
        "mm_per_px": touch.mm_per_px,
        "rotation_deg": touch.rotation_deg,
        "theta_length_mm": record.theta[0],
        "theta_amplitude": record.theta[1],
    }


def _press_group(group: Any, row: PressRow, packed: dict[str, Any]) -> None:
    touch, record = row.touch, row.record
    group.attrs.update(
        _scalars(row)
        | {
            "travel_mm": record.travel_mm,
            "rig_time_s": record.rig_time_s,
            "meta_json": to_json(touch.meta),
        }
    )
    pose = group.create_dataset("position", data=np.array([touch.x, touch.y]))
    pose.attrs["units"] = "mm (x, y), sensor axis in the workspace"
    points = group.create_dataset("observations", data=touch.observations.xy)
    points.attrs["units"] = "mm (x, y) of each training point"
    labels = group.create_dataset("labels", data=touch.observations.labels)
    labels.attrs["units"] = "1 where an object was felt, 0 where nothing was"
    cloud = group.create_dataset("cloud", data=touch.cloud, **packed)
    cloud.attrs["units"] = "mm (x, y, deformation height) of each pixel above eps"
    if touch.depth is not None:
        group.create_dataset("depth", data=touch.depth, **packed).attrs["units"] = "mm"
        group.create_dataset("reference", data=touch.reference, **packed).attrs["units"] = "mm"
        group.create_dataset("valid", data=touch.valid, **packed).attrs["units"] = "bool mask"
    metrics = group.create_group("metrics")
    metrics.attrs["units"] = "ce_* nats, iou_* and var_* unitless, mse_height mm^2, travel mm"
    for name, value in (record.metrics or {}).items():
        metrics.attrs[name] = float(value)


# ---------------------------------------------------------------------- Parquet


def _write_parquet(run: RunDirectory, rows: list[PressRow], folder: Path) -> None:
    pa = _library("pyarrow")
    parquet = _library("pyarrow.parquet")
    metric_names = sorted({name for row in rows for name in (row.record.metrics or {})})
    columns: dict[str, list[Any]] = {name: [] for name in _SCALARS}
    columns |= {f"metric_{name}": [] for name in metric_names}
    columns |= {"observations_mm": [], "labels": [], "depth_mm": [], "valid": []}
    for row in rows:
        touch, record = row.touch, row.record
        values = _scalars(row)
        for name, value in values.items():
            columns[name].append(value)
        for name in metric_names:
            columns[f"metric_{name}"].append((record.metrics or {}).get(name))
        columns["observations_mm"].append(touch.observations.xy.tolist())
        columns["labels"].append(touch.observations.labels.tolist())
        columns["depth_mm"].append(None if touch.depth is None else touch.depth.tolist())
        columns["valid"].append(None if touch.valid is None else touch.valid.tolist())
    types = {name: kind(pa) for name, kind in _SCALARS.items()}
    types |= {f"metric_{name}": pa.float64() for name in metric_names}
    types["observations_mm"] = pa.list_(pa.list_(pa.float64(), 2))
    types["labels"] = pa.list_(pa.int64())
    types["depth_mm"] = pa.list_(pa.list_(pa.float32()))
    types["valid"] = pa.list_(pa.list_(pa.bool_()))
    table = pa.table({name: pa.array(columns[name], type=types[name]) for name in columns})
    table = table.replace_schema_metadata({"palpate": __version__, "run_json": to_json(run.config)})
    data = folder / "data"
    data.mkdir(parents=True)
    parquet.write_table(table, data / "train-00000-of-00001.parquet", compression="zstd")
    (folder / "README.md").write_text(_dataset_card(run, table, len(rows)))


def _dataset_card(run: RunDirectory, table: Any, presses: int) -> str:
    """The dataset card the Hub and `datasets.load_dataset` read: YAML config, then prose."""
    policy = run.config.get("policy", {}).get("name", "")
    features = "\n".join(
        f"    - name: {field.name}\n      dtype: {field.type}" for field in table.schema
    )
    return (
        "---\nconfigs:\n- config_name: default\n  data_files:\n  - split: train\n"
        "    path: data/train-*.parquet\ndataset_info:\n  features:\n"
        f"{features}\n---\n\n# palpate run ({policy}, seed {run.config.get('seed')})\n\n"
        f"{presses} presses of one exploration-and-mapping episode, one row per press: where "
        "(x_mm, y_mm), the phase, who chose it, the depth image (mm) and valid mask, the training "
        "points and labels perception gave, the classifier's theta and the metrics after the "
        "press (NaN-free; null where not measured). Lengths are mm; `run_json` in the schema "
        f"metadata is the run's configuration. Exported by palpate {__version__}.\n"
    )


_SCALARS: dict[str, Any] = {
    "index": lambda pa: pa.int64(),
    "phase": lambda pa: pa.string(),
    "chosen_by": lambda pa: pa.string(),
    "x_mm": lambda pa: pa.float64(),
    "y_mm": lambda pa: pa.float64(),
    "press_depth_mm": lambda pa: pa.float64(),
    "mm_per_px": lambda pa: pa.float64(),
    "rotation_deg": lambda pa: pa.float64(),
    "theta_length_mm": lambda pa: pa.float64(),
    "theta_amplitude": lambda pa: pa.float64(),
}


def _library(name: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError:
        raise ConfigurationError(INSTALL_HINT) from None
