"""``palpate run``: episodes of one or more policies on a simulated plate, and their table.

Each policy's episode is recorded in ``OUT/POLICY/`` whatever their number; ``--resume`` continues.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from palpate.cli.options import (
    EpisodeRequest,
    Progress,
    add_episode_options,
    add_foam_option,
    add_repress_option,
    configuration_path,
    episode_request,
    foam_calibration,
    plural,
    refuse_disagreements,
    refuse_gap,
    stopped_by_storage,
    writable_directory,
)
from palpate.cli.origin import RUN_OPTIONS, RunOrigin, given_options, settle_options
from palpate.cli.watching import Watch, add_ask_option, add_view_options
from palpate.explore.episode import run_episode
from palpate.explore.errors import ConfigurationError, DataError, StorageError
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.lock import DirectoryLock
from palpate.explore.runs.results import EpisodeResult
from palpate.explore.sweeps.summaries import EpisodeSummary, SweepResult
from palpate.explore.views.operator import OperatorStop
from palpate.explore.views.report import checkpoint_table, summary_table

if TYPE_CHECKING:
    from palpate.sim.plate import BeadConfiguration

__all__ = ["add_run"]

_DEFAULT_CONFIG = "c01"


def add_run(sub: argparse._SubParsersAction) -> None:
    """Add ``run``."""
    run = sub.add_parser(
        "run",
        help="run episodes in the MuJoCo testbed and compare policies",
        description="Run one episode per policy on a simulated configuration, record each in "
        "OUT/POLICY, and print a comparison table.",
    )
    run.add_argument(
        "--config",
        metavar="NAME|FILE",
        help="a bundled configuration (c01..c10) or a plate file (default c01)",
    )
    run.add_argument(
        "--policy",
        metavar="P[,P]",
        help="proposed, random, or both as proposed,random (default proposed)",
    )
    run.add_argument("--out", metavar="DIR", help="runs directory (default runs/CONFIG-sSEED)")
    run.add_argument("--resume", action="store_true", help="continue the runs recorded in --out")
    run.add_argument("--no-images", action="store_true", help="do not store depth images")
    add_repress_option(run)
    add_episode_options(run)
    add_foam_option(run)
    add_view_options(run)
    add_ask_option(run)
    run.set_defaults(handler=_run)


@dataclass(frozen=True)
class _Plan:
    """What ``run`` does: the plate, and each policy's run directory and episode."""

    name: str
    plate: str
    runs: dict[str, tuple[Path, EpisodeRequest]]
    foam: str


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigurationError(f"--policy names {', '.join(twice)} twice")
    if not names:
        raise ConfigurationError(f"--policy names no policy: {text!r}")
    return names


def _fresh(args: argparse.Namespace, out: Path) -> _Plan:
    from palpate.sim.plate import BeadConfiguration

    foam = foam_calibration(args)
    path = configuration_path(args.config or _DEFAULT_CONFIG)
    plate = BeadConfiguration.read(path).to_text()
    runs = {}
    for name in _names(args.policy or "proposed"):
        request = episode_request(args, name, None, False, not args.no_images)
        runs[request.policy.key] = (out / request.policy.key, request)
    for run_dir in [out, *(d for d, _ in runs.values())]:
        if RunDirectory.holds_run(run_dir) or RunDirectory(run_dir).read_origin():
            raise ConfigurationError(
                f"{run_dir} already holds a run; resume it (--resume) or choose another --out"
            )
    return _Plan(path.stem, plate, runs, foam)


def _begin(args: argparse.Namespace, plan: _Plan) -> None:
    """Note every planned run before the first starts, so that a resume knows all of them.

    Each run's origin is written once, with every option, before its first press.
    """
    options = given_options(args, RUN_OPTIONS)
    for order, (run_dir, request) in enumerate(plan.runs.values()):
        if not RunDirectory.holds_run(run_dir) and RunOrigin.read(run_dir) is None:
            # ``order``: the tables list the policies in the order asked.
            noted = options | {"foam": plan.foam}
            RunOrigin(plan.name, plan.plate, request, noted, order).write(run_dir)


