"""Families of bead configurations beyond the paper's clusters: rings, lines, letters, and more.

Each family draws a configuration from a generator, so a held-out set is a (family, seed) pair
that no tuning looked at. Shapes are drawn on the hole array; everything is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from palpate.explore.errors import ConfigurationError
from palpate.sim.geometry import PlateGeometry
from palpate.sim.plate import BeadConfiguration, generate

__all__ = [
    "EIGHTH_HELDOUT_SEED",
    "FAMILIES",
    "FIFTH_HELDOUT_SEED",
    "FIRST_FAMILIES",
    "FOURTH_HELDOUT_SEED",
    "HELDOUT_SEED",
    "NEW_HELDOUT_SEED",
    "NINTH_HELDOUT_SEED",
    "SEVENTH_HELDOUT_SEED",
    "SIXTH_HELDOUT_SEED",
    "THIRD_HELDOUT_SEED",
    "eighth_heldout_set",
    "family_set",
    "fifth_heldout_set",
    "fourth_heldout_set",
    "generate_family",
    "lone_heavy_set",
    "new_heldout_set",
    "ninth_heldout_set",
    "seventh_heldout_set",
    "sixth_heldout_set",
    "third_heldout_set",
]

# The seed of the first held-out set of the policy benchmark. Its plates have been seen since
# (issue 19): they are tuning plates now, beside the development set.
HELDOUT_SEED = 2026
# The seed of the fresh held-out set, every family (the three added after the policies were
# written too). Run the methods on it once, after every method and setting is fixed.
NEW_HELDOUT_SEED = 61_803
# The seed of the third held-out set (issue 19's second fresh round), chosen before any plate of
# it was drawn: run once, after the methods, their settings and the best policy were fixed. It
# has more single and sparse plates (`third_heldout_set`): two plates each could not rank
# lone-bead search.
THIRD_HELDOUT_SEED = 14_142
# The seed of the fourth held-out set (issue 19's third fresh round), chosen by the lead before
# any plate of it was drawn: run once, after every method, setting and the best policy
# (`search-footprint-paced`) were fixed, in the third set's make-up so the two read side by side.
FOURTH_HELDOUT_SEED = 57_721
# The seed of the fifth held-out set (issue 19's fourth fresh round), chosen before any plate of
# it was drawn, after the fourth set was run and no method changed: the fourth set's policies on
# three times its plates (`fifth_heldout_set`), as 16 plates let where the raster happens to start
# decide the early checkpoints.
FIFTH_HELDOUT_SEED = 27_182
# The seed of the sixth held-out set (issue 19's fifth fresh round), chosen before any plate of it
# was drawn, after the sensor's footprint was measured again with three times the presses and no
# method changed: the fifth set's make-up (`sixth_heldout_set`), so the two read side by side.
SIXTH_HELDOUT_SEED = 31_415
# The seed of the seventh held-out set (issue 19's sixth fresh round), chosen before any plate of
# it was drawn, once `search-footprint-mapped` was added and while its tuning runs went on: the
# fifth set's make-up (`seventh_heldout_set`), so the three read side by side.
SEVENTH_HELDOUT_SEED = 17_320
# The seed of the eighth held-out set (issue 19's seventh fresh round), chosen before any plate of
# it was drawn, with no method changed since the seventh: the fifth set's make-up
# (`eighth_heldout_set`), a fourth set to pool with the other three.
EIGHTH_HELDOUT_SEED = 22_360
# The seed of the ninth held-out set (issue 19's eighth fresh round), chosen before any plate of it
# was drawn, after the footprint was measured around nine holes (which moved every footprint
# policy's presses) and `search-footprint-late` was added: the fifth set's make-up
# (`ninth_heldout_set`). The code changed, so it does not pool with the sets before it.
NINTH_HELDOUT_SEED = 24_494

# 5 x 5 capitals, drawn top row first; "#" is a bead.
_FONT = {
    "C": (".####", "#....", "#....", "#....", ".####"),
    "E": ("#####", "#....", "####.", "#....", "#####"),
    "F": ("#####", "#....", "####.", "#....", "#...."),
    "H": ("#...#", "#...#", "#####", "#...#", "#...#"),
    "L": ("#....", "#....", "#....", "#....", "#####"),
    "O": (".###.", "#...#", "#...#", "#...#", ".###."),
    "T": ("#####", "..#..", "..#..", "..#..", "..#.."),
    "U": ("#...#", "#...#", "#...#", "#...#", ".###."),
    "X": ("#...#", ".#.#.", "..#..", ".#.#.", "#...#"),
    "Z": ("#####", "...#.", "..#..", ".#...", "#####"),
}


def _rings(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """One to three hollow rings of radius 2 to 4 holes."""
    holes = np.zeros(plate.shape, dtype=bool)
    rows, cols = np.mgrid[0 : plate.rows, 0 : plate.cols]
    for _ in range(int(rng.integers(1, 4))):
        radius = float(rng.uniform(2.0, 4.0))
        centre_row = rng.uniform(radius - 1.0, plate.rows - radius)
        centre_col = rng.uniform(radius, plate.cols - 1 - radius)
        distance = np.hypot(rows - centre_row, cols - centre_col)
        holes |= np.abs(distance - radius) <= 0.5
    return holes


def _lines(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """Two to four one-bead-wide lines along rows, columns or diagonals, 5 to 20 holes long."""
    holes = np.zeros(plate.shape, dtype=bool)
    directions = ((0, 1), (1, 0), (1, 1), (1, -1))
    for _ in range(int(rng.integers(2, 5))):
        d_row, d_col = directions[int(rng.integers(len(directions)))]
        length = int(rng.integers(5, 21))
        row, col = int(rng.integers(plate.rows)), int(rng.integers(plate.cols))
        for step in range(length):
            r, c = row + step * d_row, col + step * d_col
            if 0 <= r < plate.rows and 0 <= c < plate.cols:
                holes[r, c] = True
    return holes


def _letters(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """Two to four 5 x 5 capitals side by side, at a random height."""
    holes = np.zeros(plate.shape, dtype=bool)
    names = sorted(_FONT)
    count = int(rng.integers(2, 5))
    row = int(rng.integers(0, plate.rows - 4))
    col = int(rng.integers(0, plate.cols - 6 * count + 2))
    for _ in range(count):
        glyph = np.array([[ch == "#" for ch in line] for line in _FONT[str(rng.choice(names))]])
        # The font draws the top row first; plate row 0 is the near (bottom) row.
        holes[row : row + 5, col : col + 5] |= glyph[::-1]
        col += 6
    return holes


def _single(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """One bead anywhere."""
    holes = np.zeros(plate.shape, dtype=bool)
    holes[int(rng.integers(plate.rows)), int(rng.integers(plate.cols))] = True
    return holes


def _sparse(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """Three to eight single beads, at least three holes apart from each other."""
    holes = np.zeros(plate.shape, dtype=bool)
    want = int(rng.integers(3, 9))
    for _ in range(200 * want):
        if holes.sum() == want:
            break
        r, c = int(rng.integers(plate.rows)), int(rng.integers(plate.cols))
        if not holes[max(r - 3, 0) : r + 4, max(c - 3, 0) : c + 4].any():
            holes[r, c] = True
    return holes


def _dense(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """One or two filled blocks of 3 to 6 rows by 4 to 10 columns."""
    holes = np.zeros(plate.shape, dtype=bool)
    for _ in range(int(rng.integers(1, 3))):
        height, width = int(rng.integers(3, 7)), int(rng.integers(4, 11))
        row = int(rng.integers(0, plate.rows - height + 1))
        col = int(rng.integers(0, plate.cols - width + 1))
        holes[row : row + height, col : col + width] = True
    return holes


def _empty(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """No bead at all."""
    return np.zeros(plate.shape, dtype=bool)


def _clusters(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """The paper's kind: three connected clusters of about 34 beads."""
    return generate(rng, plate=plate).occupied


