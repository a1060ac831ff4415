"""``palpate bench`` and ``palpate report``: sweeps of policies over plates and seeds, and tables.

``bench`` streams episodes into a sweep directory (rerun to resume); ``report`` reads any result.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from palpate.cli.bench_plan import foam_of, replay_source, sweep_plan
from palpate.cli.options import add_episode_options, add_foam_option, plural, storage_message
from palpate.cli.view import replay_into
from palpate.cli.watching import add_view_options
from palpate.explore.errors import ConfigurationError, StorageError, WorkerLost
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.lock import DirectoryLock
from palpate.explore.sweeps.experiment import StaleEpisodes, SweepPlan, SweepStart, run_sweep
from palpate.explore.sweeps.reading import (
    episode_directory,
    example_results,
    load_results,
    run_directories,
)
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.views.live import Viewer, open_viewer
from palpate.explore.views.report import checkpoint_report, summary_report, time_report
from palpate.explore.views.tables import TABLE_FORMATS, combine, render, render_text

__all__ = ["add_bench", "add_figure_options", "add_report"]

FIGURE_FORMATS = ("png", "pdf", "svg")


def add_figure_options(parser: argparse.ArgumentParser) -> None:
    """``--format`` (the tables'), ``--no-figures`` and ``--figure-format``."""
    parser.add_argument(
        "--format",
        choices=TABLE_FORMATS + FIGURE_FORMATS,
        default="text",
        help="how the tables are printed: text (default), csv (one row per cell), json or md; "
        "png, pdf or svg still name the figure format (as --figure-format)",
    )
    parser.add_argument("--no-figures", action="store_true", help="print the tables only")
    parser.add_argument("--figure-format", choices=FIGURE_FORMATS, help="figure file format (png)")


def _formats(args: argparse.Namespace) -> tuple[str, str]:
    """The tables' format and the figures' (``--format pdf`` was the figures' before)."""
    if args.format in FIGURE_FORMATS:
        return "text", args.figure_format or args.format
    return args.format, args.figure_format or "png"


def add_bench(sub: argparse._SubParsersAction) -> None:
    """Add ``bench``."""
    bench = sub.add_parser(
        "bench",
        help="benchmark policies against random over configurations and seeds",
        description="Run every (configuration, policy, seed) episode in the testbed, stream the "
        "results into a sweep directory (rerun to resume), print the table and draw the "
        "paper's figures.",
    )
    bench.add_argument(
        "--configs",
        metavar="C[,C]",
        help="bundled names, plate files, 'bundled' (the ten, the default) or 'heldout' (two "
        "plates of each shape family, drawn from the held-out seed)",
    )
    bench.add_argument("--seeds", type=int, metavar="N", help="seeds 0..N-1 (3)")
    bench.add_argument(
        "--policies",
        metavar="P[,P]",
        help="methods to compare (default proposed,random; 'all' for every one: "
        "palpate bench --list)",
    )
    bench.add_argument("--list", action="store_true", help="list the methods and exit")
    bench.add_argument(
        "--quick",
        action="store_true",
        help="a first look: 3 configurations, 1 seed, budget 8,16,32",
    )
    bench.add_argument(
        "--out",
        metavar="DIR",
        help="sweep directory (default runs/bench, with --quick runs/bench-quick); a rerun "
        "takes the plan recorded there",
    )
    bench.add_argument(
        "--workers", type=int, metavar="N", help="worker processes (default: one per CPU)"
    )
    bench.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="Dask scheduler to run on (default: $DASK_SCHEDULER_ADDRESS, else local processes)",
    )
    bench.add_argument("--inline", action="store_true", help="run in this process (debugging)")
    bench.add_argument(
        "--replay",
        metavar="RUN_DIR",
        help="run every episode on a replay of RUN_DIR (a raster: palpate rig raster) instead "
        "of the simulated testbed",
    )
    bench.add_argument(
        "--replay-radius", type=float, metavar="MM", help="the replay's radius (see palpate rig)"
    )
    bench.add_argument(
        "--redo-changed",
        action="store_true",
        help="run again the recorded episodes whose plate, policy or settings changed (the old "
        "ones are kept in OUT/superseded/)",
    )
    add_figure_options(bench)
    add_episode_options(bench, seed=False)
    add_foam_option(bench)
    add_view_options(bench, snapshots=False)
    bench.set_defaults(handler=_bench)


