"""``palpate sample``: copy the bundled sample run and plate photo into a folder, to try things on.

A copy, not the installed files: `report`, `export`, `view` and `rig --replay` write beside a run.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
from pathlib import Path

from palpate.assets import asset_path
from palpate.explore.errors import ConfigurationError
from palpate.explore.runs.journal import RunDirectory

__all__ = ["add_sample", "copy_sample", "next_commands"]

RUN = "run"
PHOTO = "plate.jpg"


def add_sample(sub: argparse._SubParsersAction) -> None:
    """Add ``sample``."""
    sample = sub.add_parser(
        "sample",
        help="copy a small recorded run and a plate photo into a folder, with commands to try",
        description="Copy the sample data palpate ships (a 12-press run of the paper's method on "
        "the bundled plate c01, depth images kept, and a synthetic photo of that plate with its "
        "tags) into DIR, and print the commands that use them.",
    )
    sample.add_argument("--out", default="sample", metavar="DIR", help="where (default ./sample)")
    sample.set_defaults(handler=_sample)


def copy_sample(out: Path) -> tuple[Path, Path]:
    """Copy the sample run and photo into ``out``; return their paths.

    Files are copied without their installed permissions (a read-only site-packages would
    leave a run nothing can write its figures into).

    Raises:
        ConfigurationError: ``out`` already holds a sample run or photo (nothing is copied).
    """
    run, photo = out / RUN, out / PHOTO
    there = [p for p in (run, photo) if p.exists()]
    if there:
        raise ConfigurationError(f"{there[0]} already exists; choose another --out")
    source = asset_path("samples", RUN)
    for path in sorted(source.rglob("*")):
        if path.is_file():
            target = run / path.relative_to(source)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, target)
    shutil.copyfile(asset_path("samples", PHOTO), photo)
    return run, photo


def next_commands(run: Path, photo: Path) -> list[str]:
    """The commands that show what the sample holds, paths quoted for the shell."""
    r, p = shlex.quote(str(run)), shlex.quote(str(photo))
    replayed = shlex.quote(str(run.with_name("replayed")))
    plate = shlex.quote(str(photo.with_suffix(".txt")))
    return [
        f"palpate report {r}",
        f"palpate export {r} --format hdf5",
        f"palpate view {r} --to {shlex.quote(str(run.with_suffix('.rrd')))}",
        f"palpate rig --replay {r} --budget 4,4,4 --out {replayed}",
        f"palpate configs from-photo {p} --out {plate}",
    ]


_NOTES = (
    "the table, and the figures in RUN/figures",
    "every press as HDF5 (needs .[export])",
    "the run as a Rerun recording (needs .[viz]; `rerun FILE.rrd` opens it)",
    "a new episode whose presses the recorded ones answer",
    "the plate file read from the photo, and an overlay to check it",
)


def _sample(args: argparse.Namespace) -> int:
    out = Path(args.out)
    run, photo = copy_sample(out)
    presses = RunDirectory.open(run).touch_count()
    print(f"sample: a {presses}-press run of c01 -> {run}")
    print(f"sample: a synthetic photo of c01 with its tags -> {photo}")
    print("try:")
    for command, note in zip(next_commands(run, photo), _NOTES, strict=True):
        print(f"  # {note.replace('RUN', str(run))}")
        print(f"  {command}")
    return 0
