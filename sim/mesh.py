"""The perforated acrylic plate as a watertight triangle mesh (trimesh), in mm, with real holes.

Each hole sits in its own cell (a pitch-wide square; edge cells reach the plate's border); cells
share their border vertices, so the union is one closed surface.
"""

from __future__ import annotations

import numpy as np
import trimesh
from trimesh.grouping import group_rows

from palpate.explore.errors import ConfigurationError
from palpate.sim.geometry import PlateGeometry

__all__ = ["plate_mesh"]


def plate_mesh(plate: PlateGeometry, segments: int = 32) -> trimesh.Trimesh:
    """Return the plate as a closed mesh: top face at z = 0, bottom at z = -thickness, mm.

    Args:
        plate: Plate geometry.
        segments: Polygon sides per hole (a multiple of 4, so cell corners are vertices).
    """
    if segments < 8 or segments % 4:
        raise ConfigurationError(
            f"segments must be a multiple of 4, at least 8, got {segments}", key="segments"
        )
    vertices: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    for row in range(plate.rows):
        for col in range(plate.cols):
            cell_vertices, cell_faces = _cell(plate, row, col, segments)
            faces.append(cell_faces + sum(len(v) for v in vertices))
            vertices.append(cell_vertices)
    mesh = trimesh.Trimesh(np.vstack(vertices), np.vstack(faces), process=True)
    return _close_outer_wall(mesh, plate.thickness_mm)


def _cell(plate: PlateGeometry, row: int, col: int, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """One hole's cell: top and bottom annuli and the hole wall (vertices, faces)."""
    cx, cy = float(plate.hole_x_mm(col)), float(plate.hole_y_mm(row))
    half = plate.pitch_mm / 2
    left = cx if col == 0 else half
    right = plate.width_mm - cx if col == plate.cols - 1 else half
    below = cy if row == 0 else half
    above = plate.height_mm - cy if row == plate.rows - 1 else half
    angle = 2 * np.pi * np.arange(segments) / segments - np.pi
    cos, sin = np.cos(angle), np.sin(angle)
    hole = np.column_stack([cx + plate.hole_radius_mm * cos, cy + plate.hole_radius_mm * sin])
    # Project each hole vertex's direction onto the unit square, then stretch each side to the
    # cell's extent: neighbouring cells then place identical vertices on their shared edge.
    on_square = np.maximum(np.abs(cos), np.abs(sin))
    sx, sy = cos / on_square, sin / on_square
    border = np.column_stack(
        [
            cx + np.where(sx >= 0, sx * right, sx * left),
            cy + np.where(sy >= 0, sy * above, sy * below),
        ]
    )
    top, bottom = np.zeros(segments), np.full(segments, -plate.thickness_mm)
    vertices = np.vstack(
        [np.c_[hole, top], np.c_[border, top], np.c_[hole, bottom], np.c_[border, bottom]]
    )
    k = np.arange(segments)
    k1 = (k + 1) % segments
    ht, bt, hb, bb = k, segments + k, 2 * segments + k, 3 * segments + k
    ht1, bt1, hb1, bb1 = k1, segments + k1, 2 * segments + k1, 3 * segments + k1
    faces = np.vstack(
        [
            np.c_[ht, bt, bt1],  # top annulus, facing +z
            np.c_[ht, bt1, ht1],
            np.c_[hb, bb1, bb],  # bottom annulus, facing -z
            np.c_[hb, hb1, bb1],
            np.c_[ht, ht1, hb1],  # hole wall, facing the hole's axis
            np.c_[ht, hb1, hb],
        ]
    )
    return vertices, faces


def _close_outer_wall(mesh: trimesh.Trimesh, thickness: float) -> trimesh.Trimesh:
    """Add the plate's outer side faces between the open top and bottom border edges."""
    boundary = mesh.edges[group_rows(mesh.edges_sorted, require_count=1)]
    v = mesh.vertices
    top_edges = boundary[np.isclose(v[boundary[:, 0], 2], 0.0)]
    bottom = np.flatnonzero(np.isclose(v[:, 2], -thickness))
    below = {tuple(np.round(v[i, :2], 6)): i for i in bottom}
    walls = []
    for a, b in top_edges:
        a_low, b_low = below[tuple(np.round(v[a, :2], 6))], below[tuple(np.round(v[b, :2], 6))]
        # The top face runs a -> b, so the outward wall runs b -> a along the top.
        walls += [[b, a, a_low], [b, a_low, b_low]]
    closed = trimesh.Trimesh(v, np.vstack([mesh.faces, walls]), process=True)
    if not (closed.is_watertight and closed.is_winding_consistent):
        raise RuntimeError("the plate mesh is not closed: the hole layout overlaps the border")
    return closed
