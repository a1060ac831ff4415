"""Sweeps: episodes over (configuration, policy, seed) on one machine or a Dask cluster.

Results stream into a sweep directory as each episode finishes, so a rerun skips what is done
(after checking it is what would run now) and a killed sweep, or a lost worker, resumes.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import logging
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from palpate.explore.episode import run_episode
from palpate.explore.errors import ConfigurationError, DataError, WorkerLost
from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.runs.journal import RunDirectory, differences
from palpate.explore.runs.results import StepRecord
from palpate.explore.seeding import check_seed
from palpate.explore.sweeps.executors import CONNECT_TIMEOUT_S, ENGINES, Engine, open_engine
from palpate.explore.sweeps.summaries import (
    IDENTITY_NAMES,
    EpisodeSpec,
    EpisodeSummary,
    RigFactory,
    SweepResult,
)
from palpate.explore.sweeps.sweep_files import SweepDirectory

__all__ = [
    "StaleEpisodes",
    "SweepPlan",
    "SweepStart",
    "recorded_plan",
    "run_one",
    "run_sweep",
]

log = logging.getLogger(__name__)

# A worker that dies this many times while an episode runs on it stops the sweep.
_LOSSES = 3
# How often the press count of running episodes is read for progress, s.
_POLL_S = 1.0


@dataclass(frozen=True)
class SweepPlan:
    """Which episodes a sweep runs: every (configuration, policy, seed).

    Attributes:
        configurations: Configuration name -> plate-file text.
        policies: The policies.
        seeds: The seeds.
        budget: Presses per phase.
        settings: Episode settings (images are not stored by default).
    """

    configurations: Mapping[str, str]
    policies: Sequence[PolicySpec]
    seeds: Sequence[int]
    budget: Budget = field(default_factory=Budget)
    settings: EpisodeSettings = field(default_factory=lambda: EpisodeSettings(save_images=False))

    def __post_init__(self) -> None:
        if not self.configurations or not self.policies or not self.seeds:
            raise ConfigurationError("a sweep needs configurations, policies and seeds")
        keys = [p.key for p in self.policies]
        if len(set(keys)) != len(keys):
            twice = sorted({k for k in keys if keys.count(k) > 1})
            raise ConfigurationError(f"two policies share a name: {', '.join(twice)}")
        for seed in self.seeds:
            check_seed(seed, "every sweep seed")

    def specs(self) -> list[EpisodeSpec]:
        """The episodes, configuration-major (then policy, then seed)."""
        return [
            EpisodeSpec(name, plate, policy, int(seed), self.budget, policy.settings(self.settings))
            for name, plate in self.configurations.items()
            for policy in self.policies
            for seed in self.seeds
        ]

    def fixed(self) -> dict[str, Any]:
        """What every episode of the sweep shares (checked when a sweep is rerun)."""
        return {"budget": self.budget.to_json(), "settings": self.settings.to_json()}

    def to_json(self) -> dict[str, Any]:
        """The whole plan as JSON (``sweep.json`` keeps it, so that a rerun can take it)."""
        return {
            "configurations": dict(self.configurations),
            "policies": [asdict(p) for p in self.policies],
            "seeds": [int(s) for s in self.seeds],
            **self.fixed(),
        }

    @classmethod
    def from_json(cls, value: Mapping[str, Any]) -> SweepPlan:
        """Rebuild a plan written by `to_json`.

        Raises:
            DataError: The JSON is not a plan this palpate reads.
        """
        try:
            return cls(
                {str(k): str(v) for k, v in dict(value["configurations"]).items()},
                [PolicySpec(**dict(p)) for p in value["policies"]],
                [int(s) for s in value["seeds"]],
                Budget.from_json(value["budget"]),
                EpisodeSettings.from_json(value["settings"], save_images=False),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise DataError(f"unreadable sweep plan ({error})") from None


def recorded_plan(directory: str | Path) -> tuple[SweepPlan | None, dict[str, Any]]:
    """The plan a sweep directory last ran and the caller's origin notes (None, {} if none)."""
    manifest = SweepDirectory(directory).manifest()
    if manifest is None or "plan" not in manifest:
        return None, dict(manifest.get("origin", {})) if manifest else {}
    return SweepPlan.from_json(manifest["plan"]), dict(manifest.get("origin", {}))