_NEIGHBOURS_4 = ((0, 1), (1, 0), (0, -1), (-1, 0))


def _grow(
    rng: np.random.Generator, size: int, taken: np.ndarray, plate: PlateGeometry
) -> np.ndarray | None:
    """A random connected shape of ``size`` holes clear of ``taken`` and its neighbours.

    Grown from a random hole by adding a random free 4-neighbour of the shape at a time (an
    Eden growth), so any polyomino can come out; None when it cannot be placed.
    """
    blocked = _halo(taken)
    free = np.argwhere(~blocked)
    if free.size == 0:
        return None
    start = free[int(rng.integers(len(free)))]
    shape = np.zeros(plate.shape, dtype=bool)
    shape[tuple(start)] = True
    cells = [tuple(int(v) for v in start)]
    while len(cells) < size:
        frontier = sorted(
            {
                (r + dr, c + dc)
                for r, c in cells
                for dr, dc in _NEIGHBOURS_4
                if 0 <= r + dr < plate.rows
                and 0 <= c + dc < plate.cols
                and not shape[r + dr, c + dc]
                and not blocked[r + dr, c + dc]
            }
        )
        if not frontier:
            return None
        cell = frontier[int(rng.integers(len(frontier)))]
        shape[cell] = True
        cells.append(cell)
    return shape


