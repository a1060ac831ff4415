"""Fig. 6 (probability and variance maps) and Fig. 8 (topography) of one example episode.

Maps in workspace mm, the presses so far marked by phase (and explained in a legend), each
exploration snapshot named by its phase and scored against the map of its presses had they felt
nothing, each topography snapshot by its height MSE; variance on a log colour scale.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from palpate.explore.method.settings import EXPLORATION_MARKS, MAPPING_MARKS
from palpate.explore.runs.results import EpisodeResult, MapSnapshot
from palpate.explore.views.plotting import WARNING_COLOUR, new_figure, save

__all__ = ["draw_maps", "draw_topography", "figure_maps", "figure_topography"]

# Press markers by phase: shapes and fills told apart on the dark and the light end of a map.
_PRESS_STYLE = {
    "prior": {"marker": "o", "mfc": "white", "label": "prior press"},
    "exploration": {"marker": "^", "mfc": "#E69F00", "label": "exploration press"},
    "mapping": {"marker": "s", "mfc": "#56B4E9", "label": "mapping press"},
}
_PROBABILITY, _VARIANCE, _HEIGHT = "cividis", "viridis", "viridis"
_HEIGHT_MAX_MM = 4.5  # a bead's top stands 4.2 mm above the plate


def _show(axes: Any, raster: np.ndarray, example: EpisodeResult, title: str, **style: Any) -> Any:
    """A raster in workspace mm (origin at the plate's corner, y up)."""
    grid = example.grid
    extent = (grid.xs[0], grid.xs[-1], grid.ys[0], grid.ys[-1])
    image = axes.imshow(raster, origin="lower", extent=extent, interpolation="nearest", **style)
    axes.set_title(title, fontsize="small", loc="left")
    axes.tick_params(labelsize="x-small")
    return image


def _label_axes(axes: np.ndarray) -> None:
    """Label the axes in mm: x under the bottom row, y beside the first column."""
    for row in axes:
        row[0].set_ylabel("y (mm)", fontsize="x-small")
    for cell in axes[-1]:
        cell.set_xlabel("x (mm)", fontsize="x-small")


def _presses(axes: Any, example: EpisodeResult, count: int) -> None:
    limits = axes.get_xlim(), axes.get_ylim()
    steps = example.steps[:count]
    for phase, style in _PRESS_STYLE.items():
        xy = np.array([[s.x, s.y] for s in steps if s.phase == phase]).reshape(-1, 2)
        if len(xy):
            axes.plot(
                xy[:, 0], xy[:, 1], linestyle="none", marker=style["marker"], mfc=style["mfc"],
                mec="black", mew=0.5, markersize=3.5,
            )  # fmt: skip
    axes.set(xlim=limits[0], ylim=limits[1])  # presses on the workspace edge must not widen it


def _press_legend(figure: Any) -> None:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], linestyle="none", marker=s["marker"], mfc=s["mfc"], mec="black",
               mew=0.5, markersize=6, label=s["label"])
        for s in _PRESS_STYLE.values()
    ]  # fmt: skip
    figure.legend(handles=handles, loc="outside lower center", ncol=3, fontsize="small")


def _snapshots(example: EpisodeResult, counts: Sequence[int]) -> list[MapSnapshot]:
    return [example.snapshots[c] for c in counts if c in example.snapshots]


def _phase_of(example: EpisodeResult, presses: int) -> str:
    return example.steps[presses - 1].phase if 0 < presses <= len(example.steps) else "prior"


def _score(example: EpisodeResult, presses: int) -> tuple[str, bool]:
    """``AP 0.61 (felt nothing 0.55)`` after ``presses``, and whether it is no better."""
    metrics = example.steps[presses - 1].metrics if 0 < presses <= len(example.steps) else None
    if not metrics or not np.isfinite(metrics.get("ap_clusters", np.nan)):
        return "", False
    ap, null = metrics["ap_clusters"], metrics.get("null_ap_clusters", np.nan)
    if not np.isfinite(null):
        return f"AP {ap:.2f}", False
    worse = ap <= null
    return f"AP {ap:.2f} (felt nothing {null:.2f}){' !' if worse else ''}", worse


def _row_label(example: EpisodeResult, snap: MapSnapshot, prior: int) -> str:
    if snap.presses <= prior:
        return f"after the prior ({snap.presses} presses)"
    return f"+{snap.presses - prior} samples ({_phase_of(example, snap.presses)})"


def _variance_norm(snaps: Sequence[MapSnapshot]) -> Any:
    """One log colour scale for every row: the variance falls by orders of magnitude."""
    from matplotlib.colors import LogNorm

    values = np.concatenate([s.variance.ravel() for s in snaps])
    positive = values[np.isfinite(values) & (values > 0)]
    if positive.size == 0:
        return LogNorm(1e-3, 1.0)
    top = float(positive.max())
    return LogNorm(max(float(positive.min()), top * 1e-5), top)


