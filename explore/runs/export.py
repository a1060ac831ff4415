"""Exports of a run directory for other tools: an HDF5 file, or a Hugging Face-style dataset.

HDF5 through h5py (one group per press: depth image, pose, labels, metrics; units as attributes);
Parquet through pyarrow (one row per press, the layout the `datasets` library loads). Both are the
optional extra ``[export]`` and are imported only here, when an export is asked for.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from palpate import __version__
from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.runs.export_hdf5 import COMPRESSIONS, write_hdf5
from palpate.explore.runs.export_rows import (
    INSTALL_HINT,
    PressRow,
    library,
    press_rows,
    scalar_columns,
)
from palpate.explore.runs.journal import RunDirectory, to_json

__all__ = ["COMPRESSIONS", "FORMATS", "INSTALL_HINT", "export_run"]

FORMATS = ("hdf5", "parquet")


def export_run(run_dir: str | Path, out: str | Path, fmt: str, compression: str = "gzip") -> Path:
    """Export ``run_dir`` to ``out`` as ``hdf5`` (a file) or ``parquet`` (a dataset directory).

    Args:
        run_dir: The run directory (finished or not).
        out: The file or folder to write; must not exist.
        fmt: One of `FORMATS`.
        compression: The HDF5 datasets' filter (`COMPRESSIONS`; gzip is what every reader has).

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
        write_hdf5(run, rows, out, compression)
    else:
        _write_parquet(run, rows, out)
    return out


# ---------------------------------------------------------------------- Parquet


def _write_parquet(run: RunDirectory, rows: list[PressRow], folder: Path) -> None:
    pa = library("pyarrow")
    parquet = library("pyarrow.parquet")
    metric_names = sorted({name for row in rows for name in (row.record.metrics or {})})
    scalars = scalar_columns(rows)
    columns: dict[str, list[Any]] = {name: scalars[name] for name in _SCALARS}
    columns |= {f"metric_{name}": [] for name in metric_names}
    columns |= {"observations_mm": [], "labels": [], "depth_mm": [], "valid": []}
    for row in rows:
        touch, record = row.touch, row.record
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
