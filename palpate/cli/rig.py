"""``palpate rig``: an episode on the live GRBL rig (or the emulator), or replayed from a raster.

After a stop that keeps the run directory, one line says how many presses are recorded and the
command that continues the run; the settings come from the run directory.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from palpate.cli.options import (
    Progress,
    add_episode_options,
    add_repress_option,
    configuration_path,
    episode_request,
    plural,
    refuse_disagreements,
    refuse_gap,
    stopped_by_storage,
    writable_directory,
)
from palpate.cli.origin import RIG_OPTIONS, RunOrigin, given_options, settle_options
from palpate.cli.rig_tools import add_connection_options, add_rig_tools, note_session
from palpate.cli.watching import Watch, add_ask_option, add_view_options
from palpate.explore.episode import run_episode
from palpate.explore.errors import ConfigurationError, PalpateError, RigError, StorageError
from palpate.explore.method.metrics import RigTimeModel
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.lock import DirectoryLock
from palpate.explore.runs.results import EpisodeResult
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.views.operator import OperatorStop
from palpate.explore.views.report import checkpoint_table, summary_table

if TYPE_CHECKING:
    from palpate.cli.options import EpisodeRequest
    from palpate.explore.rig import Grid, GroundTruth, GroundTruthSource, Rig
    from palpate.hardware.rig import CncRig

__all__ = ["add_rig"]


def add_rig(sub: argparse._SubParsersAction) -> None:
    """Add ``rig`` and its actions (``check``, ``setup``, ``calibrate``, ``raster``)."""
    rig = sub.add_parser(
        "rig",
        help="run an episode on the live CNC rig (or the fake:// emulator, or a replay)",
        description="Run one exploration-and-mapping episode on the GRBL rig, recording every "
        "press in a run directory. After a position-losing alarm or a lost link it stops and "
        "says how to re-home and resume; `palpate rig --port fake:// --camera synthetic` is a "
        "dry run against the emulator, and `palpate rig --replay RUN_DIR` answers every press "
        "from a recorded raster instead of a machine.",
    )
    add_connection_options(rig, required=False)
    rig.add_argument("--resume", metavar="RUN_DIR", help="continue RUN_DIR at its next press")
    rig.add_argument("--out", metavar="DIR", help="run directory (default runs/rig-TIME-sSEED)")
    rig.add_argument(
        "--plate",
        metavar="NAME|FILE",
        help="the plate file of the beads placed: ground truth for metrics, and what "
        "--camera synthetic feels",
    )
    rig.add_argument(
        "--policy", metavar="P", help="a method (default proposed; palpate bench --list)"
    )
    rig.add_argument("--no-images", action="store_true", help="do not store depth images")
    add_repress_option(rig)
    rig.add_argument(
        "--replay",
        metavar="RUN_DIR",
        help="no machine: answer each press with the nearest press recorded in RUN_DIR",
    )
    rig.add_argument(
        "--replay-radius",
        type=float,
        metavar="MM",
        help="refuse a press farther than MM from every recorded one (default: half the "
        "recording's cell diagonal)",
    )
    add_episode_options(rig)
    add_view_options(rig)
    add_ask_option(rig)
    rig.set_defaults(handler=_rig)
    add_rig_tools(rig.add_subparsers(dest="rig_action", metavar="ACTION"))


def _continue_command(args: argparse.Namespace, run_dir: Path) -> str:
    """The command that continues this run (or starts it again if it never began).

    A begun run's command is built from its record (``origin.json``): the resume takes every
    option from it anyway, and given again they agree. On a live rig it homes first: a new
    process has no reason of its own to trust the position (`CncRig` refuses to move without
    ``--home`` or ``--trust-position``).
    """
    if not RunDirectory.holds_run(run_dir):
        return _again(args)
    words = ["palpate", "rig", "--resume", str(run_dir)]
    if args.replay:
        words += ["--replay", str(args.replay)]
    else:
        from palpate.hardware.emulator.protocol_fake import without_faults

        words += ["--port", without_faults(args.port), "--camera", str(args.camera)]
    origin = RunOrigin.read(run_dir)
    if origin is not None and origin.options:
        shown = {k: v for k, v in RIG_OPTIONS.items() if k != "replay"}
        words += origin.command_words(shown)
    else:  # recorded before origins kept the options: those of this command
        for option in ("config", "plate"):
            if getattr(args, option):
                words += [f"--{option}", str(getattr(args, option))]
        if getattr(args, "beyond_travel", False):
            words.append("--beyond-travel")
    if not args.replay:
        words.append("--home")
    return shlex.join(words)


def _rig(args: argparse.Namespace) -> int:
    seed = 0 if args.seed is None else args.seed
    default_dir = f"runs/rig-{time.strftime('%Y%m%d-%H%M%S')}-s{seed}"
    run_dir = Path(args.resume or args.out or default_dir)
    if args.resume and not RunDirectory.holds_run(run_dir):
        raise ConfigurationError(f"{run_dir} holds no run to resume")
    # A resume takes the options left out from the run's record (the port and camera too).
    args.recorded_differ = (
        settle_options(args, RunOrigin.read(run_dir), RIG_OPTIONS) if args.resume else []
    )
    if not args.replay and (not args.port or not args.camera):
        raise ConfigurationError("palpate rig needs --port URL and --camera SOURCE (or --replay)")
    writable_directory(run_dir, "--resume" if args.resume else "--out")
    with DirectoryLock(run_dir, "palpate rig"):  # one writer, before the run is read
        refuse_gap(run_dir, args.repress)
        return _rig_run(args, run_dir)


def _rig_run(args: argparse.Namespace, run_dir: Path) -> int:
    """Run (or resume) the episode into ``run_dir`` and print its table, or say how to go on."""
    steps = _RigSteps(Progress(0, "rig"))
    try:
        result, wall_s = _rig_episode(args, run_dir, steps)
    except (StorageError, RigError) as error:
        raise _stopped(error, args, run_dir, steps) from error
    except KeyboardInterrupt:
        # Interrupted while homing (no rig yet), the machine is stopped but not homed.
        lost = args.home if steps.rig is None else getattr(steps.rig, "lost", None) is not None
        state = "its position is lost: re-home and" if lost else "the machine is stopped;"
        print(
            f"palpate: interrupted; {_kept(run_dir, steps)}; {state} "
            f"continue with: {_continue_command(args, run_dir)}",
            file=sys.stderr,
        )
        return 130
    except OperatorStop as stop:
        print(
            f"rig: {stop}; the presses before it are "
            f"recorded in {run_dir}; continue with: {_continue_command(args, run_dir)} --ask"
        )
        return 0
    finally:
        steps.progress.close()
    print(f"rig: {plural(len(result.steps), 'press')} -> {run_dir}")
    if result.truth is None:
        print(
            "no ground truth (give --plate FILE, the plate file of the beads you placed): "
            "the map metrics below stay empty"
        )
    policy = str(result.policy.get("name", args.policy or "proposed"))
    summary = EpisodeSummary.from_result(result, run_dir.name, "rig", policy, wall_s)
    table = SweepResult(run_dir, [summary])
    print(summary_table(table))
    print()
    print(checkpoint_table(table))
    return 0


def _stopped(
    error: StorageError | RigError, args: argparse.Namespace, run_dir: Path, steps: _RigSteps
) -> PalpateError:
    """``error`` with where the run stands and the command that continues it."""
    from palpate.hardware.errors import PositionLost

    again = _continue_command(args, run_dir)
    if not RunDirectory.holds_run(run_dir):
        # Refused before the run began (a port or camera that does not open, a board it will
        # not trust): nothing to continue; the command, corrected, starts it.
        if isinstance(error, PositionLost):
            return PositionLost(
                error.reason, f"nothing ran; home it and start with: {_again(args)}"
            )
        return error
    if isinstance(error, StorageError):
        return stopped_by_storage(error, run_dir, again)
    if isinstance(error, PositionLost):
        return PositionLost(
            error.reason, f"{_kept(run_dir, steps)}; re-home and continue with: {again}"
        )
    # The machine was stopped and retracted with its position kept (a long hold, a timeout, a
    # depth model that hung): say where the run stands and how to go on.
    return RigError(f"{error}; {_kept(run_dir, steps)}; continue with: {again}")


def _again(args: argparse.Namespace) -> str:
    """The command as typed, with ``--home`` and without the emulator's injected faults.

    A run that never began has no record to resume from: every option given must be given
    again (a command rebuilt from some of them ran another experiment).
    """
    from palpate.hardware.emulator.protocol_fake import without_faults

    words = list(getattr(args, "argv", []))
    for i, word in enumerate(words):
        if word == "--port" and i + 1 < len(words):
            words[i + 1] = without_faults(words[i + 1])
        elif word.startswith("--port="):
            words[i] = "--port=" + without_faults(word.removeprefix("--port="))
    if "--home" not in words and not args.replay:  # a replay has no machine to home
        words.append("--home")
    return shlex.join(["palpate", *words])


def _kept(run_dir: Path, steps: _RigSteps) -> str:
    """``41 presses recorded in DIR``."""
    return f"{plural(_recorded(run_dir, steps), 'press')} recorded in {run_dir}"


def _recorded(run_dir: Path, steps: _RigSteps) -> int:
    """Presses recorded in the run directory (also when a resume fails before pressing)."""
    if not RunDirectory.holds_run(run_dir):
        return steps.progress.done
    return max(steps.progress.done, RunDirectory(run_dir).readable_touches())


class _RigSteps:
    """What a rig episode has done so far: its progress bar (counting presses) and its rig."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.rig: Rig | None = None


