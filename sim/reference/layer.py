"""The surface compliance of an elastic layer bonded to a rigid backing, by finite elements.

A static linear-elastic solve (trilinear hexahedra, numpy/scipy; the element is held to
scikit-fem's in the tests) of a unit point force on the free face gives the kernel that
`sim.reference.contact` convolves with a pressure field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["LayerKernel", "LayerSpec", "assemble_box_mesh", "layer_kernel"]


@dataclass(frozen=True)
class LayerSpec:
    """An isotropic linear-elastic layer and the finite-element mesh of its kernel.

    The layer occupies ``0 <= z <= thickness_mm``; its face z = 0 is free and takes the load,
    the face z = thickness is bonded to a rigid backing (all displacement zero). It is laterally
    infinite: the mesh reaches ``reach_mm`` uniformly at ``pitch_mm`` (the kernel's range, where
    it is sampled) and then grows geometrically to ``margin`` times that, with free sides.

    Attributes:
        modulus_mpa: Young's modulus E, MPa.
        poisson: Poisson's ratio nu (below 0.5; trilinear elements lock as it nears 0.5).
        thickness_mm: Layer thickness h, mm.
        pitch_mm: Lateral element size in the sampled region = the kernel's grid pitch, mm.
        reach_mm: Largest lateral offset the kernel is sampled at, mm.
        margin: The mesh's lateral extent over ``reach_mm`` (free edges far from the load).
        layers: Elements through the thickness, graded finer towards the loaded face.
    """

    modulus_mpa: float
    poisson: float
    thickness_mm: float
    pitch_mm: float
    reach_mm: float
    margin: float = 1.6
    layers: int = 8

    def __post_init__(self) -> None:
        for name in ("modulus_mpa", "thickness_mm", "pitch_mm", "reach_mm"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a positive number, got {getattr(self, name)!r}")
        if not -1.0 < self.poisson < 0.5:
            raise ValueError(f"poisson must lie in (-1, 0.5), got {self.poisson!r}")
        if self.margin < 1.0 or self.layers < 1:
            raise ValueError("margin must be at least 1 and layers at least 1")


@dataclass(frozen=True)
class LayerKernel:
    """Normal displacement of the free face under a unit normal force, on a uniform grid.

    Attributes:
        spec: The layer and mesh it was computed for.
        values_mm_per_n: ``(2k + 1, 2k + 1)`` displacement (mm, into the layer) at lateral
            offsets ``(i - k, j - k) * pitch_mm`` from a 1 N force, centre at ``[k, k]``.
        dofs: Unknowns of the finite-element system solved.
    """

    spec: LayerSpec
    values_mm_per_n: np.ndarray
    dofs: int

    @property
    def pitch_mm(self) -> float:
        """Grid pitch, mm."""
        return self.spec.pitch_mm

    def per_cell_pressure(self) -> np.ndarray:
        """Displacement (mm) per MPa of pressure on one grid cell (force = pressure x pitch^2)."""
        return self.values_mm_per_n * self.spec.pitch_mm**2


def _axis(pitch: float, reach: float, extent: float) -> np.ndarray:
    """Node coordinates from 0: uniform to ``reach``, then growing by 1.4 per element."""
    n = max(1, round(reach / pitch))
    nodes = list(np.arange(n + 1) * pitch)
    step = pitch
    while nodes[-1] < extent - 1e-9:
        step *= 1.4
        nodes.append(min(nodes[-1] + step, extent))
    return np.array(nodes)


def _depth_axis(spec: LayerSpec) -> np.ndarray:
    """Through-thickness nodes, the first element no thicker than the pitch, graded upwards."""
    h, n = spec.thickness_mm, spec.layers
    first = min(spec.pitch_mm, h / n)
    # Geometric grading with ratio q: first * (q^n - 1) / (q - 1) = h.
    lo, hi = 1.0, 4.0
    for _ in range(80):
        q = 0.5 * (lo + hi)
        total = first * n if abs(q - 1) < 1e-12 else first * (q**n - 1) / (q - 1)
        lo, hi = (q, hi) if total < h else (lo, q)
    steps = first * q ** np.arange(n)
    return np.concatenate([[0.0], np.cumsum(steps) * h / steps.sum()])


def layer_kernel(spec: LayerSpec) -> LayerKernel:
    """Solve a quarter of the layer (two symmetry planes through the load) for its kernel.

    The force sits on the corner node of the quarter, which carries a quarter of it; the
    planes x = 0 and y = 0 hold the normal displacement at zero, which is exact for a load on
    both planes.
    """
    lateral = _axis(spec.pitch_mm, spec.reach_mm, spec.reach_mm * spec.margin)
    depth = _depth_axis(spec)
    stiffness = assemble_box_mesh(lateral, lateral, depth, spec.modulus_mpa, spec.poisson)
    n = lateral.size
    node = np.arange(n * n * depth.size).reshape(depth.size, n, n)  # [k, j, i]: z, y, x
    fixed = [3 * node[-1].ravel() + c for c in range(3)]
    fixed += [3 * node[:, :, 0].ravel(), 3 * node[:, 0, :].ravel() + 1]
    free = np.setdiff1d(np.arange(stiffness.shape[0]), np.concatenate(fixed))
    load = np.zeros(stiffness.shape[0])
    load[3 * node[0, 0, 0] + 2] = 0.25  # N: the quarter's share of 1 N (MPa mm^2 = N)
    u = np.zeros(stiffness.shape[0])
    matrix = stiffness[free][:, free].tocsc()
    # Minimum-degree ordering of A + A^T: 1.5 times faster than COLAMD on these meshes.
    u[free] = spla.spsolve(matrix, load[free], permc_spec="MMD_AT_PLUS_A")
    k = round(spec.reach_mm / spec.pitch_mm)
    quarter = u[3 * node[0, : k + 1, : k + 1] + 2]
    full = np.zeros((2 * k + 1, 2 * k + 1))
    full[k:, k:] = quarter
    full[k:, : k + 1] = quarter[:, ::-1]
    full[: k + 1, :] = full[k:, :][::-1]
    return LayerKernel(spec, full, int(free.size))


def assemble_box_mesh(
    xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, modulus_mpa: float, poisson: float
) -> sp.csr_matrix:
    """Stiffness of the tensor-product hexahedral mesh on node lines ``xs``, ``ys``, ``zs``.

    Trilinear elements; the stiffness of each distinct box is integrated once and numpy
    scatters the copies (a general assembler spends most of a solve's time here).
    Node (i, j, k) is number ``i + nx (j + ny k)``; its displacement x, y, z are unknowns
    ``3 node``, ``3 node + 1``, ``3 node + 2``.
    """
    nx, ny, nz = xs.size, ys.size, zs.size
    dx, dy, dz = np.diff(xs), np.diff(ys), np.diff(zs)
    grid = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), np.arange(nz - 1), indexing="ij")
    i, j, k = (axis.ravel() for axis in grid)
    sizes = np.round(np.column_stack([dx[i], dy[j], dz[k]]), 9)
    unique, which = np.unique(sizes, axis=0, return_inverse=True)
    local, corners = zip(
        *(_box_stiffness(a, b, c, modulus_mpa, poisson) for a, b, c in unique), strict=True
    )
    corners = corners[0]  # the same corner order for every box
    nodes = (i[:, None] + corners[None, :, 0]) + nx * (
        (j[:, None] + corners[None, :, 1]) + ny * (k[:, None] + corners[None, :, 2])
    )
    dofs = (3 * nodes[:, :, None] + np.arange(3)[None, None, :]).reshape(len(i), 24)
    values = np.stack(local)[which.ravel()]
    rows = np.repeat(dofs, 24, axis=1).ravel()
    cols = np.tile(dofs, (1, 24)).ravel()
    size = 3 * nx * ny * nz
    return sp.coo_matrix((values.ravel(), (rows, cols)), shape=(size, size)).tocsr()


def _box_stiffness(
    a: float, b: float, c: float, modulus_mpa: float, poisson: float
) -> tuple[np.ndarray, np.ndarray]:
    """The 24 x 24 stiffness of one a x b x c trilinear box (unknowns node-major, x y z each).

    2 x 2 x 2 Gauss points, exact for a box. Also returns the ``(8, 3)`` corner offsets of its
    nodes in that order. `tests/sim/test_reference.py` holds it to scikit-fem's assembly.
    """
    corners = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)])
    lam = modulus_mpa * poisson / ((1 + poisson) * (1 - 2 * poisson))
    mu = modulus_mpa / (2 * (1 + poisson))
    elastic = lam * np.outer([1, 1, 1, 0, 0, 0], [1, 1, 1, 0, 0, 0]) + mu * np.diag(
        [2, 2, 2, 1, 1, 1]
    )
    size = np.array([a, b, c])
    gauss = 0.5 + np.array([-0.5, 0.5]) / math.sqrt(3)  # on [0, 1]
    stiffness = np.zeros((24, 24))
    for point in np.array(np.meshgrid(gauss, gauss, gauss, indexing="ij")).reshape(3, -1).T:
        # d N / d xi of N = prod (xi if corner else 1 - xi), then / size for d / dx.
        factors = np.where(corners == 1, point, 1 - point)  # (8, 3)
        signs = np.where(corners == 1, 1.0, -1.0)
        grad = np.empty((8, 3))
        for axis in range(3):
            others = np.prod(np.delete(factors, axis, axis=1), axis=1)
            grad[:, axis] = signs[:, axis] * others / size[axis]
        strain = np.zeros((6, 24))
        for n in range(8):
            gx, gy, gz = grad[n]
            strain[:, 3 * n : 3 * n + 3] = [
                [gx, 0, 0],
                [0, gy, 0],
                [0, 0, gz],
                [gy, gx, 0],
                [0, gz, gy],
                [gz, 0, gx],
            ]
        stiffness += strain.T @ elastic @ strain * (a * b * c / 8)
    return stiffness, corners
