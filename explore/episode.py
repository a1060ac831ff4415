"""The episode: its state (presses, observations, classifier, height map, schedule) and its step.

`Episode.press` is the one step every driver calls, `run_episode` against a rig and the Gymnasium
environment one action at a time: press, perceive, record, absorb, refit, measure.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
import scipy
from threadpoolctl import threadpool_limits

from palpate import __version__
from palpate.explore.errors import DataError
from palpate.explore.method.carried_settings import settings_for
from palpate.explore.method.footprint import Footprint
from palpate.explore.method.gp import LaplaceGPC, probit_average
from palpate.explore.method.metrics import (
    BeadGroups,
    base_rate_cross_entropy,
    evaluate_maps,
    height_mse,
)
from palpate.explore.method.null_maps import null_maps
from palpate.explore.method.observations import Observations
from palpate.explore.method.perception import Perception, perceive
from palpate.explore.method.policies import Candidates, Phase, PlanningState, Policy
from palpate.explore.method.settings import Budget, EpisodeSettings, default_snapshots
from palpate.explore.method.topography import HeightMap
from palpate.explore.rig import (
    Grid,
    GroundTruth,
    ObjectRegion,
    Rig,
    SensorFootprint,
    Touch,
    Workspace,
)
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.runs.recorder import RunRecorder, require_run_dir
from palpate.explore.runs.results import EpisodeResult, MapSnapshot, StepRecord, write_result
from palpate.explore.seeding import check_seed, policy_generator

__all__ = ["Episode", "Observer", "Recorder", "Step", "run_episode"]

log = logging.getLogger(__name__)

OnStep = Callable[[StepRecord], None]


class Recorder(Protocol):
    """Where an episode's presses go as they happen (a run directory, a live view)."""

    def touch(self, index: int, touch: Touch, perception: Perception) -> None:
        """Press ``index`` was perceived (called before the classifier sees it)."""
        ...

    def step(self, record: StepRecord) -> None:
        """Press ``index`` was absorbed and measured."""
        ...


class Observer(Protocol):
    """Watches an episode step by step (a live view, map snapshots); it must not change it."""

    def observe(self, episode: Episode, step: Step) -> None:
        """``step`` was absorbed; ``episode`` holds the state after it (maps, next candidates)."""
        ...


@dataclass(frozen=True, eq=False)
class Step:
    """What one step of an episode did.

    Attributes:
        record: The step's record (the line of ``steps.jsonl``).
        touch: What the rig returned; None for a press replayed from a run directory.
        perception: What perception found in it; None for a replayed press.
        leg_mm: Travel from the previous press, mm (0 at the first).
    """

    record: StepRecord
    touch: Touch | None
    perception: Perception | None
    leg_mm: float