def draw_maps(example: EpisodeResult, label: str) -> Any:
    """Fig. 6 as a `Figure`: p and variance after the prior and +8, +16, +32, +64, and the truth.

    Args:
        example: The episode.
        label: What it is (policy, configuration, seed), for the title.
    """
    prior = example.phase_counts()["prior"]
    snaps = _snapshots(example, [prior + k for k in EXPLORATION_MARKS])
    rows = max(len(snaps) + (1 if example.truth is not None else 0), 1)
    figure = new_figure(11, 1.75 * rows + 1.2)
    axes = figure.subplots(rows, 2, sharex=True, sharey=True, squeeze=False)
    warned = False
    p = v = None
    norm = _variance_norm(snaps) if snaps else None
    for row, snap in enumerate(snaps):
        name = _row_label(example, snap, prior)
        score, worse = _score(example, snap.presses)
        warned |= worse
        title = f"p, {name}" + (f"; {score}" if score else "")
        p = _show(axes[row, 0], snap.probability, example, title, cmap=_PROBABILITY, vmin=0, vmax=1)
        if worse:
            axes[row, 0].title.set_color(WARNING_COLOUR)
        v = _show(
            axes[row, 1], snap.variance, example, f"variance, {name}", cmap=_VARIANCE, norm=norm
        )
        for column in range(2):
            _presses(axes[row, column], example, snap.presses)
    if example.truth is not None:
        truth = example.truth
        style = {"cmap": _PROBABILITY, "vmin": 0, "vmax": 1}
        _show(axes[-1, 0], truth.clusters.astype(float), example, "truth: clusters mask", **style)
        _show(axes[-1, 1], truth.beads.astype(float), example, "truth: beads mask", **style)
    _label_axes(axes)
    if p is not None:
        figure.colorbar(p, ax=axes[:, 0], shrink=0.5, label="presence probability p")
        figure.colorbar(v, ax=axes[:, 1], shrink=0.5, label="latent variance (log scale)")
    _press_legend(figure)
    note = "\n! no better than the map of the same presses had they felt nothing" if warned else ""
    budget = "+".join(str(n) for n in example.phase_counts().values())
    figure.suptitle(f"{label} (budget {budget}): exploration maps{note}", fontsize="medium")
    return figure


def draw_topography(example: EpisodeResult, label: str) -> Any:
    """Fig. 8 as a `Figure`: the fused height map after exploration and +16, +32, +64, +128.

    As the paper's: one row per snapshot (and the episode's last press when the budget ends
    between them), then the truth, heights in mm on one scale. Each row marks the presses so far
    by phase and gives its height MSE against the truth (the metric of Fig. 7).
    """
    counts = example.phase_counts()
    explored = counts["prior"] + counts["exploration"]
    wanted = [explored + k for k in (0, *MAPPING_MARKS)]
    if len(example.steps) > explored and len(example.steps) not in wanted:
        wanted.append(len(example.steps))
    snaps = _snapshots(example, wanted)
    rows = max(len(snaps) + (1 if example.truth is not None else 0), 1)
    figure = new_figure(7.5, 1.75 * rows + 1.2)
    axes = figure.subplots(rows, 1, sharex=True, sharey=True, squeeze=False)
    image = None
    style = {"cmap": _HEIGHT, "vmin": 0, "vmax": _HEIGHT_MAX_MM}
    for row, snap in enumerate(snaps):
        mapped = snap.presses - explored
        name = f"+{mapped} mapping samples" if mapped else "after exploration"
        mse = _mse(example, snap.presses)
        title = f"height, {name} ({snap.presses} presses)" + (f"; {mse}" if mse else "")
        image = _show(axes[row, 0], snap.height, example, title, **style)
        _presses(axes[row, 0], example, snap.presses)
    if example.truth is not None:
        image = _show(axes[-1, 0], example.truth.height, example, "truth: bead height", **style)
    _label_axes(axes)
    if image is not None:
        figure.colorbar(image, ax=axes[:, 0], shrink=0.6, label="height above the plate (mm)")
    if snaps:
        _press_legend(figure)
    else:
        axes[0, 0].set_title(
            "no map after exploration in this episode", fontsize="small", loc="left"
        )
    budget = "+".join(str(n) for n in counts.values())
    figure.suptitle(f"{label} (budget {budget}): topography", fontsize="medium")
    return figure


def _mse(example: EpisodeResult, presses: int) -> str:
    """``MSE 0.71 mm²``: the height map's error against the truth after ``presses``."""
    metrics = example.steps[presses - 1].metrics if 0 < presses <= len(example.steps) else None
    value = (metrics or {}).get("mse_height", np.nan)
    return f"MSE {value:.3f} mm$^2$" if np.isfinite(value) else ""


def figure_maps(example: EpisodeResult, path: Path, label: str | None = None) -> Path:
    """Write Fig. 6 of ``example`` to ``path`` (png, pdf or svg)."""
    return save(draw_maps(example, label or _default_label(example)), path)


def figure_topography(example: EpisodeResult, path: Path, label: str | None = None) -> Path:
    """Write Fig. 8 of ``example`` to ``path`` (png, pdf or svg)."""
    return save(draw_topography(example, label or _default_label(example)), path)


def _default_label(example: EpisodeResult) -> str:
    return f"{example.policy.get('name', 'policy')}, seed {example.seed}"
