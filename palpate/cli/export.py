"""``palpate export``: a recorded run as robomimic-style HDF5 or a LeRobot v3.0 dataset.

Nothing is run; the run directory is read as it is (finished or not).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from palpate.cli.options import writable_directory
from palpate.explore.errors import ConfigurationError
from palpate.explore.runs.export import FORMATS, export_run
from palpate.explore.runs.export_hdf5 import COMPRESSIONS, DEPTHS

__all__ = ["add_export"]


def add_export(sub: argparse._SubParsersAction) -> None:
    """Add ``export``."""
    export = sub.add_parser(
        "export",
        help="export a run directory to HDF5 or a LeRobot dataset (needs the [export] extra)",
        description="Write a run directory's presses (depth images, poses, labels, metrics) as "
        "an HDF5 file in robomimic's layout or a LeRobot v3.0 dataset folder (Parquet; "
        "'parquet' is the same).",
    )
    export.add_argument("directory", metavar="RUN_DIR")
    export.add_argument("--format", choices=FORMATS, default="hdf5")
    export.add_argument(
        "--compression",
        choices=COMPRESSIONS,
        default="gzip",
        help="HDF5 filter (gzip, what every reader has; lzf, h5py's, faster; blosc2-zstd needs "
        "hdf5plugin to write and to read)",
    )
    export.add_argument(
        "--depth",
        choices=DEPTHS,
        default="residual",
        help="HDF5 depth images: residual (obs/depth_residual, uint32, lossless, about a third "
        "of float32's size; read_depth_mm or the recipe in its attributes gives depth_mm back "
        "bit for bit) or mm (obs/depth_mm float32, as recorded, about three times larger)",
    )
    export.add_argument(
        "--out", metavar="PATH", help="output (default RUN_DIR.h5 or RUN_DIR-lerobot/)"
    )
    export.set_defaults(handler=_export)


def _export(args: argparse.Namespace) -> int:
    run_dir = Path(args.directory)
    default = f"{run_dir.name}.h5" if args.format == "hdf5" else f"{run_dir.name}-lerobot"
    out = Path(args.out) if args.out else run_dir.with_name(default)
    _writable(out)
    export_run(run_dir, out, args.format, args.compression, args.depth)
    print(f"export: {run_dir} -> {out} ({args.format})")
    return 0


def _writable(out: Path) -> None:
    """Refuse an output that cannot be written in one line, before the library's own text.

    Raises:
        ConfigurationError: The folder it goes in cannot be created or written.
    """
    if out.parent.exists() and not out.parent.is_dir():
        raise ConfigurationError(f"--out {out}: {out.parent} is a file, not a directory")
    try:
        writable_directory(out.parent)
    except ConfigurationError as error:
        reason = str(error).rpartition("cannot write there ")[2]
        raise ConfigurationError(f"--out {out}: cannot write there {reason}") from None