class Episode:
    """The state of one episode: presses, observations, classifier, height map and schedule.

    `state` is what the policy sees before the next press (None once the budget is spent); a
    driver chooses a point from it and calls `press`, which does the whole step.

    Args:
        workspace: Where presses may go, mm.
        budget: Presses per phase.
        settings: Perception, classifier, grids, snapshots.
        truth: Ground truth on the metric grid, for metrics; None when unknown.
        recorder: Receives every perceived touch and every step record as they happen.
        region: Where objects can be (the rig's `Rig.object_region`); with
            ``settings.candidates_in_region`` only candidates there are pressed.
        footprint: The sensor's detection curve (the rig's `Rig.footprint`), handed to the
            policy in every planning state; None when the rig has none.
        observers: Shown every step, pressed or replayed, once the episode has absorbed it.
    """

    def __init__(
        self,
        workspace: Workspace,
        budget: Budget,
        settings: EpisodeSettings,
        truth: GroundTruth | None = None,
        recorder: Recorder | None = None,
        region: ObjectRegion | None = None,
        observers: Sequence[Observer] = (),
        footprint: SensorFootprint | None = None,
    ) -> None:
        self.workspace, self.budget, self.settings, self.truth = workspace, budget, settings, truth
        self.footprint = None if footprint is None else Footprint.of_sensor(footprint)
        self.recorder = recorder
        self.observers = tuple(observers)
        self.grid = workspace.grid(settings.metric_step_mm)
        if truth is not None and truth.grid.shape != self.grid.shape:
            raise DataError(
                f"ground truth grid {truth.grid.shape} is not the metric grid {self.grid.shape}"
            )
        self.candidates = Candidates(
            workspace,
            settings.candidate_step_mm,
            settings.candidate_margin_mm,
            region if settings.candidates_in_region else None,
        )
        self.gp: LaplaceGPC = settings.gp.build()
        self.height = HeightMap(self.grid)
        self.presses: list[tuple[float, float]] = []
        self.records: list[StepRecord] = []
        self.counts = {phase: 0 for phase in Phase}
        self.exploration_closed = False
        self.travel_mm = 0.0
        self.rig_time_s = 0.0
        counts = default_snapshots(budget) if settings.snapshots is None else settings.snapshots
        self.snapshot_at = set(counts)
        self.groups = None if truth is None else BeadGroups.of(truth)
        self._curves = _candidate_curves(self.candidates, self.grid, truth, settings.curves)
        self.first_felt: dict[int, int] = {}  # bead group -> index of the press that felt it
        self.snapshots: dict[int, MapSnapshot] = {}
        self._seen: list[Observations] = []
        self._maps: tuple[int, np.ndarray, np.ndarray] | None = None
        self.state: PlanningState | None = self._plan()

    # ------------------------------------------------------------------ the step

    def press(
        self,
        rig: Rig,
        x: float,
        y: float,
        timing: dict[str, float] | None = None,
        measure: bool = True,
    ) -> Step:
        """Press ``rig`` at (x, y) mm and absorb the touch: the whole step.

        Perceives the touch, hands it to the recorder, adds its observations and point cloud,
        refits the classifier, plans the next press, measures the maps when the ground truth is
        known and the metrics are due, and keeps the snapshot.

        Args:
            rig: The rig to press.
            x: Press x, mm.
            y: Press y, mm.
            timing: Seconds spent so far on this step (e.g. ``plan_s``); the step adds its own.
            measure: Measure the maps (False: a driver that scores them itself, the env's fast
                reward; the record then has no metrics).

        Raises:
            DataError: The press budget is spent.
            WorkspaceError: (x, y) lies outside the workspace (nothing was pressed).
        """
        state = self._current()
        self.workspace.check(x, y)
        timing = dict(timing or {})
        clock = time.perf_counter()
        touch = rig.press(x, y)
        timing["press_s"] = _lap(clock)
        clock = time.perf_counter()
        perception = perceive(touch, self.settings.perception)
        timing["perceive_s"] = _lap(clock)
        if self.recorder is not None:
            self.recorder.touch(state.step, touch, perception)
        observations, cloud = perception.observations, perception.cloud
        sensed = (touch, perception)
        return self._advance(
            state, x, y, observations, cloud, timing, sensed=sensed, measure=measure
        )

    def replay(
        self,
        x: float,
        y: float,
        observations: Observations,
        cloud: np.ndarray,
        record: StepRecord | None = None,
        sensed: tuple[Touch, Perception] | None = None,
    ) -> Step:
        """Absorb a press recorded earlier (nothing is pressed or perceived again).

        Args:
            x: Press x, mm.
            y: Press y, mm.
            observations: The training points the press gave.
            cloud: Its ``(k, 3)`` thresholded point cloud, mm.
            record: Its stored step record; None measures the step (and records it) anew.
            sensed: The recorded touch and its perception, for the observers (a replay that
                shows the depth images); they do not change the step.
        """
        state = self._current()
        self.workspace.check(x, y)
        return self._advance(state, x, y, observations, cloud, {}, record=record, sensed=sensed)

    def _current(self) -> PlanningState:
        if self.state is None:
            raise DataError("the press budget is spent; the episode is over")
        return self.state

    def _advance(
        self,
        state: PlanningState,
        x: float,
        y: float,
        observations: Observations,
        cloud: np.ndarray,
        timing: dict[str, float],
        *,
        record: StepRecord | None = None,
        sensed: tuple[Touch, Perception] | None = None,
        measure: bool = True,
    ) -> Step:
        """Absorb a press, plan the next, measure (unless ``record`` is a stored measurement)."""
        clock = time.perf_counter()
        leg = self._absorb(state.phase, x, y, observations, cloud)
        timing["fit_s"] = _lap(clock)
        self.state = self._plan()
        if record is None:
            clock = time.perf_counter()
            metrics = self.measure(last=self.state is None) if measure else None
            timing["metrics_s"] = _lap(clock)
            record = self._record(state, x, y, observations, metrics, timing)
            if self.recorder is not None:
                self.recorder.step(record)
        self.records.append(record)
        if len(self.presses) in self.snapshot_at:
            self.snapshots[len(self.presses)] = self.snapshot()
        touch, perception = sensed if sensed is not None else (None, None)
        step = Step(record, touch, perception, leg)
        for observer in self.observers:
            observer.observe(self, step)
        return step

    def _absorb(
        self, phase: Phase, x: float, y: float, observations: Observations, cloud: np.ndarray
    ) -> float:
        """Add one press and refit the classifier; return the travel leg to it, mm."""
        model = self.settings.time_model
        if self.presses:
            leg = math.hypot(x - self.presses[-1][0], y - self.presses[-1][1])
            self.rig_time_s += model.press_time_s(leg)
        else:  # travel counts between presses; the rig's time also has the way from its start
            leg = 0.0
            self.rig_time_s += model.first_press_s(x, y)
        self.travel_mm += leg
        self.presses.append((x, y))
        self.counts[phase] += 1
        self.candidates.mark_pressed(x, y)
        self._seen.append(observations)
        self._note_felt(observations)
        self.height.add(cloud)
        self.gp.add(observations.xy, observations.labels)
        self._maps = None
        return leg

    def _note_felt(self, observations: Observations) -> None:
        """Remember the first press that felt each bead group (a label-1 point inside it)."""
        if self.groups is None or not observations.felt:
            return
        for group in self.groups.at(observations.xy[observations.labels == 1]):
            if group and int(group) not in self.first_felt:
                self.first_felt[int(group)] = len(self.presses) - 1

    def _record(
        self,
        state: PlanningState,
        x: float,
        y: float,
        observations: Observations,
        metrics: dict[str, float] | None,
        timing: dict[str, float],
    ) -> StepRecord:
        return StepRecord(
            state.step,
            state.phase.value,
            x,
            y,
            observations,
            self.gp.n,
            self.gp.theta,
            self.travel_mm,
            self.rig_time_s,
            metrics,
            timing,
        )

    # ------------------------------------------------------------------ schedule

    def _plan(self) -> PlanningState | None:
        """The planning state of the next press, or None when the budget is spent."""
        state = PlanningState(
            self.workspace,
            Phase.PRIOR,
            len(self.presses),
            0,
            np.array(self.presses).reshape(-1, 2),
            self.gp,
            self.candidates,
            settings=self.settings,
            footprint=self.footprint,
        )
        phase = self._next_phase(state.latent_on_candidates)
        if phase is None:
            return None
        state.phase, state.phase_step = phase, self.counts[phase]
        return state

    def _next_phase(self, latent: Callable[[], tuple[np.ndarray, np.ndarray]]) -> Phase | None:
        if self.counts[Phase.PRIOR] < self.budget.prior:
            return Phase.PRIOR
        if not self.exploration_closed:
            if self.counts[Phase.EXPLORATION] < self.budget.exploration and not self._settled(
                latent
            ):
                return Phase.EXPLORATION
            self.exploration_closed = True
        if self.counts[Phase.MAPPING] < self.budget.mapping:
            return Phase.MAPPING
        return None

    def _settled(self, latent: Callable[[], tuple[np.ndarray, np.ndarray]]) -> bool:
        """Whether a stopping rule of the budget ends exploration now."""
        budget = self.budget
        if budget.variance_stop is not None and float(np.mean(latent()[1])) < budget.variance_stop:
            return True
        if budget.misclassified_stop_mm2 is None or self.counts[Phase.EXPLORATION] == 0:
            return False
        p = probit_average(*latent())[self.candidates.allowed]
        cell = self.candidates.step_mm**2
        return float(np.sum(np.minimum(p, 1.0 - p)) * cell) < budget.misclassified_stop_mm2

    # ------------------------------------------------------------------ maps and metrics

    @property
    def observations(self) -> Observations:
        """Every training point so far, in press order."""
        return Observations.concat(self._seen)

    def maps(self) -> tuple[np.ndarray, np.ndarray]:
        """Probability and latent variance on the metric grid for the current fit (cached)."""
        n = len(self.presses)
        if self._maps is None or self._maps[0] != n:
            mean, var = self.gp.latent_grid(self.grid)
            self._maps = (n, probit_average(mean, var), var)
        return self._maps[1], self._maps[2]

    def measure(self, last: bool = True) -> dict[str, float] | None:
        """Metrics against the ground truth, when known and due (every ``metrics_every``).

        At the checkpoints (the snapshot counts and the last press) the metrics are complete:
        the ranking and calibration metrics, and the same metrics of the no-information map
        the same presses would give if none had felt anything (``null_...``).
        """
        n = len(self.presses)
        if self.truth is None or self.groups is None:
            return None
        if not (last or n % self.settings.metrics_every == 0):
            return None
        full = last or n in self.snapshot_at
        if full or self._curves is None:
            probability, variance = self.maps()
            metrics = evaluate_maps(
                probability, variance, self.height.height, self.truth, self.groups, full=full
            )
        else:
            metrics = self._curve_metrics()
        metrics["felt_groups"] = float(len(self.first_felt))
        if full:
            metrics |= self._null_metrics()
        metrics["travel_mm"] = self.travel_mm
        metrics["rig_time_s"] = self.rig_time_s
        return metrics

    def _curve_metrics(self) -> dict[str, float]:
        """The metrics between checkpoints, on the candidate grid (see `CandidateCurves`)."""
        assert self._curves is not None and self.truth is not None
        if self.state is not None:  # the next plan's maps: the policy uses them anyway
            mean, variance = self.state.latent_on_candidates()
        else:
            mean, variance = self.gp.latent_grid(self.candidates.grid)
        coarse = self._curves
        height = self.height.height[coarse.rows, coarse.cols]
        metrics = evaluate_maps(
            probit_average(mean, variance), variance, height, coarse.truth, coarse.groups, False
        )
        metrics["mse_height"] = height_mse(self.height.height, self.truth.height)  # cheap, exact
        return metrics

    def _null_metrics(self) -> dict[str, float]:
        """Metrics of the map the same presses give when none felt anything."""
        assert self.truth is not None
        presses = np.array(self.presses).reshape(-1, 2)
        probability, var = null_maps.get(
            self.settings.gp, presses, self.grid, self.settings.blas_threads
        )
        empty = np.zeros(self.grid.shape, dtype=np.float32)
        scores = evaluate_maps(probability, var, empty, self.truth, self.groups)
        return {f"null_{name}": value for name, value in scores.items() if name != "groups"}

    def snapshot(self) -> MapSnapshot:
        """The maps after the presses so far."""
        probability, variance = self.maps()
        return MapSnapshot(
            len(self.presses),
            probability.astype(np.float32),
            variance.astype(np.float32),
            self.height.height.copy(),
        )

    def result(
        self,
        seed: int,
        policy: dict[str, Any],
        resumed_from: int = 0,
        run_dir: Path | None = None,
    ) -> EpisodeResult:
        """Everything the episode produced so far, as an `EpisodeResult`."""
        truth = self.truth
        baseline = (
            None
            if truth is None
            else {name: base_rate_cross_entropy(truth.mask(name)) for name in GroundTruth.MASKS}
        )
        seen = self.observations
        return EpisodeResult(
            seed=seed,
            policy=policy,
            budget=self.budget,
            steps=list(self.records),
            grid=self.grid,
            final=self.snapshot(),
            snapshots=dict(sorted(self.snapshots.items())),
            baseline_ce=baseline,
            truth=truth,
            X=seen.xy,
            y=seen.labels,
            resumed_from=resumed_from,
            run_dir=run_dir,
            first_felt=dict(sorted(self.first_felt.items())),
        )


