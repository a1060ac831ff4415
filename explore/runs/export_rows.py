"""The presses an export writes: each recorded touch with its step record and who chose it.

Shared by the HDF5 and the LeRobot exports, with the per-press scalar columns (units in names).
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.runs.journal import RecordedTouch, RunDirectory
from palpate.explore.runs.results import StepRecord

__all__ = ["INSTALL_HINT", "PressRow", "library", "press_rows", "scalar_columns"]

INSTALL_HINT = "exports need h5py and pyarrow: pip install 'palpate[export]'"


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
    touches = list(run.leading_touches())  # read and decoded once: checked and exported
    readable = len(touches)
    if after := run.touches_after(readable):
        raise DataError(
            f"{_unreadable(run, readable)}, and {len(after)} presses are "
            f"recorded after it; nothing exported (resume the run with --repress to press them "
            "again, or export a copy without the presses after the gap)"
        )
    _refuse_partial(run, raw, readable)
    records = [StepRecord.from_json(r) for r in raw]
    return [
        PressRow(touch, record, decisions.get(i, "policy"))
        for i, (touch, record) in enumerate(zip(touches, records, strict=False))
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


def scalar_columns(rows: Sequence[PressRow]) -> dict[str, list[Any]]:
    """Every press's scalar fields as columns, units in their names."""
    columns: dict[str, list[Any]] = {}
    for row in rows:
        touch, record = row.touch, row.record
        values = {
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
            "travel_mm": record.travel_mm,
            "rig_time_s": record.rig_time_s,
        }
        for name, value in values.items():
            columns.setdefault(name, []).append(value)
    return columns


def library(name: str) -> Any:
    """Import the optional ``name`` (h5py, pyarrow), or say how to install it.

    Raises:
        ConfigurationError: The library is not installed.
    """
    try:
        return importlib.import_module(name)
    except ImportError:
        raise ConfigurationError(INSTALL_HINT) from None