def _halo(holes: np.ndarray) -> np.ndarray:
    """``holes`` and every hole next to one of them (rows, columns and diagonals)."""
    padded = np.pad(holes, 1)
    out = np.zeros_like(holes)
    rows, cols = holes.shape
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            out |= padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
    return out


def _place(
    rng: np.random.Generator, sizes: list[int], holes: np.ndarray, plate: PlateGeometry
) -> np.ndarray:
    """Add one shape of each size in ``sizes`` to ``holes``, apart from the others (retrying)."""
    for size in sizes:
        for _ in range(100):
            shape = _grow(rng, size, holes, plate)
            if shape is not None:
                holes |= shape
                break
    return holes


def _polyomino(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """One to three random connected shapes (polyominoes) of 1 to 40 holes, apart."""
    sizes = [int(rng.integers(1, 41)) for _ in range(int(rng.integers(1, 4)))]
    return _place(rng, sizes, np.zeros(plate.shape, dtype=bool), plate)


def _pairs(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """Two to six pairs of beads in neighbouring holes (along a row or a column), apart."""
    return _place(rng, [2] * int(rng.integers(2, 7)), np.zeros(plate.shape, dtype=bool), plate)


def _mixture(rng: np.random.Generator, plate: PlateGeometry) -> np.ndarray:
    """One large connected group of 15 to 40 holes and two to six lone beads, apart."""
    holes = _place(rng, [int(rng.integers(15, 41))], np.zeros(plate.shape, dtype=bool), plate)
    return _place(rng, [1] * int(rng.integers(2, 7)), holes, plate)


FAMILIES: dict[str, Callable[[np.random.Generator, PlateGeometry], np.ndarray]] = {
    "clusters": _clusters,
    "rings": _rings,
    "lines": _lines,
    "letters": _letters,
    "single": _single,
    "sparse": _sparse,
    "dense": _dense,
    "empty": _empty,
    # Added after the policies were written (issue 19); appended, so that the plates of the
    # families before them stay what they were for every seed.
    "polyomino": _polyomino,
    "pairs": _pairs,
    "mixture": _mixture,
}
# The families of the first held-out and development sets (`family_set`'s default).
FIRST_FAMILIES = ("clusters", "rings", "lines", "letters", "single", "sparse", "dense", "empty")


def generate_family(
    family: str, rng: np.random.Generator | int, plate: PlateGeometry | None = None
) -> BeadConfiguration:
    """Draw one configuration of ``family`` (see `FAMILIES`), reproducible from the seed.

    Raises:
        ConfigurationError: An unknown family.
    """
    if family not in FAMILIES:
        raise ConfigurationError(
            f"unknown configuration family {family!r}; use one of {', '.join(FAMILIES)}"
        )
    plate = plate or PlateGeometry()
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return BeadConfiguration(FAMILIES[family](rng, plate))


def family_set(
    seed: int, per_family: int, families: tuple[str, ...] = FIRST_FAMILIES
) -> dict[str, BeadConfiguration]:
    """``per_family`` configurations of each family, named ``FAMILY-I``.

    Plate i of a family depends only on (seed, the family's place in `FAMILIES`, i). A plate
    equal to one already drawn (the empty family has one) is left out, so no plate counts twice.
    The default families are `FIRST_FAMILIES`, so that the sets drawn before the later families
    came are the same sets.
    """
    out: dict[str, BeadConfiguration] = {}
    for number, family in enumerate(FAMILIES):
        if family not in families:
            continue
        for index in range(per_family):
            drawn = generate_family(family, np.random.default_rng([seed, number, index]))
            if all(drawn != other for other in out.values()):
                out[f"{family}-{index}"] = drawn
    return out


def new_heldout_set(per_family: int = 2) -> dict[str, BeadConfiguration]:
    """The fresh held-out set: ``per_family`` plates of every family under `NEW_HELDOUT_SEED`."""
    return family_set(NEW_HELDOUT_SEED, per_family, tuple(FAMILIES))


def third_heldout_set(
    per_family: int = 2, lone_per_family: int = 5
) -> dict[str, BeadConfiguration]:
    """The third held-out set: `lone_heavy_set` under `THIRD_HELDOUT_SEED`."""
    return lone_heavy_set(THIRD_HELDOUT_SEED, per_family, lone_per_family)


def fourth_heldout_set(
    per_family: int = 1, lone_per_family: int = 4
) -> dict[str, BeadConfiguration]:
    """The fourth held-out set: `lone_heavy_set` under `FOURTH_HELDOUT_SEED`.

    The defaults are the third set's make-up as it was run: four single and four sparse plates,
    one plate of every other family.
    """
    return lone_heavy_set(FOURTH_HELDOUT_SEED, per_family, lone_per_family)


def fifth_heldout_set(
    per_family: int = 3, lone_per_family: int = 12
) -> dict[str, BeadConfiguration]:
    """The fifth held-out set: `lone_heavy_set` under `FIFTH_HELDOUT_SEED`, three times the fourth.

    Twelve single and twelve sparse plates, three of every other family: 48 plates.
    """
    return lone_heavy_set(FIFTH_HELDOUT_SEED, per_family, lone_per_family)


def sixth_heldout_set(
    per_family: int = 3, lone_per_family: int = 12
) -> dict[str, BeadConfiguration]:
    """The sixth held-out set: `lone_heavy_set` under `SIXTH_HELDOUT_SEED`, the fifth's make-up."""
    return lone_heavy_set(SIXTH_HELDOUT_SEED, per_family, lone_per_family)


def seventh_heldout_set(
    per_family: int = 3, lone_per_family: int = 12
) -> dict[str, BeadConfiguration]:
    """The seventh held-out set: `lone_heavy_set` under `SEVENTH_HELDOUT_SEED` (fifth's make-up)."""
    return lone_heavy_set(SEVENTH_HELDOUT_SEED, per_family, lone_per_family)


def eighth_heldout_set(
    per_family: int = 3, lone_per_family: int = 12
) -> dict[str, BeadConfiguration]:
    """The eighth held-out set: `lone_heavy_set` under `EIGHTH_HELDOUT_SEED` (fifth's make-up)."""
    return lone_heavy_set(EIGHTH_HELDOUT_SEED, per_family, lone_per_family)


def ninth_heldout_set(
    per_family: int = 3, lone_per_family: int = 12
) -> dict[str, BeadConfiguration]:
    """The ninth held-out set: `lone_heavy_set` under `NINTH_HELDOUT_SEED` (fifth's make-up)."""
    return lone_heavy_set(NINTH_HELDOUT_SEED, per_family, lone_per_family)


def lone_heavy_set(
    seed: int, per_family: int = 2, lone_per_family: int = 5
) -> dict[str, BeadConfiguration]:
    """Every family, with more lone-bead plates than the others.

    ``per_family`` plates of every family but ``single`` and ``sparse``, which get
    ``lone_per_family`` each (plate i of a family depends on the seed, family and i only).
    """
    lone = ("single", "sparse")
    rest = tuple(f for f in FAMILIES if f not in lone)
    drawn = family_set(seed, per_family, rest)
    drawn |= family_set(seed, lone_per_family, lone)
    return {name: drawn[name] for name in sorted(drawn, key=_family_order)}


def _family_order(name: str) -> tuple[int, int]:
    family, _, index = name.rpartition("-")
    return list(FAMILIES).index(family), int(index)