def _recorded(args: argparse.Namespace, out: Path) -> _Plan:
    """The runs recorded in ``out`` (one per policy, or ``out`` itself in the older layout)."""
    if RunDirectory.holds_run(out):
        dirs = [out]
    else:
        children = sorted(out.iterdir()) if out.is_dir() else []
        dirs = [p for p in children if RunDirectory.holds_run(p) or _origin(p)]
    if not dirs:
        raise ConfigurationError(f"{out} holds no run to resume")
    origins = [o for o in (_origin(d) for d in dirs) if o is not None and o.options]
    # The options the runs were started with, taken for those left out (one start: all alike).
    extra = settle_options(args, origins[0] if origins else None, RUN_OPTIONS)
    runs = {}
    for run_dir in dirs:
        if RunDirectory.holds_run(run_dir):
            request = episode_request(
                args, "proposed", run_dir, True, not args.no_images, check=False
            )
            if (origin := RunOrigin.read(run_dir)) is not None:
                origin.check(request, f"{run_dir}/origin.json")
        else:  # planned, never started: what was asked for then
            _refuse_lost_config(run_dir)
            request = _planned(args, run_dir)
        runs[request.policy.key] = (run_dir, request)
    name, plate = _recorded_plate(dirs)
    foam = _recorded_foam(dirs)
    if foam_calibration(args, foam) != foam:
        extra.append(f"--foam {foam}")
    if args.policy is not None and sorted(_names(args.policy)) != sorted(runs):
        extra.append(f"--policy {','.join(runs)}")
    if args.config is not None and _plate_of(args.config) != plate:
        extra.append(f"--config {name} (another plate than {args.config})")
    first = next(iter(runs.values()))[1]
    refuse_disagreements(args, first, str(out), "resume", extra)
    for run_dir, _ in runs.values():
        refuse_gap(run_dir, args.repress)
    return _Plan(name, plate, runs, foam)


def _refuse_lost_config(run_dir: Path) -> None:
    """Refuse to start afresh a run that has presses but lost its ``run.json``.

    Raises:
        DataError: Naming the missing file (starting again would press everything again).
    """
    run = RunDirectory(run_dir)
    if run.touch_path(0).is_file() or (run_dir / "steps.jsonl").is_file():
        raise DataError(
            f"{run_dir / 'run.json'} is missing, and presses are recorded in {run_dir}: restore "
            "it (resuming without it would start the run again)"
        )


def _planned(args: argparse.Namespace, run_dir: Path) -> EpisodeRequest:
    """The episode a run noted and never started (``--no-images`` as given, if not noted)."""
    origin = _origin(run_dir)
    assert origin is not None and origin.request is not None  # what `_origin` lets through
    request = origin.request
    if not origin.options:  # noted before origins kept the options
        settings = dataclasses.replace(request.settings, save_images=not args.no_images)
        request = dataclasses.replace(request, settings=settings)
    return request


def _origin(run_dir: Path) -> RunOrigin | None:
    """What ``run`` noted in a run directory before it started (None if nothing)."""
    origin = RunOrigin.read(run_dir)
    if origin is None or origin.request is None or origin.plate is None:
        return None
    return origin


def _plate_of(spec: str) -> str:
    from palpate.sim.plate import BeadConfiguration

    return BeadConfiguration.read(configuration_path(spec)).to_text()


def _recorded_plate(dirs: list[Path]) -> tuple[str, str]:
    """The plate the runs were recorded on, and its name."""
    from palpate.sim.plate import BeadConfiguration, bundled_configurations

    for run_dir in dirs:
        if (origin := _origin(run_dir)) is not None and origin.plate is not None:
            return str(origin.configuration), origin.plate
    config = RunDirectory.open(dirs[0]).config  # recorded before runs noted their origin
    text = config.get("rig", {}).get("identity", {}).get("configuration")
    if not isinstance(text, str):
        raise ConfigurationError(f"{dirs[0]}/run.json: no simulated plate recorded")
    for path in bundled_configurations():
        if BeadConfiguration.read(path).to_text() == text:
            return path.stem, text
    return f"the plate of {dirs[0].name}", text


def _recorded_foam(dirs: list[Path]) -> str:
    """The foam calibration the runs were recorded with (``paper`` before there was a choice)."""
    for run_dir in dirs:
        if RunDirectory.holds_run(run_dir):
            recorded = RunDirectory.open(run_dir).config.get("rig", {}).get("calibration")
        else:
            origin = _origin(run_dir)
            recorded = None if origin is None else origin.options.get("foam")
        if isinstance(recorded, str):
            return recorded
    return foam_calibration(argparse.Namespace())