def add_report(sub: argparse._SubParsersAction) -> None:
    """Add ``report``."""
    report = sub.add_parser(
        "report",
        help="table and figures from a run or sweep directory",
        description="Print the comparison table and draw the paper's figures from a run "
        "directory (palpate run) or a sweep directory (palpate bench); nothing is rerun.",
    )
    report.add_argument("directory", metavar="DIR")
    add_figure_options(report)
    report.set_defaults(handler=_report_command)


def _rig_factory(origin: dict[str, Any]) -> Callable[..., Any]:
    replay = replay_source(origin)
    if replay is not None:
        from palpate.explore.offline.replay import ReplayFactory

        return ReplayFactory(str(replay), origin.get("replay_radius"))
    from palpate.sim.rig import calibrated_rig

    return calibrated_rig(foam_of(origin))


def _bench(args: argparse.Namespace) -> int:
    from palpate.explore.method.catalog import METHODS

    if args.list:
        for name, method in METHODS.items():
            print(f"{name:<16}{method.summary}{'' if method.fixed else ' (as the paper)'}")
        return 0
    if args.workers is not None and args.workers < 1:
        raise ConfigurationError(f"--workers must be at least 1, got {args.workers}")
    # A first look and the paper's comparison keep apart: a rerun takes the plan it finds.
    args.out = args.out or ("runs/bench-quick" if args.quick else "runs/bench")
    scheduler = args.scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    engine = "inline" if args.inline else ("dask" if scheduler else "process")
    with DirectoryLock(args.out, "palpate bench"):  # one writer, before the plan is read
        plan, origin = sweep_plan(args)
        result = _sweep(args, plan, origin, scheduler, engine)
    print(f"wall time {result.wall_s:.1f} s", file=_chatter(args))
    return _report(result, args)


def _sweep(
    args: argparse.Namespace,
    plan: SweepPlan,
    origin: dict[str, Any],
    scheduler: str | None,
    engine: str,
) -> SweepResult:
    """Run (or resume) the sweep with its feedback; ``continue with`` on a stop."""
    feedback = _Feedback(args, plan, engine)
    try:
        return run_sweep(
            plan,
            args.out,
            _rig_factory(origin),
            engine=engine,
            workers=args.workers,
            scheduler=scheduler,
            on_start=feedback.start,
            on_episode=feedback.episode,
            on_presses=feedback.presses,
            redo_changed=args.redo_changed,
            origin=origin,
        )
    except StaleEpisodes as stale:
        them = "it" if len(stale.keys) == 1 else "them"
        raise ConfigurationError(
            f"{args.out}: {plural(len(stale.keys), 'episode')} ({_first(stale.keys)}) ran with "
            f"another {' and '.join(stale.parts)} than this sweep would run now; nothing was "
            f"changed: rerun with --redo-changed to set {them} aside (in "
            f"{Path(args.out) / 'superseded'}) and run {them} again, or choose another --out"
        ) from None
    except WorkerLost as error:
        raise WorkerLost(f"{error}; continue with: {_again(args)}", error.keys) from None
    except OSError as error:
        raise StorageError(f"{storage_message(error)}; continue with: {_again(args)}") from None
    finally:
        feedback.close()


def _again(args: argparse.Namespace) -> str:
    """The command that continues this sweep (it reads the plan from the sweep directory)."""
    return f"palpate bench --out {args.out}" + (" --inline" if args.inline else "")


