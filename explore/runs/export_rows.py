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
    records = [StepRecord.from_json(r) for r in run.read_steps().records]
    decisions = {int(d["index"]): str(d.get("by", "operator")) for d in run.read_decisions()}
    readable = run.readable_touches()
    if after := run.touches_after(readable):
        raise DataError(
            f"{run.touch_path(readable)} is missing or damaged, and {len(after)} presses are "
            f"recorded after it; nothing exported (resume the run with --repress to press them "
            "again, or export a copy without the presses after the gap)"
        )
    count = min(readable, len(records))
    return [
        PressRow(run.read_touch(i), records[i], decisions.get(i, "policy")) for i in range(count)
    ]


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
