"""Exports of a run directory for other tools: robomimic-style HDF5 or a LeRobot v3.0 dataset.

HDF5 through h5py (`export_hdf5`), the LeRobot layout through pyarrow alone (`export_lerobot`);
both are the optional extra ``[export]``, imported only when an export is asked for.
"""

from __future__ import annotations

from pathlib import Path

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.runs.export_hdf5 import DEPTHS, write_hdf5
from palpate.explore.runs.export_lerobot import write_lerobot
from palpate.explore.runs.export_rows import press_rows
from palpate.explore.runs.journal import RunDirectory

__all__ = ["FORMATS", "export_run"]

# "parquet" was a Parquet dataset of its own layout; it is now the LeRobot dataset's.
FORMATS = ("hdf5", "lerobot", "parquet")


def export_run(
    run_dir: str | Path,
    out: str | Path,
    fmt: str,
    compression: str = "gzip",
    depth: str = "residual",
) -> Path:
    """Export ``run_dir`` to ``out`` as ``hdf5`` (a file) or ``lerobot`` (a dataset folder).

    Args:
        run_dir: The run directory (finished or not).
        out: The file or folder to write; must not exist.
        fmt: One of `FORMATS`.
        compression: The HDF5 datasets' filter (`COMPRESSIONS`; gzip is what every reader has).
        depth: The HDF5 depth images (`DEPTHS`): ``residual``, lossless and about a third of
            float32's size, or ``mm``, float32 as recorded.

    Raises:
        ConfigurationError: An unknown format, the library is missing, or ``out`` exists.
        DataError: ``run_dir`` is not a run directory, or holds no press.
    """
    if depth not in DEPTHS:
        raise ConfigurationError(f"unknown depth layout {depth!r}; use {' or '.join(DEPTHS)}")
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
        write_hdf5(run, rows, out, compression, depth)
    else:
        write_lerobot(run, rows, out)
    return out
