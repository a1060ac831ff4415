"""The tables of results (one run, several policies, a sweep): every command prints these.

`summary_table` compares how well the policies find the beads, each beside the map its presses
give when nothing is felt; `checkpoint_table` gives every metric at the paper's sample counts;
`time_table` says where the time went.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from palpate.explore.method.settings import EXPLORATION_MARKS, MAPPING_MARKS
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.views.tables import Cell, Report, Row, Table, render_text

__all__ = [
    "checkpoint_report",
    "checkpoint_table",
    "mark_index",
    "summary_report",
    "summary_table",
    "time_report",
    "time_table",
]


def mark_index(summary: EpisodeSummary, after: str, k: int) -> int | None:
    """Press index ``k`` samples past the prior or the exploration (None past the end).

    Args:
        summary: The episode.
        after: ``"prior"`` or ``"exploration"``.
        k: Samples past the end of that phase; 0 is the state at its end.
    """
    phases = summary.phases
    if after == "prior":
        start = phases.count("prior")
    else:
        start = phases.count("prior") + phases.count("exploration")
    index = start + k - 1
    return index if 0 <= index < len(phases) else None


def _values(summaries: Sequence[EpisodeSummary], metric: str, after: str, k: int) -> np.ndarray:
    values = []
    for s in summaries:
        index = mark_index(s, after, k)
        series = s.series.get(metric)
        if index is not None and series is not None and not math.isnan(series[index]):
            values.append(series[index])
    return np.array(values)


def _cell(values: np.ndarray, digits: int = 3, undefined: bool = False, flag: bool = False) -> Cell:
    """Mean ± std over the episodes' values (one value alone; ``-`` or ``n/a`` for none)."""
    mark = "!" if flag else ""
    if values.size == 0:
        return Cell(("n/a" if undefined else "-") + mark, flag=flag)
    mean = float(values.mean())
    if values.size == 1:
        return Cell(f"{mean:.{digits}f}{mark}", mean, None, 1, flag)
    std = float(values.std(ddof=1))
    return Cell(f"{mean:.{digits}f} ± {std:.{digits}f}{mark}", mean, std, int(values.size), flag)


def _block(
    result: SweepResult,
    title: str,
    metric: str,
    after: str,
    marks: Sequence[int],
    digits: int,
    better: int = 0,
    base: float | None = None,
) -> tuple[Table | None, bool]:
    """One metric's table (with its no-information rows), or None if never measured.

    With ``better`` (+1 larger, -1 smaller), a policy's cell no better than its presses' map
    when nothing is felt, or than the ``base`` value, is marked ``!``; the flag says if any was.
    """
    label = "prior" if after == "prior" else "exploration"
    # A short budget's episodes end before the later marks: no column of "-" for them.
    marks = [k for k in marks if any(mark_index(s, after, k) is not None for s in result.summaries)]
    if not marks:
        return None, False
    rows: list[Row] = []
    measured = flagged = False
    for policy, chosen in _by_policy(result).items():
        nulls = [_values(chosen, f"null_{metric}", after, k) for k in marks]
        for name, series in ((policy, metric), ("  felt nothing", f"null_{metric}")):
            if not any(series in s.series for s in chosen):
                continue
            values = [_values(chosen, series, after, k) for k in marks]
            measured |= series == metric and any(v.size for v in values)
            undefined = _undefined(chosen, metric)
            cells = []
            for value, null in zip(values, nulls, strict=True):
                mark = bool(series == metric and better and _flag(value, null, base, better))
                flagged |= mark
                cells.append(_cell(value, digits, undefined, mark))
            key = policy if series == metric else f"{policy}/felt nothing"
            rows.append(Row(name, tuple(cells), key))
    if not measured:
        return None, False
    table = Table(
        f"checkpoints/{metric}",
        ("policy", *(f"+{k}" for k in marks)),
        tuple(rows),
        title=f"{title} (samples past the {label})",
    )
    return table, flagged


def _flag(value: np.ndarray, null: np.ndarray, base: float | None, better: int) -> bool:
    """Whether ``value`` is no better than its no-information map or the base-rate value."""
    if not value.size:
        return False
    worse = bool(null.size) and _not_better(value, null, better)
    if base is not None:
        worse |= _not_better(value, np.array([base]), better)
    return worse