@dataclass(frozen=True)
class SweepStart:
    """What a sweep found in its directory before running anything.

    Attributes:
        total: Episodes in the plan.
        finished: Of these, finished before (skipped).
        redone: Finished or started before with another plate, policy, seed, budget or
            settings, set aside to run again.
        unchecked: Finished episodes recorded before sweeps kept what each ran with: kept as
            they are.
        presses: Presses the episodes to run will make at most.
    """

    total: int
    finished: int
    redone: int
    unchecked: int
    presses: int

    @property
    def to_run(self) -> int:
        """Episodes this invocation runs."""
        return self.total - self.finished


class StaleEpisodes(ConfigurationError):
    """Episodes recorded in the sweep directory ran otherwise than the sweep would run them now.

    Attributes:
        keys: Those episodes.
        parts: What differs (``plate``, ``seed``, ...).
    """

    def __init__(self, directory: Path, keys: Sequence[str], parts: Sequence[str]) -> None:
        self.keys, self.parts = tuple(keys), tuple(parts)
        shown = ", ".join(keys[:3]) + (f" and {len(keys) - 3} more" if len(keys) > 3 else "")
        episodes = "1 episode" if len(keys) == 1 else f"{len(keys)} episodes"
        super().__init__(
            f"{directory}: {episodes} ({shown}) ran with another {' and '.join(parts)} than this "
            "sweep would run now; nothing was changed (run the sweep elsewhere, or set them "
            "aside and run them again: redo_changed)"
        )


def run_one(
    spec: EpisodeSpec,
    run_dir: str,
    rig_factory: RigFactory,
    on_step: Callable[[StepRecord], None] | None = None,
) -> EpisodeSummary:
    """Run (or resume) one episode into ``run_dir`` and summarize it; the task every engine runs."""
    run = RunDirectory(run_dir)
    resume = RunDirectory.holds_run(run.path)
    if not resume:
        run.write_origin({"identity": spec.identity()})
    started = time.perf_counter()
    with rig_factory(spec) as rig:
        result = run_episode(
            rig,
            spec.policy.build(),
            seed=spec.seed,
            budget=spec.budget,
            settings=spec.settings,
            run_dir=run,
            on_step=on_step,
            resume=resume,
        )
    return EpisodeSummary.of(spec, result, time.perf_counter() - started)