def _rig_episode(
    args: argparse.Namespace, run_dir: Path, steps: _RigSteps
) -> tuple[EpisodeResult, float]:
    """Open the rig and run (or resume) the episode; return its result and wall time, s."""
    resume = bool(args.resume)
    request = episode_request(
        args, args.policy or "proposed", run_dir, resume, not args.no_images, check=False
    )
    truth = _truth(args, run_dir if resume else None)
    if resume:
        if (origin := RunOrigin.read(run_dir)) is not None:
            origin.check(request, f"{run_dir}/origin.json")
        named = (None, request.policy.key, request.policy.name)
        differ = [*args.recorded_differ]
        if args.policy not in named:
            differ.append(f"--policy {request.policy.key}")
        if args.plate and truth is not None and not _same_truth(truth, run_dir):
            differ.append(f"another plate than --plate {args.plate}")
        refuse_disagreements(args, request, str(run_dir), "resume", differ)
    steps.progress.bar.reset(total=request.budget.total)
    if args.replay:
        from palpate.explore.offline.replay import ReplayRig

        with ReplayRig(args.replay, radius_mm=args.replay_radius, truth=truth) as replay:
            print(
                f"replaying {replay.presses} presses of {args.replay} (spacing "
                f"{replay.spacing_mm:.2f} mm, radius {replay.radius_mm:.2f} mm); runs in {run_dir}"
            )
            _note_origin(args, run_dir, truth, request)
            result = _episode(replay, request, args, run_dir, steps)
            distances = replay.answers
        if distances:
            print(
                f"replay: answered from {sum(d > 0 for d in distances)} of {len(distances)} "
                f"presses off a recorded point; mean {sum(distances) / len(distances):.2f} mm, "
                f"max {max(distances):.2f} mm"
            )
        return result
    from palpate.cli.rig_tools import live_rig

    with live_rig(args, truth) as rig:
        build = rig.describe()["firmware"]["build"]
        print(f"GRBL {build} on {args.port}; camera {args.camera}; runs in {run_dir}")
        if not args.resume:
            request = _timed(request, rig)
        _note_origin(args, run_dir, truth, request)  # the port and camera are open: it begins
        note_session(run_dir, rig, resumed=resume)
        return _episode(rig, request, args, run_dir, steps)