def _last(summaries: Sequence[EpisodeSummary], metric: str) -> np.ndarray:
    """A metric after each episode's last press (episodes that measured it there)."""
    values = [s.series[metric][-1] for s in summaries if s.phases and metric in s.series]
    return np.array([v for v in values if not math.isnan(v)])


# (header, metric, at +16 or at the end, digits, better: +1 larger, -1 smaller, 0 no flag)
_COLUMNS = (
    ("AP +16", "ap_clusters", 16, 3, 1),
    ("IoU +16", "iou_clusters", 16, 3, 1),
    ("recall +16", "recall_groups", 16, 2, 1),
    ("AP end", "ap_clusters", None, 3, 1),
    ("IoU end", "iou_clusters", None, 3, 1),
    ("recall end", "recall_groups", None, 2, 1),
    ("FP mm2 end", "fp_area_mm2", None, 0, 0),
    ("CE +16", "ce_clusters", 16, 3, -1),
)


def _at(rows: Sequence[EpisodeSummary], metric: str, k: int | None) -> np.ndarray:
    return _values(rows, metric, "prior", k) if k is not None else _last(rows, metric)


def summary_table(result: SweepResult) -> str:
    """`summary_report` as the fixed-width text the commands print."""
    return render_text(summary_report(result))


def summary_report(result: SweepResult) -> Report:
    """One row per policy: how well its map finds the beads after +16 samples and at the end.

    Below each policy, the map its own presses give when none felt anything: a number that
    map matches says nothing about finding objects (``!`` marks it). Values are means over the
    policy's episodes (± std when there are several); ``-`` marks a metric never measured
    there, ``n/a`` one the plates cannot define (recall on an empty plate).
    """
    if not result.summaries:
        return Report((), ("no finished episodes",))
    groups = _by_policy(result)
    names = ["presses", *(c[0] for c in _COLUMNS), "MSE mm2", "wall s", "rig min"]
    # Every header and cell keeps a space before it ("± std" cells are the widest).
    width = 16 if any(len(rows) > 1 for rows in groups.values()) else 10
    width = max(width, max(len(name) for name in names) + 1)
    lines: list[Row] = []
    flagged = False
    for policy, rows in groups.items():
        presses = sorted({len(s.phases) for s in rows})
        span = "-".join(str(n) for n in presses[:: max(len(presses) - 1, 1)])  # 152, 98-152
        cells = [Cell(span, float(np.mean(presses)), None, len(rows))]
        null_cells = [Cell("")]
        for _, metric, k, digits, better in _COLUMNS:
            value, null = _at(rows, metric, k), _at(rows, f"null_{metric}", k)
            mark = bool(better and value.size and null.size and _not_better(value, null, better))
            flagged |= mark
            cells.append(_cell(value, digits, _undefined(rows, metric), mark))
            null_cells.append(_cell(null, digits, _undefined(rows, metric)) if better else Cell(""))
        cells += [
            _cell(_last(rows, "mse_height")),
            _cell(np.array([s.wall_s for s in rows]), 1),
            _cell(_last(rows, "rig_time_s") / 60.0, 1),
        ]
        lines.append(Row(policy, tuple(cells), policy))
        lines.append(Row("  felt nothing", tuple(null_cells), f"{policy}/felt nothing"))
    notes = []
    baselines = [s.baseline_ce for s in result.summaries if s.baseline_ce]
    if baselines:
        clusters = _cell(np.array([b["clusters"] for b in baselines])).text
        beads = _cell(np.array([b["beads"] for b in baselines])).text
        notes.append(f"base-rate map (predicts nothing): CE clusters {clusters}, beads {beads}")
    if flagged:
        notes.append("! no better than the map of the same presses that felt nothing")
    table = Table(
        "summary",
        ("policy", *names),
        tuple(lines),
        notes=tuple(notes),
        cell_width=width,
        rule=True,
    )
    return Report((table,))


def _not_better(value: np.ndarray, null: np.ndarray, better: int) -> bool:
    return bool(better * (float(np.mean(value)) - float(np.mean(null))) <= 0)