def run_sweep(
    plan: SweepPlan,
    directory: str | Path,
    rig_factory: RigFactory,
    *,
    engine: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    on_episode: Callable[[EpisodeSummary, int, int], None] | None = None,
    on_start: Callable[[SweepStart], None] | None = None,
    on_presses: Callable[[int, int], None] | None = None,
    redo_changed: bool = False,
    origin: Mapping[str, Any] | None = None,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
) -> SweepResult:
    """Run every episode of ``plan`` that ``directory`` does not hold yet.

    Episodes the directory holds are checked against what the plan would run now (the plate's
    text included): any that ran otherwise is refused, or with ``redo_changed`` set aside
    (kept under ``superseded/``) and run again.

    Args:
        plan: The episodes.
        directory: The sweep directory (created; rerun to resume).
        rig_factory: Builds the rig of an episode; must be picklable for the process and dask
            engines (a module-level function).
        engine: ``inline``, ``process`` (a local process pool) or ``dask``.
        workers: Processes of the process engine (default: the machine's CPUs).
        scheduler: Address of the Dask scheduler (dask engine); the sweep directory must be
            reachable at the same path from every worker.
        on_episode: Called as each episode finishes, with (summary, finished, total).
        on_start: Called once the directory is checked and the engine is up, before any
            episode runs.
        on_presses: Called with (presses done, presses planned) as episodes press.
        redo_changed: Set aside and run again the episodes that ran otherwise.
        origin: What else the caller needs to run the plan again, kept in ``sweep.json``.
        connect_timeout_s: How long the dask engine waits for its scheduler, s.

    Returns:
        The summaries of every finished episode of the plan, in plan order.

    Raises:
        StaleEpisodes: Episodes ran otherwise and ``redo_changed`` is not set.
        WorkerLost: A worker died while running the same episodes again and again.
        ConfigurationError: Another budget or settings than the directory's, a bad engine,
            worker count or scheduler.
    """
    if engine not in ENGINES:
        raise ConfigurationError(f"unknown engine {engine!r}; use one of {', '.join(ENGINES)}")
    if workers is not None and workers < 1:
        raise ConfigurationError(f"workers must be at least 1, got {workers}")
    started = time.perf_counter()
    # Workers may run elsewhere (Dask): every path they get is absolute, resolved here.
    sweep = SweepDirectory(Path(directory).absolute())
    specs = plan.specs()
    _check_fixed(sweep, plan)
    done, stale, start = _sort_out(sweep, specs, redo_changed)
    todo = [s for s in specs if s.key not in done]
    workers = workers or os.cpu_count() or 1
    # Nothing is written before the engine is up: a wrong scheduler leaves no trace.
    with open_engine(engine, workers, scheduler, connect_timeout_s) as pool:
        if stale:
            sweep.supersede(stale)
        sweep.open(plan.fixed(), [s.key for s in specs], plan.to_json(), origin)
        log.info("sweep %s: %d of %d episodes to run", sweep.path, len(todo), len(specs))
        if on_start is not None:
            on_start(start)
        _Runner(pool, sweep, rig_factory, workers).run(
            todo, done, len(specs), on_episode, on_presses
        )
    summaries = [done[s.key] for s in specs if s.key in done]
    return SweepResult(Path(directory), summaries, time.perf_counter() - started)


def _check_fixed(sweep: SweepDirectory, plan: SweepPlan) -> None:
    """Refuse another budget or settings than the sweep directory's, naming every difference."""
    manifest = sweep.manifest()
    if manifest is None:
        return
    try:  # recorded before a setting existed: it ran with that setting's default
        recorded = {
            "budget": Budget.from_json(manifest["budget"]).to_json(),
            "settings": EpisodeSettings.from_json(manifest["settings"]).to_json(),
        }
    except (KeyError, TypeError, ConfigurationError) as error:
        raise DataError(f"{sweep.path}: unreadable budget or settings ({error})") from None
    differ = differences(recorded, plan.fixed(), "sweep")
    if differ:
        raise ConfigurationError(
            f"the sweep in {sweep.path} was recorded with {'; '.join(differ)}; rerun it with "
            "the same budget and settings, or choose another directory"
        )


def _sort_out(
    sweep: SweepDirectory, specs: Sequence[EpisodeSpec], redo: bool
) -> tuple[dict[str, EpisodeSummary], list[str], SweepStart]:
    """The finished episodes that stand and those to set aside (each checked against its spec).

    Raises:
        StaleEpisodes: Some ran otherwise and ``redo`` is not set.
    """
    finished = sweep.finished()
    stale: dict[str, list[str]] = {}
    unchecked = 0
    for spec in specs:
        if spec.key in finished:
            summary = finished[spec.key]
            if not summary.identity:
                unchecked += 1
            elif parts := summary.differences(spec):
                stale[spec.key] = parts
        elif parts := _started_otherwise(sweep.episode_dir(spec.key), spec):
            stale[spec.key] = parts
    if unchecked:
        log.warning(
            "%s: %d finished episodes were recorded before sweeps kept what each ran with; "
            "they are kept unchecked",
            sweep.path,
            unchecked,
        )
    if stale and not redo:
        parts = [p for p in IDENTITY_NAMES.values() if any(p in v for v in stale.values())]
        raise StaleEpisodes(sweep.path, list(stale), parts)
    done = {k: s for k, s in finished.items() if k not in stale}
    todo = [s for s in specs if s.key not in done]
    start = SweepStart(
        total=len(specs),
        finished=len(specs) - len(todo),
        redone=len(stale),
        unchecked=unchecked,
        presses=sum(s.budget.total for s in todo),
    )
    return done, list(stale), start


