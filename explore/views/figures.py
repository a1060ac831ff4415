"""The paper's figures: Fig. 5a/5b (cross-entropy, uncertainty), 7 (height MSE), and all of them.

Curves are mean and std band over episodes against the samples after the prior, with the end of
exploration marked and a warning where a policy's map is no better than the no-information one;
`figure_maps` draws Fig. 6 and 8. PNG, PDF or SVG.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from palpate.explore.method.settings import EXPLORATION_MARKS
from palpate.explore.runs.results import EpisodeResult
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.views.figure_maps import figure_maps, figure_topography
from palpate.explore.views.plotting import (
    FORMATS,
    WARNING_COLOUR,
    colour,
    context,
    line_style,
    new_figure,
    save,
)

__all__ = [
    "FORMATS",
    "draw_cross_entropy",
    "draw_mse",
    "draw_uncertainty",
    "figure_cross_entropy",
    "figure_maps",
    "figure_mse",
    "figure_topography",
    "figure_uncertainty",
    "write_figures",
]


def _counts(result: SweepResult) -> tuple[int, int]:
    """Presses of the prior and of exploration in the first episode."""
    phases = result.summaries[0].phases
    return phases.count("prior"), phases.count("exploration")


def _window(result: SweepResult, metric: str, after: str) -> dict[str, tuple[np.ndarray, Any]]:
    """Policy -> (samples past the phase, per-episode curves from there); sample 0 is its end."""
    prior, exploration = _counts(result)
    start = (prior if after == "prior" else prior + exploration) - 1
    out: dict[str, tuple[np.ndarray, Any]] = {}
    if not all(metric in s.series for s in result.summaries):
        return out  # not measured (no no-information map of the beads mask)
    for policy, curves in result.curves(metric).items():
        curves = curves[:, max(start, 0) :]
        out[policy] = (np.arange(curves.shape[1]) + (0 if start >= 0 else 1), curves)
    return out


# Per-policy markers where the line style already tells two curves of one policy apart (Fig. 5b):
# then colour alone would tell the policies apart, which not every reader can see.
_MARKERS = ("o", "s", "^", "D", "v", "P", "X")


def _band(
    axes: Any,
    result: SweepResult,
    metric: str,
    after: str,
    log: bool = False,
    markers: bool = False,
    **style: Any,
) -> None:
    """Mean curve and a band of one std per policy (on a log axis: geometric, never <= 0)."""
    label = style.pop("label", "{policy}")
    for index, (policy, (k, curves)) in enumerate(_window(result, metric, after).items()):
        ink = colour(policy, index)
        lines = {"linestyle": line_style(policy, index), **style}
        if markers:
            every = max(1, k.size // 8)
            lines |= {"marker": _MARKERS[index % len(_MARKERS)], "markevery": every, "ms": 4}
        with np.errstate(all="ignore"):
            values = np.log(np.where(curves > 0, curves, np.nan)) if log else curves
            seen = np.isfinite(values).any(axis=0)
            mean = np.nanmean(values[:, seen], axis=0)
            std = np.nanstd(values[:, seen], axis=0, ddof=1) if curves.shape[0] > 1 else None
        k = k[seen]
        centre = np.exp(mean) if log else mean
        axes.plot(k, centre, color=ink, label=label.format(policy=policy), **lines)
        if std is not None and np.isfinite(std).any():
            low, high = (
                (np.exp(mean - std), np.exp(mean + std)) if log else (mean - std, mean + std)
            )
            if not log and metric == "mse_height":
                low = np.maximum(low, 0.0)  # a squared error is never negative
            axes.fill_between(k, low, high, color=ink, alpha=0.18, linewidth=0)


def _mark_mapping(axes: Any, result: SweepResult, after: str) -> None:
    """A dotted line where exploration ends and mapping starts."""
    prior, exploration = _counts(result)
    mapping = len(result.summaries[0].phases) - prior - exploration
    if after != "prior" or exploration == 0 or mapping == 0:
        return
    axes.axvline(exploration, color="0.35", linestyle=":", linewidth=1)
    axes.annotate(
        "exploration | mapping",
        (exploration, 1.0),
        xycoords=("data", "axes fraction"),
        xytext=(0, -10),
        textcoords="offset points",
        ha="center",
        fontsize="x-small",
        color="0.3",
    )


def _finish(axes: Any, xlabel: str, ylabel: str, title: str) -> None:
    axes.set(title=title, xlabel=xlabel, ylabel=ylabel)
    axes.legend(fontsize="small")
    axes.grid(alpha=0.3)


def _ce_warnings(result: SweepResult, mask: str) -> list[str]:
    """Policies whose mean cross-entropy at a checkpoint is no better than no information."""
    base = [s.baseline_ce[mask] for s in result.summaries if s.baseline_ce]
    found = []
    for policy, (k, curves) in _window(result, f"ce_{mask}", "prior").items():
        null = _window(result, f"null_ce_{mask}", "prior").get(policy)
        marks = []
        for mark in EXPLORATION_MARKS:
            if mark >= len(k) or not np.isfinite(curves[:, mark]).any():
                continue
            value = float(np.nanmean(curves[:, mark]))
            worse = bool(base) and value >= float(np.mean(base))
            if null is not None and np.isfinite(null[1][:, mark]).any():
                worse |= value >= float(np.nanmean(null[1][:, mark]))
            if worse:
                marks.append(f"+{mark}")
        if marks:
            found.append(f"{policy} at {', '.join(marks)}")
    return found


def draw_cross_entropy(result: SweepResult) -> Any:
    """Fig. 5a as a `Figure`: cross-entropy against both masks beside the no-information maps."""
    figure = new_figure(13, 4.8)
    warnings = []
    for axes, mask in zip(figure.subplots(1, 2), ("clusters", "beads"), strict=True):
        _band(axes, result, f"ce_{mask}", "prior")
        for index, (policy, (k, curves)) in enumerate(
            _window(result, f"null_ce_{mask}", "prior").items()
        ):
            seen = np.isfinite(curves).any(axis=0)
            if seen.any():
                mean = np.nanmean(curves[:, seen], axis=0)
                axes.plot(
                    k[seen], mean, "o", mfc="none", color=colour(policy, index), markersize=5,
                    label=f"{policy}: its presses, nothing felt",
                )  # fmt: skip
        base = [s.baseline_ce[mask] for s in result.summaries if s.baseline_ce]
        if base:
            axes.axhline(np.mean(base), color="0.4", linestyle=":", label="base-rate map")
        _mark_mapping(axes, result, "prior")
        if found := _ce_warnings(result, mask):
            warnings.append(f"{mask} mask: {'; '.join(found)}")
        axes.set(
            title=f"Cross-entropy, {mask} mask",
            xlabel="samples after the prior",
            ylabel="cross-entropy (nats)",
        )
        axes.grid(alpha=0.3)
    handles, labels = figure.axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside right center", fontsize="small")
    if warnings:
        text = "! no better than the base-rate map or its presses' map when nothing is felt: "
        figure.supxlabel(
            textwrap.fill(text + " | ".join(warnings), 150),
            fontsize="x-small",
            color=WARNING_COLOUR,
            ha="left",
            x=0.01,
        )
    figure.suptitle(f"Cross-entropy of the map: {context(result)}", fontsize="medium")
    return figure


def draw_uncertainty(result: SweepResult) -> Any:
    """Fig. 5b as a `Figure`: maximum (dashed) and mean (solid) latent variance, log axis."""
    figure = new_figure(7.5, 4.6)
    axes = figure.subplots()
    for metric, dash, name in (("var_max", "--", "max"), ("var_mean", "-", "mean")):
        label = "{policy} " + name
        _band(axes, result, metric, "prior", log=True, markers=True, linestyle=dash, label=label)
    axes.set_yscale("log")
    _mark_mapping(axes, result, "prior")
    bands = len(result.summaries) > len(result.policies())  # a band needs two episodes
    _finish(
        axes,
        "samples after the prior",
        "latent variance (log scale" + ("; band: geometric ± 1 sd)" if bands else ")"),
        "Uncertainty: max (dashed), mean (solid); a marker per policy",
    )
    figure.suptitle(context(result), fontsize="small")
    return figure


def draw_mse(result: SweepResult) -> Any:
    """Fig. 7 as a `Figure`: MSE of the fused height map during mapping."""
    figure = new_figure(7.5, 4.6)
    axes = figure.subplots()
    _band(axes, result, "mse_height", "exploration")
    _finish(axes, "mapping samples", "height MSE (mm$^2$)", "Mapping: height MSE")
    figure.suptitle(context(result), fontsize="small")
    return figure


def figure_cross_entropy(result: SweepResult, path: Path) -> Path:
    """Write Fig. 5a to ``path``."""
    return save(draw_cross_entropy(result), path)


def figure_uncertainty(result: SweepResult, path: Path) -> Path:
    """Write Fig. 5b to ``path``."""
    return save(draw_uncertainty(result), path)


def figure_mse(result: SweepResult, path: Path) -> Path:
    """Write Fig. 7 to ``path``."""
    return save(draw_mse(result), path)


def write_figures(
    result: SweepResult,
    examples: dict[str, EpisodeResult],
    directory: Path,
    fmt: str = "png",
) -> list[Path]:
    """Write every figure into ``directory`` as ``fmt`` (png, pdf or svg).

    The curves come from ``result``; each example episode (policy -> result) adds its maps and
    its topography, titled and named with its configuration and seed
    (``fig6_maps_proposed_c01_s0.png``, ``fig8_topography_proposed_c01_s0.png``): figures of
    two sweeps, or of two runs, then lie side by side without one replacing the other.
    """
    directory = Path(directory)
    paths = [
        figure_cross_entropy(result, directory / f"fig5a_cross_entropy.{fmt}"),
        figure_uncertainty(result, directory / f"fig5b_uncertainty.{fmt}"),
        figure_mse(result, directory / f"fig7_mse.{fmt}"),
    ]
    for policy, example in examples.items():
        summary = _example_summary(result, policy, example)
        configuration = summary.configuration if summary else None
        label = f"{policy} on {configuration}" if configuration else policy
        label = f"{label}, seed {example.seed}"
        stem = _file_part(f"{policy}_{configuration}" if configuration else policy)
        stem = f"{stem}_s{example.seed}"
        paths.append(figure_maps(example, directory / f"fig6_maps_{stem}.{fmt}", label))
        paths.append(figure_topography(example, directory / f"fig8_topography_{stem}.{fmt}", label))
    return paths


def _example_summary(
    result: SweepResult, policy: str, example: EpisodeResult
) -> EpisodeSummary | None:
    """The summary of the example episode: its policy and seed, the first configuration first.

    `explore.sweeps.reading.example_results` takes a sweep's first configuration.
    """
    same = [s for s in result.summaries if s.policy == policy and s.seed == example.seed]
    first = result.summaries[0].configuration if result.summaries else None
    return next((s for s in same if s.configuration == first), same[0] if same else None)


def _file_part(text: str) -> str:
    """``text`` fit for a file name: any run of other characters than ``[A-Za-z0-9._-]`` is -."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-") or "run"