def _run(args: argparse.Namespace) -> int:
    seed = 0 if args.seed is None else args.seed
    default_out = Path("runs") / f"{Path(args.config or _DEFAULT_CONFIG).stem}-s{seed}"
    out = Path(args.out) if args.out else default_out
    writable_directory(out)
    with contextlib.ExitStack() as held:
        held.enter_context(DirectoryLock(out, "palpate run"))  # one writer, before any read
        plan = _recorded(args, out) if args.resume else _fresh(args, out)
        for run_dir in sorted({d for d, _ in plan.runs.values()} - {out}):  # OUT may be the run
            held.enter_context(DirectoryLock(run_dir, "palpate run"))
        return _run_plan(args, out, plan)


def _run_plan(args: argparse.Namespace, out: Path, plan: _Plan) -> int:
    from palpate.sim.plate import BeadConfiguration

    # Every option is checked, and the viewer opened, before a run directory is noted: a
    # refusal must leave nothing that blocks the corrected command.
    watch = Watch(args, f"palpate run {plan.name}")
    try:
        _begin(args, plan)
    except BaseException:
        watch.close()
        raise
    configuration = BeadConfiguration.parse(plan.plate)
    first = next(iter(plan.runs.values()))[1]
    budget = first.budget
    print(
        f"{plan.name}: {plural(configuration.count, 'bead')}; seed {first.seed}; "
        f"budget {budget.prior}+{budget.exploration}+{budget.mapping}; runs in {out}"
        + ("" if plan.foam == foam_calibration(argparse.Namespace()) else f"; foam {plan.foam}")
    )
    summaries = []
    try:
        for name, (run_dir, request) in plan.runs.items():
            result, wall_s = _episode(args, configuration, request, name, run_dir, watch, plan.foam)
            summary = EpisodeSummary.from_result(result, name, plan.name, name, wall_s)
            summaries.append(summary)
            print(f"{name}: {plural(len(result.steps), 'press')} -> {run_dir}")
    except OperatorStop as stop:
        print(
            f"{stop}; every press before it is "
            f"recorded in {out}; continue with: {_continue_command(out, plan, '--ask')}"
        )
        return 0
    except StorageError as error:
        raise stopped_by_storage(error, out, _continue_command(out, plan)) from None
    finally:
        watch.close()
    table = SweepResult(out, summaries)
    print(summary_table(table))
    print()
    print(checkpoint_table(table))
    return 0


def _continue_command(out: Path, plan: _Plan, *extra: str) -> str:
    """The command that continues the runs: ``--resume``, ``extra`` and the recorded options.

    The resume takes every option from the record anyway; given again, they agree with it.
    """
    words = ["palpate", "run", "--out", str(out), "--resume", *extra]
    for run_dir, _ in plan.runs.values():
        if (origin := _origin(run_dir)) is not None:
            return shlex.join([*words, *origin.command_words(RUN_OPTIONS)])
    return shlex.join(words)


def _episode(
    args: argparse.Namespace,
    configuration: BeadConfiguration,
    request: EpisodeRequest,
    name: str,
    run_dir: Path,
    watch: Watch,
    foam: str,
) -> tuple[EpisodeResult, float]:
    """Run (or resume) one policy's episode with its progress bar; its result and wall time, s."""
    from palpate.sim import SensorParams, SimRig

    progress = Progress(request.budget.total, name)
    started = time.perf_counter()
    run = RunDirectory(run_dir)  # one handle for the recorder, the snapshots and the operator
    observers = watch.observers(name, run, request.settings)
    try:
        with SimRig(configuration, seed=request.seed, sensor=SensorParams(calibration=foam)) as rig:
            result = run_episode(
                rig,
                watch.policy(request.policy.build(), name, run),
                seed=request.seed,
                budget=request.budget,
                settings=request.settings,
                run_dir=run,
                on_step=progress,
                resume=request.resume,
                observers=observers,
                repress=args.repress,
            )
    finally:
        progress.close()
    return result, time.perf_counter() - started