def _first(keys: tuple[str, ...], shown: int = 3) -> str:
    more = len(keys) - shown
    return ", ".join(keys[:shown]) + (f" and {more} more" if more > 0 else "")


class _Feedback:
    """What ``bench`` shows while it runs: the header, a per-press bar, the viewer."""

    def __init__(self, args: argparse.Namespace, plan: SweepPlan, engine: str) -> None:
        self.args, self.plan, self.engine = args, plan, engine
        self.bar: Any = None
        self.viewer: Viewer | None = None

    def start(self, start: SweepStart) -> None:
        """Print the header once the sweep directory and the engine are checked."""
        from tqdm import tqdm

        plan, budget = self.plan, self.plan.budget
        counts = (
            plural(len(plan.configurations), "configuration"),
            plural(len(plan.policies), "policy", "policies"),
            plural(len(plan.seeds), "seed"),
        )
        out = _chatter(self.args)
        print(
            f"{plural(start.total, 'episode')} ({' x '.join(counts)}), budget "
            f"{budget.prior}+{budget.exploration}+{budget.mapping}, engine {self.engine}; "
            f"sweep in {self.args.out}",
            file=out,
        )
        if start.finished:
            skipped = f"{start.finished} of {start.total} finished before (skipped)"
            print(f"{skipped}; {start.to_run} to run", file=out)
        if start.redone:
            they = "it" if start.redone == 1 else "they"
            folder = Path(self.args.out) / "superseded"
            print(
                f"{plural(start.redone, 'episode')} changed since {they} ran: set aside in "
                f"{folder} and run again",
                file=out,
            )
        self.bar = tqdm(
            total=start.presses, unit="press", file=sys.stderr, disable=None, leave=False
        )
        self.viewer = open_viewer(self.args.view, f"palpate bench {self.args.out}")

    def presses(self, done: int, total: int) -> None:
        """Move the bar to ``done`` of ``total`` presses."""
        if self.bar is not None:
            self.bar.total, self.bar.n = total, done
            self.bar.refresh()

    def episode(self, summary: EpisodeSummary, done: int, total: int) -> None:
        """Name the episode that finished; replay it into the viewer."""
        if self.bar is not None:
            self.bar.set_postfix_str(f"{done}/{total} {summary.key}", refresh=True)
        if self.viewer is not None:
            # Episodes run in workers: each is replayed from its run directory as it finishes.
            replay_into(self.viewer, summary.key, episode_directory(self.args.out, summary.key))

    def close(self) -> None:
        """Remove the bar and close the viewer."""
        if self.bar is not None:
            self.bar.close()
        if self.viewer is not None:
            self.viewer.close()


def _report_command(args: argparse.Namespace) -> int:
    result = load_results(Path(args.directory))
    for run_dir in run_directories(args.directory).values():
        run = RunDirectory(run_dir)
        if not run.is_complete():
            print(
                f"{run_dir} is unfinished: {plural(run.touch_count(), 'press')} recorded and no "
                "final maps (resume it to finish)",
                file=_chatter(args),
            )
    return _report(result, args)


def _report(result: SweepResult, args: argparse.Namespace) -> int:
    """Print the tables in the format asked (alone on stdout unless text) and draw the figures."""
    tables, figures = _formats(args)
    reports = [summary_report(result), checkpoint_report(result), time_report(result)]
    if tables == "text":
        print("\n\n".join(render_text(r) for r in reports))
    else:
        print(render(combine(reports), tables))
    if not args.no_figures and result.summaries:
        from palpate.explore.views.figures import write_figures

        paths = write_figures(
            result, example_results(result), result.directory / "figures", figures
        )
        print(f"figures: {', '.join(str(p) for p in paths)}", file=_chatter(args))
    return 0


def _chatter(args: argparse.Namespace) -> TextIO:
    """Where lines other than the tables go: stdout for text, stderr when a script reads it."""
    return sys.stdout if _formats(args)[0] == "text" else sys.stderr