def _truth(args: argparse.Namespace, resumed: Path | None) -> GroundTruthSource | None:
    """The ground truth: ``--plate``, or on resume the plate (or the raster) the run recorded."""
    from palpate.sim.plate import BeadConfiguration

    if args.plate:
        return BeadConfiguration.read(configuration_path(args.plate))
    if resumed is None:
        return None
    noted = RunDirectory(resumed).read_origin().get("plate")
    if isinstance(noted, str):
        return BeadConfiguration.parse(noted, path=f"{resumed}/origin.json")
    recorded = RunDirectory(resumed).read_truth()  # a run recorded before runs noted their plate
    return None if recorded is None else _RecordedTruth(recorded)


def _note_origin(
    args: argparse.Namespace,
    run_dir: Path,
    truth: GroundTruthSource | None,
    request: EpisodeRequest,
) -> None:
    """Record how a new run was asked for, once, before its first press (`RunOrigin`).

    Its resume then needs none of the options again (the plate included).
    """
    from palpate.sim.plate import BeadConfiguration

    if args.resume or RunOrigin.read(run_dir) is not None:
        return
    plate = truth.to_text() if isinstance(truth, BeadConfiguration) else None
    name = Path(args.plate).stem if plate is not None else None
    RunOrigin(name, plate, request, given_options(args, RIG_OPTIONS)).write(run_dir)


