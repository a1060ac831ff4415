"""The machine <-> workspace transform: GRBL's machine coordinates against the plate's frame.

Each workspace axis is a machine axis shifted by the origin and possibly flipped; both in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["MachineTransform", "Point"]

Point = tuple[float, float, float]


@dataclass(frozen=True)
class MachineTransform:
    """``machine = origin + sign * workspace`` on each axis.

    Attributes:
        origin_mm: Machine position (GRBL MPos) of the workspace origin: the plate's corner on
            its top surface, with the dome tip as the tool point.
        axis_signs: +1 where a workspace axis grows with the machine axis, -1 where against it.
    """

    origin_mm: Point = (0.0, 0.0, 0.0)
    axis_signs: tuple[int, int, int] = (1, 1, 1)

    def __post_init__(self) -> None:
        if len(self.origin_mm) != 3 or not all(math.isfinite(v) for v in self.origin_mm):
            raise ValueError(f"origin_mm must be three finite numbers, got {self.origin_mm!r}")
        if len(self.axis_signs) != 3 or any(s not in (1, -1) for s in self.axis_signs):
            raise ValueError(f"axis_signs must be three of +1 or -1, got {self.axis_signs!r}")

    def to_machine(self, point: Point) -> Point:
        """Workspace (x, y, z) mm -> machine (X, Y, Z) mm."""
        o, s = self.origin_mm, self.axis_signs
        return (o[0] + s[0] * point[0], o[1] + s[1] * point[1], o[2] + s[2] * point[2])

    def to_workspace(self, machine: Point) -> Point:
        """Machine (X, Y, Z) mm -> workspace (x, y, z) mm."""
        o, s = self.origin_mm, self.axis_signs
        return (
            s[0] * (machine[0] - o[0]),
            s[1] * (machine[1] - o[1]),
            s[2] * (machine[2] - o[2]),
        )