def _undefined(rows: Sequence[EpisodeSummary], metric: str) -> bool:
    """Whether ``metric`` is undefined on every plate of ``rows`` (recall without groups)."""
    return metric in ("recall_groups", "iou_clusters", "ap_clusters") and all(
        s.groups == 0 for s in rows
    )


def _by_policy(result: SweepResult) -> dict[str, list[EpisodeSummary]]:
    return {p: [s for s in result.summaries if s.policy == p] for p in result.policies()}


def checkpoint_table(result: SweepResult) -> str:
    """`checkpoint_report` as the fixed-width text the commands print."""
    return render_text(checkpoint_report(result))


def checkpoint_report(result: SweepResult) -> Report:
    """The metrics at the paper's sample counts, mean ± std over episodes (one value per run).

    Finding the beads (average precision, share of bead groups found, IoU, false-positive area)
    comes with each policy's no-information reference (its presses, nothing felt); then the
    paper's cross-entropies beside the base-rate map, the variances and the height MSE.
    """
    if not result.summaries:
        return Report((), ("no finished episodes",))
    episodes = len(result.summaries)
    configs = len({s.configuration for s in result.summaries})
    blocks: list[tuple] = [
        ("Average precision of p, clusters mask", "ap_clusters", "prior", EXPLORATION_MARKS, 3, 1),
        ("Share of bead groups found (p > 0.5)", "recall_groups", "prior", EXPLORATION_MARKS, 2, 1),
        ("IoU of p > 0.5, clusters mask", "iou_clusters", "prior", EXPLORATION_MARKS, 3, 1),
        ("False-positive area, mm^2", "fp_area_mm2", "prior", EXPLORATION_MARKS, 0),
    ]
    for mask in ("clusters", "beads"):
        base = np.array([s.baseline_ce[mask] for s in result.summaries if s.baseline_ce])
        title = f"Cross-entropy, {mask} mask (base-rate map {_cell(base).text})"
        reference = float(base.mean()) if base.size else None
        blocks.append((title, f"ce_{mask}", "prior", EXPLORATION_MARKS, 3, -1, reference))
    blocks += [
        ("Max latent variance", "var_max", "prior", EXPLORATION_MARKS, 2),
        ("Mean latent variance", "var_mean", "prior", EXPLORATION_MARKS, 2),
        ("Height MSE, mm^2", "mse_height", "exploration", MAPPING_MARKS, 3),
    ]
    counts = f"{_plural(episodes, 'episode')} over {_plural(configs, 'configuration')}"
    heading = f"{counts}; mean ± std over episodes" if episodes > 1 else counts
    tables: list[Table] = []
    flagged = False
    for block in blocks:
        table, marked = _block(result, *block)
        flagged |= marked
        if table is not None:
            tables.append(table)
    notes = ("! no better than its presses' map when nothing is felt, or the base rate",)
    return Report(tuple(tables), (heading,), notes if flagged else ())


def _plural(count: int, noun: str) -> str:
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def time_table(result: SweepResult) -> str:
    """`time_report` as the fixed-width text the commands print."""
    return render_text(time_report(result))


def time_report(result: SweepResult) -> Report:
    """Where the time went: simulation (press), perception, GP (fit + plan), metrics, the rest.

    Shares are of the episodes' wall time; what the per-press stages do not time (writing the
    run directory and its map snapshots, building the scene, the final maps) is "other".
    """
    timing = result.timing()
    parts = {
        "simulation (press)": timing["press_s"],
        "perception": timing["perceive_s"],
        "GP refit": timing["fit_s"],
        "planning": timing["plan_s"],
        "metrics": timing["metrics_s"],
    }
    staged = sum(parts.values())
    episode_wall = sum(s.wall_s for s in result.summaries)
    if episode_wall > staged:
        parts["other (untimed)"] = episode_wall - staged
    total = max(episode_wall, staged) or 1.0
    rows = [
        Row(name, (Cell.number(seconds, 1), Cell.number(seconds / total, 1, "%")))
        for name, seconds in parts.items()
    ]
    rows.append(Row("episodes (sum)", (Cell.number(episode_wall, 1),)))
    table = Table(
        "time",
        ("stage", "total s", "share"),
        tuple(rows),
        label_width=26,
        widths=(9, 7),
        separator=" ",
    )
    return Report((table,))