@dataclass(frozen=True, eq=False)
class CandidateCurves:
    """The ground truth on the candidate grid, for the metrics between checkpoints.

    The candidate grid is every ``rows, cols`` cell of the metric grid (2.5 mm of 0.5 mm), so
    these metrics are those of the same maps sampled 5 times more coarsely along each axis.
    """

    rows: slice
    cols: slice
    truth: GroundTruth
    groups: BeadGroups


def _candidate_curves(
    candidates: Candidates, grid: Grid, truth: GroundTruth | None, curves: str
) -> CandidateCurves | None:
    """The coarse truth when per-press curves go on the candidate grid and it nests in ``grid``."""
    if truth is None or curves != "candidates":
        return None
    coarse = candidates.grid
    ratio = coarse.shape[1] > 1 and round((coarse.xs[1] - coarse.xs[0]) / (grid.xs[1] - grid.xs[0]))
    if not ratio:
        return None
    rows, cols = slice(None, None, ratio), slice(None, None, ratio)
    nested = np.array_equal(grid.xs[cols], coarse.xs) and np.array_equal(grid.ys[rows], coarse.ys)
    if not nested:
        return None
    sampled = GroundTruth(
        coarse, truth.beads[rows, cols], truth.clusters[rows, cols], truth.height[rows, cols]
    )
    return CandidateCurves(rows, cols, sampled, BeadGroups.of(sampled))