def _started_otherwise(run_dir: Path, spec: EpisodeSpec) -> list[str]:
    """What a started (unfinished) episode ran with otherwise than ``spec`` (names)."""
    if not RunDirectory.holds_run(run_dir):
        return []
    recorded = RunDirectory(run_dir).read_origin().get("identity", {})
    now = spec.identity()
    return [IDENTITY_NAMES[k] for k in now if k in recorded and recorded[k] != now[k]]


class _Runner:
    """Feeds an engine the episodes to run, records each as it finishes, retries lost ones."""

    def __init__(
        self, pool: Engine, sweep: SweepDirectory, rig_factory: RigFactory, workers: int
    ) -> None:
        self.pool, self.sweep, self.rig_factory = pool, sweep, rig_factory
        # A bounded queue: results are recorded as they come, even on the inline engine.
        self.in_flight = 1 if pool.in_process else 2 * workers
        self.pending: dict[cf.Future, EpisodeSpec] = {}
        self.losses: dict[str, int] = {}
        self.presses_done = 0

    def run(
        self,
        todo: Sequence[EpisodeSpec],
        done: dict[str, EpisodeSummary],
        total: int,
        on_episode: Callable[[EpisodeSummary, int, int], None] | None,
        on_presses: Callable[[int, int], None] | None,
    ) -> None:
        """Run ``todo``, adding each summary to ``done`` (and recording it) as it comes."""
        planned = sum(s.budget.total for s in todo)
        queue: Iterator[EpisodeSpec] = iter(todo)
        on_step = None
        if on_presses is not None and self.pool.in_process:

            def on_step(record: StepRecord) -> None:
                self.presses_done += 1
                on_presses(self.presses_done, planned)

        self._submit(queue, on_step)
        while self.pending:
            finished, _ = cf.wait(self.pending, timeout=_POLL_S, return_when=cf.FIRST_COMPLETED)
            lost: list[EpisodeSpec] = []
            for future in finished:
                spec = self.pending.pop(future)
                try:
                    summary = future.result()
                except self.pool.lost:
                    lost.append(spec)
                    continue
                self.sweep.record(summary)
                done[summary.key] = summary
                planned -= spec.budget.total - len(summary.phases)  # an early stop
                if not self.pool.in_process:
                    self.presses_done += len(summary.phases)
                if on_episode is not None:
                    on_episode(summary, len(done), total)
            if lost:
                queue = itertools.chain(self._lost(lost), queue)
            if on_presses is not None and not self.pool.in_process:
                on_presses(self.presses_done + self._running_presses(), planned)
            self._submit(queue, on_step)

    def _submit(
        self, queue: Iterator[EpisodeSpec], on_step: Callable[[StepRecord], None] | None
    ) -> None:
        while len(self.pending) < self.in_flight and (spec := next(queue, None)) is not None:
            run_dir = str(self.sweep.episode_dir(spec.key))
            extra = (on_step,) if on_step is not None else ()
            future = self.pool.executor.submit(run_one, spec, run_dir, self.rig_factory, *extra)
            self.pending[future] = spec

    def _lost(self, lost: list[EpisodeSpec]) -> list[EpisodeSpec]:
        """The episodes to run again after a worker died (a broken pool loses all it held)."""
        if self.pool.restarts:
            lost += list(self.pending.values())
            self.pending.clear()
            self.pool.restart()
        for spec in lost:
            self.losses[spec.key] = self.losses.get(spec.key, 0) + 1
        worst = [s.key for s in lost if self.losses[s.key] >= _LOSSES]
        if worst:
            shown = ", ".join(worst[:3]) + (f" and {len(worst) - 3} more" if len(worst) > 3 else "")
            raise WorkerLost(
                f"a worker process died {_LOSSES} times while running {shown}; every finished "
                f"episode is recorded in {self.sweep.path}",
                tuple(worst),
            )
        log.warning(
            "a worker process died; running %d episodes again (they resume from their presses)",
            len(lost),
        )
        return lost

    def _running_presses(self) -> int:
        """Presses the running episodes have recorded so far (read from their directories)."""
        return sum(
            RunDirectory(self.sweep.episode_dir(spec.key)).step_count()
            for spec in self.pending.values()
        )
