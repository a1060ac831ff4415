"""``palpate view``: replay recorded runs into a Rerun viewer or an .rrd file; nothing is pressed.

The classifier is refitted press by press from the recorded observations, so the viewer shows the
run's own maps, candidates and curves; touches recorded with images show the sensor too.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from palpate.explore.method.settings import EpisodeSettings
from palpate.explore.playback import replay_run
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.sweeps.reading import run_directories
from palpate.explore.views.live import Viewer, open_viewer

__all__ = ["add_view", "replay_into"]


def add_view(sub: argparse._SubParsersAction) -> None:
    """Add ``view``."""
    view = sub.add_parser(
        "view",
        help="replay recorded runs into a Rerun viewer or an .rrd file (nothing is pressed)",
        description="Replay a run directory (or a folder of runs, or a sweep) press by press "
        "into Rerun: a spawned viewer, a viewer at a URL, or an .rrd file. Needs the [viz] extra.",
    )
    view.add_argument("directory", metavar="RUN_DIR")
    view.add_argument(
        "--to",
        default="spawn",
        metavar="TARGET",
        help="spawn (default), rerun+http://HOST:PORT/proxy, or FILE.rrd",
    )
    view.set_defaults(handler=_view)


def replay_into(viewer: Viewer, label: str, run_dir: Path) -> int:
    """Replay one run directory into ``viewer`` under ``label``; the presses replayed."""
    settings = RunDirectory.open(run_dir).config.get("settings", {})
    step = float(settings.get("metric_step_mm", EpisodeSettings.metric_step_mm))
    return replay_run(run_dir, [viewer.episode(label, step)])


def _view(args: argparse.Namespace) -> int:
    runs = run_directories(args.directory)
    viewer = open_viewer(args.to, f"palpate view {args.directory}")
    assert viewer is not None
    try:
        counts = {label: replay_into(viewer, label, path) for label, path in runs.items()}
    finally:
        viewer.close()
    shown = ", ".join(f"{label} ({n} presses)" for label, n in counts.items())
    print(f"view: {shown} -> {args.to}")
    return 0