def run_episode(
    rig: Rig,
    policy: Policy,
    *,
    seed: int,
    budget: Budget | None = None,
    settings: EpisodeSettings | None = None,
    ground_truth: GroundTruth | None = None,
    run_dir: str | os.PathLike[str] | RunDirectory | None = None,
    on_step: OnStep | None = None,
    resume: bool = False,
    observers: Sequence[Observer] = (),
    repress: bool = False,
) -> EpisodeResult:
    """Run one exploration-and-mapping episode.

    Args:
        rig: The rig to press with (simulated or real).
        policy: Chooses the presses.
        seed: Seeds the policy's random choices (the rig has its own seed).
        budget: Presses per phase; the paper's 8 + 16 + 128 by default.
        settings: Perception, classifier, grids, snapshots; defaults follow the paper. A policy
            that carries settings (a fixed method's, `PolicySpec.build`) adds them
            (`settings_for`).
        ground_truth: Truth on the metric grid for metrics; by default the rig's, if it has one.
        run_dir: Directory to record the run in (created; must not hold another run unless
            ``resume``): a path, or the `RunDirectory` the caller opened and also handed to
            observers and policies that use it (`MapSnapshots`, `SteeredPolicy`).
        on_step: Called after every press with its record (progress bars, live plots).
        resume: Continue the run recorded in ``run_dir``: its presses are replayed from disk
            (nothing is pressed again), the rig is told where the run stopped (`Rig.resume`),
            and the episode goes on from the next press, ending with the same result as a run
            that never stopped.
        observers: Watch every step with the episode's state (a live view, map snapshots).
        repress: On resume, when a press in the middle of the recording is missing or damaged,
            set the presses after it aside and press them again (otherwise `ResumeGap`).

    Returns:
        The `EpisodeResult`.

    Raises:
        WorkspaceError: The policy chose a press outside the workspace (nothing moved).
        ConfigurationError: ``resume`` with different settings than the run directory's, or
            ``settings`` conflict with the ones the policy carries.
        DataError: The run directory diverges from what this episode does.
        ResumeGap: A press in the middle of the recording is missing and ``repress`` is off.
    """
    budget = budget or Budget()
    settings = settings_for(policy, settings)  # a named method's fixes travel with its policy
    seed = check_seed(seed)
    require_run_dir(run_dir, resume)
    truth = ground_truth
    if truth is None:
        truth = rig.ground_truth(rig.workspace.grid(settings.metric_step_mm))
    policy.reset(rig.workspace, budget.prior, policy_generator(seed))
    recorder = None
    if run_dir is not None:
        config = _run_config(rig, policy, seed, budget, settings, truth is not None)
        run = run_dir if isinstance(run_dir, RunDirectory) else RunDirectory(run_dir)
        recorder = RunRecorder.open(run, config, resume, settings.save_images, repress)
        recorder.begin(rig, truth, resume)
    episode = Episode(
        rig.workspace,
        budget,
        settings,
        truth,
        recorder,
        rig.object_region(),
        observers,
        rig.footprint(),
    )
    started = time.perf_counter()
    with _blas_threads(settings.blas_threads):
        while (state := episode.state) is not None:
            clock = time.perf_counter()
            x, y = policy.choose(state)
            timing = {"plan_s": _lap(clock)}
            if recorder is not None and recorder.replays(state.step):
                step = episode.replay(x, y, *recorder.recorded(state.step, x, y))
            else:
                step = episode.press(rig, x, y, timing)
            if on_step is not None:
                on_step(step.record)
    replayed = 0 if recorder is None else recorder.replay
    run_path = None if recorder is None else recorder.run.path
    result = episode.result(seed, policy.describe(), replayed, run_path)
    if recorder is not None:
        write_result(recorder.run, result, time.perf_counter() - started)
    return result


