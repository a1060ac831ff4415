"""Reading results without running anything: a sweep, one run, or a folder of runs.

The tables, figures, viewer and exports take any of these, as ``palpate run`` and ``bench`` write.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from palpate.explore.errors import DataError
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.results import EpisodeResult, load_result
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.sweeps.sweep_files import SweepDirectory, read_manifest, read_summaries

__all__ = [
    "episode_directory",
    "example_results",
    "is_run_directory",
    "load_results",
    "load_sweep",
    "run_directories",
]


def load_sweep(directory: str | Path) -> SweepResult:
    """Read a sweep directory's finished episodes (in plan order) without running anything."""
    path = Path(directory)
    order = {key: i for i, key in enumerate(read_manifest(path).get("episodes", []))}
    summaries = {s.key: s for s in read_summaries(path)}
    ranked = sorted(summaries.values(), key=lambda s: order.get(s.key, len(order)))
    return SweepResult(path, ranked)


def is_run_directory(path: str | Path) -> bool:
    """Whether ``path`` holds a run rather than a sweep."""
    return RunDirectory.holds_run(path)


def load_results(directory: str | Path) -> SweepResult:
    """Read any result without running anything: a sweep, one run, or a folder of runs.

    A folder of runs is what ``palpate run --policy a,b`` writes (one run directory per policy).

    Raises:
        DataError: ``directory`` holds none of these.
    """
    path = Path(directory)
    if SweepDirectory.holds_sweep(path):
        return load_sweep(path)
    runs = [path] if is_run_directory(path) else []
    if not runs and path.is_dir():
        runs = sorted((p for p in path.iterdir() if is_run_directory(p)), key=_asked_order)
    if not runs:
        raise DataError(_nothing_there(path))
    summaries = []
    for run in runs:
        result = load_result(run)
        name = str(result.policy.get("name", run.name))
        wall_s = float(_summary_field(run, "wall_time_s", 0.0))
        # The plate's name when the command that ran it noted one, else the folder's.
        noted = RunDirectory(run).read_origin().get("configuration")
        plate = str(noted or (path.name if run != path else run.name))
        summaries.append(EpisodeSummary.from_result(result, run.name, plate, name, wall_s))
    return SweepResult(path, summaries)


def _nothing_there(path: Path) -> str:
    """Why ``path`` holds nothing to read: a run without its ``run.json`` is named as such."""
    candidates = [path, *(sorted(p for p in path.iterdir() if p.is_dir()) if path.is_dir() else [])]
    for candidate in candidates:
        if (candidate / "steps.jsonl").is_file() or (candidate / "touches").is_dir():
            return (
                f"{candidate / 'run.json'} is missing: the presses recorded there cannot be "
                "read without it (restore it)"
            )
    return f"{path} holds no palpate run or sweep"


def _asked_order(run: Path) -> tuple[int, str]:
    """A folder's runs in the order ``palpate run --policy a,b`` was asked (then by name)."""
    order = RunDirectory(run).read_origin().get("order")
    return (order if isinstance(order, int) else 1 << 30, run.name)


def run_directories(directory: str | Path) -> dict[str, Path]:
    """The run directories ``directory`` holds, by label.

    A sweep's episodes go by key, a folder of runs by name, one run by its own name.

    Raises:
        DataError: ``directory`` holds none of these.
    """
    path = Path(directory)
    if SweepDirectory.holds_sweep(path):
        sweep = SweepDirectory(path)
        return {key: sweep.episode_dir(key) for key in sweep.finished()}
    if is_run_directory(path):
        return {path.name: path}
    runs = sorted(p for p in path.iterdir() if is_run_directory(p)) if path.is_dir() else []
    if not runs:
        raise DataError(_nothing_there(path))
    return {run.name: run for run in runs}


def episode_directory(sweep_dir: str | Path, key: str) -> Path:
    """The run directory of episode ``key`` inside a sweep directory."""
    return SweepDirectory(Path(sweep_dir)).episode_dir(key)


def _summary_field(run: Path, key: str, default: Any) -> Any:
    directory = RunDirectory.open(run)
    return directory.read_summary().get(key, default) if directory.is_complete() else default


def example_results(result: SweepResult) -> dict[str, EpisodeResult]:
    """The episode per policy whose maps the figures show: first configuration, first seed."""
    if not result.summaries:
        return {}
    if SweepDirectory.holds_sweep(result.directory):
        sweep = SweepDirectory(result.directory)
        first = result.summaries[0].configuration
        seed = min(s.seed for s in result.summaries if s.configuration == first)
        chosen = [s for s in result.summaries if s.configuration == first and s.seed == seed]
        return {s.policy: load_result(sweep.episode_dir(s.key)) for s in chosen}
    if is_run_directory(result.directory):
        return {result.summaries[0].policy: load_result(result.directory)}
    return {s.policy: load_result(result.directory / s.key) for s in result.summaries}