def _same_truth(truth: GroundTruthSource, run_dir: Path) -> bool:
    """Whether ``truth`` puts the beads where the run's recorded ground truth has them."""
    recorded = RunDirectory(run_dir).read_truth()
    if recorded is None:
        return True  # recorded without a plate: a plate given now only adds the metrics
    return bool(np.array_equal(truth.ground_truth(recorded.grid).beads, recorded.beads))


class _RecordedTruth:
    """The ground truth raster a run recorded, for a resume that gives no ``--plate``."""

    def __init__(self, truth: GroundTruth) -> None:
        self.truth = truth

    def ground_truth(self, grid: Grid) -> GroundTruth:
        """The recorded truth, on the run's own metric grid only."""
        same = grid.shape == self.truth.grid.shape and np.allclose(grid.xs, self.truth.grid.xs)
        if not same:
            raise ConfigurationError(
                "this run did not note its plate, and its recorded ground truth does not serve "
                "here: give --plate"
            )
        return self.truth


def _timed(request: EpisodeRequest, rig: CncRig) -> EpisodeRequest:
    """The request with the rig-time model of this machine (its feeds, GRBL's accelerations)."""
    model = RigTimeModel(**rig.press_timing())
    settings = dataclasses.replace(request.settings, time_model=model)
    return dataclasses.replace(request, settings=settings)


def _episode(
    rig: Rig, request: EpisodeRequest, args: argparse.Namespace, run_dir: Path, steps: _RigSteps
) -> tuple[EpisodeResult, float]:
    steps.rig = rig
    watch = Watch(args, "palpate rig")
    run = RunDirectory(run_dir)  # one handle for the recorder, the snapshots and the operator
    try:
        started = time.perf_counter()
        result = run_episode(
            rig,
            watch.policy(request.policy.build(), "rig", run),
            seed=request.seed,
            budget=request.budget,
            settings=request.settings,
            run_dir=run,
            on_step=steps.progress,
            resume=bool(args.resume),
            observers=watch.observers("rig", run, request.settings),
            repress=args.repress,
        )
        return result, time.perf_counter() - started
    finally:
        watch.close()
