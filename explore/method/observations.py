"""`Observations`: the classifier's labelled training points, one type from perception to the GP.

Perception makes them, the run directory stores their rows, the episode appends them to the GP.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from palpate.explore.errors import DataError

__all__ = ["Observations"]


@dataclass(frozen=True, eq=False)
class Observations:
    """Labelled workspace points: where, and whether an object was felt there.

    Attributes:
        xy: ``(k, 2)`` float64 workspace points, mm (read-only).
        labels: ``(k,)`` int64 labels, 1 where an object was felt, 0 where nothing was (read-only).
    """

    xy: np.ndarray
    labels: np.ndarray

    def __post_init__(self) -> None:
        xy = np.array(self.xy, dtype=np.float64).reshape(-1, 2)
        raw = np.asarray(self.labels).reshape(-1)
        if raw.shape[0] != xy.shape[0]:
            raise DataError(f"{xy.shape[0]} observation points but {raw.shape[0]} labels")
        if not np.all(np.isfinite(xy)):
            raise DataError("observation points must be finite mm values")
        if not np.all((raw == 0) | (raw == 1)):
            raise DataError("observation labels must be 0 or 1")
        labels = raw.astype(np.int64)
        xy.flags.writeable = labels.flags.writeable = False
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "labels", labels)

    @classmethod
    def empty(cls) -> Observations:
        """No points."""
        return cls(np.zeros((0, 2)), np.zeros(0, dtype=np.int64))

    @classmethod
    def from_rows(cls, rows: np.ndarray | list[list[float]]) -> Observations:
        """Read ``(k, 3)`` rows of (x mm, y mm, label), the form runs store."""
        try:
            array = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
        except (TypeError, ValueError) as error:
            raise DataError(f"observations must be (k, 3) rows of x, y, label ({error})") from None
        return cls(array[:, :2], array[:, 2])

    @classmethod
    def concat(cls, parts: list[Observations]) -> Observations:
        """All points of ``parts``, in order."""
        if not parts:
            return cls.empty()
        return cls(np.vstack([p.xy for p in parts]), np.concatenate([p.labels for p in parts]))

    def rows(self) -> np.ndarray:
        """``(k, 3)`` float64 rows of (x mm, y mm, label)."""
        return np.column_stack([self.xy, self.labels.astype(np.float64)])

    @property
    def felt(self) -> int:
        """Points where an object was felt (label 1)."""
        return int(self.labels.sum())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Observations):
            return NotImplemented
        return bool(np.array_equal(self.xy, other.xy) and np.array_equal(self.labels, other.labels))

    # Equal by value over arrays, so unhashable (object's __hash__ is typed as a method).
    __hash__ = None  # type: ignore[assignment]

    def __len__(self) -> int:
        return int(self.labels.size)

    def __iter__(self) -> Iterator[tuple[float, float, int]]:
        for (x, y), label in zip(self.xy, self.labels, strict=True):
            yield float(x), float(y), int(label)