@contextmanager
def _blas_threads(limit: int | None) -> Iterator[None]:
    if limit is None:
        yield
        return
    with threadpool_limits(limits=limit, user_api="blas"):
        yield


def _run_config(
    rig: Rig, policy: Policy, seed: int, budget: Budget, settings: EpisodeSettings, truth: bool
) -> dict[str, Any]:
    return {
        "seed": seed,
        "policy": policy.describe(),
        "budget": budget.to_json(),
        "settings": settings.to_json(),
        "workspace": asdict(rig.workspace),
        "rig": dict(rig.describe()),
        "object_region": _region_json(rig.object_region()),  # the candidates' region
        "footprint": _footprint_json(rig.footprint()),  # the sensor's, as the policy got it
        "ground_truth": truth,
        "versions": {
            "palpate": __version__,
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "opencv": cv2.__version__,
        },
    }


def _region_json(region: ObjectRegion | None) -> dict[str, Any] | None:
    return None if region is None else region.to_json()


def _footprint_json(footprint: SensorFootprint | None) -> dict[str, Any] | None:
    return None if footprint is None else footprint.to_json()


def object_region(value: Mapping[str, Any] | None) -> ObjectRegion | None:
    """The object region a run's ``run.json`` holds (None when the rig had none)."""
    return None if value is None else ObjectRegion.from_json(value)


def _lap(start: float) -> float:
    return time.perf_counter() - start
