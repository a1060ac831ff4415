"""The episode loop: press, perceive, refit the classifier, measure, choose the next press.

`run_episode` is a plain function of (rig, policy, budget, seed); with a run directory it records
every step as it happens and resumes an interrupted run to the same result.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import scipy

from explore import __version__
from explore.errors import ConfigurationError, DataError
from explore.gp import GPParams, LaplaceGPC, probit_average
from explore.journal import RunDirectory, check_compatible
from explore.metrics import RigTimeModel, base_rate_cross_entropy, evaluate_maps
from explore.perception import Observation, PerceptionParams, perceive
from explore.policies import Candidates, Phase, PlanningState, Policy
from explore.rig import Grid, GroundTruth, Rig, Workspace
from explore.topography import HeightMap

__all__ = [
    "Budget",
    "EpisodeResult",
    "EpisodeSettings",
    "MapSnapshot",
    "StepRecord",
    "default_snapshots",
    "load_result",
    "run_episode",
]

log = logging.getLogger(__name__)

_SAME_POINT_MM = 1e-6


@dataclass(frozen=True)
class Budget:
    """How many presses each phase gets.

    Attributes:
        prior: Presses of the space-filling prior (paper: 8).
        exploration: Presses of exploration (paper: 16).
        mapping: Presses of mapping (paper: 128).
        variance_stop: End exploration early once the mean latent variance over the candidate
            grid drops below this; None never ends it early.
    """

    prior: int = 8
    exploration: int = 16
    mapping: int = 128
    variance_stop: float | None = None

    def __post_init__(self) -> None:
        for name in ("prior", "exploration", "mapping"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigurationError(f"budget.{name} must be a non-negative integer: {value!r}")
        if self.total == 0:
            raise ConfigurationError("the budget must allow at least one press")
        stop = self.variance_stop
        if stop is not None and not (math.isfinite(stop) and stop > 0):
            raise ConfigurationError(f"budget.variance_stop must be positive, got {stop!r}")

    @property
    def total(self) -> int:
        """Largest number of presses."""
        return self.prior + self.exploration + self.mapping


def default_snapshots(budget: Budget) -> tuple[int, ...]:
    """Press counts at which maps are kept for figures.

    The paper shows the maps after the prior and +8, +16, +32, +64 samples (Fig. 6) and the
    topography after exploration and +16, +32, +64, +128 mapping samples (Fig. 8).
    """
    explored = budget.prior + budget.exploration
    counts = {budget.prior + k for k in (0, 8, 16, 32, 64)}
    counts |= {explored + k for k in (0, 16, 32, 64, 128)}
    return tuple(sorted(c for c in counts if 0 < c <= budget.total))


@dataclass(frozen=True)
class EpisodeSettings:
    """Everything about an episode that is neither the rig, the policy, the budget nor the seed.

    Attributes:
        perception: Threshold and minimum cluster area.
        gp: Classifier settings.
        candidate_step_mm: Spacing of the candidate grid, mm (paper: 2.5).
        metric_step_mm: Spacing of the grid of metrics, maps and topography, mm (paper: 0.5).
        metrics_every: Compute metrics every this many presses (and at the last one).
        save_images: Store each press's depth image in the run directory.
        snapshots: Press counts at which to keep the maps; None for `default_snapshots`.
        time_model: Rig-time estimate of a press cycle.
    """

    perception: PerceptionParams = field(default_factory=PerceptionParams)
    gp: GPParams = field(default_factory=GPParams)
    candidate_step_mm: float = 2.5
    metric_step_mm: float = 0.5
    metrics_every: int = 1
    save_images: bool = True
    snapshots: tuple[int, ...] | None = None
    time_model: RigTimeModel = field(default_factory=RigTimeModel)

    def __post_init__(self) -> None:
        for name in ("candidate_step_mm", "metric_step_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f"{name} must be a positive number of mm, got {value!r}")
        if self.metrics_every < 1:
            raise ConfigurationError(f"metrics_every must be >= 1, got {self.metrics_every!r}")

    def to_json(self) -> dict[str, Any]:
        """A JSON-able form (the run directory checks it on resume)."""
        out = asdict(self)
        out.pop("save_images")  # how much is stored does not change the result
        return out


@dataclass(frozen=True)
class StepRecord:
    """What happened at one press (one line of ``steps.jsonl``).

    Attributes:
        index: Press index (0-based).
        phase: ``prior``, ``exploration`` or ``mapping``.
        x: Press x, mm.
        y: Press y, mm.
        observations: Training points the press gave.
        n_train: Training points after the press.
        theta: Classifier hyperparameters after the refit (length_mm, amplitude).
        travel_mm: Travel between presses so far, mm.
        rig_time_s: Estimated rig time so far, s.
        metrics: Map metrics after the press, when ground truth was known and measured.
        timing: Wall time of each stage of this step, s.
    """

    index: int
    phase: str
    x: float
    y: float
    observations: tuple[Observation, ...]
    n_train: int
    theta: tuple[float, float]
    travel_mm: float
    rig_time_s: float
    metrics: dict[str, float] | None
    timing: dict[str, float]

    @property
    def n_clusters(self) -> int:
        """Clusters the press detected."""
        return sum(o.label for o in self.observations)

    def to_json(self) -> dict[str, Any]:
        """The JSON form written to ``steps.jsonl``."""
        out = asdict(self)
        out["observations"] = [[o.x, o.y, o.label] for o in self.observations]
        return out

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> StepRecord:
        """Read a record written by `to_json`."""
        try:
            return cls(
                index=int(record["index"]),
                phase=str(record["phase"]),
                x=float(record["x"]),
                y=float(record["y"]),
                observations=tuple(
                    Observation(float(x), float(y), int(label))
                    for x, y, label in record["observations"]
                ),
                n_train=int(record["n_train"]),
                theta=(float(record["theta"][0]), float(record["theta"][1])),
                travel_mm=float(record["travel_mm"]),
                rig_time_s=float(record["rig_time_s"]),
                metrics=None if record["metrics"] is None else dict(record["metrics"]),
                timing=dict(record["timing"]),
            )
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise DataError(f"malformed step record ({error!r})") from None


@dataclass(frozen=True, eq=False)
class MapSnapshot:
    """Maps on the metric grid after a number of presses.

    Attributes:
        presses: Presses done.
        probability: ``(ny, nx)`` presence probability.
        variance: ``(ny, nx)`` latent variance.
        height: ``(ny, nx)`` fused height map, mm.
    """

    presses: int
    probability: np.ndarray
    variance: np.ndarray
    height: np.ndarray


@dataclass(eq=False)
class EpisodeResult:
    """Everything an episode produced.

    Attributes:
        seed: The episode's seed.
        policy: The policy's description.
        budget: The budget.
        steps: One record per press.
        grid: The metric grid the maps live on.
        final: The maps after the last press.
        snapshots: Maps kept for figures, by press count.
        baseline_ce: Cross-entropy of the base-rate map per mask (when ground truth was known).
        truth: The ground truth used for metrics, if any.
        X: ``(n, 2)`` final training points, mm.
        y: ``(n,)`` final labels.
        resumed_from: Presses replayed from the run directory (0 for a fresh run).
        run_dir: The run directory, if one was written.
    """

    seed: int
    policy: dict[str, Any]
    budget: Budget
    steps: list[StepRecord]
    grid: Grid
    final: MapSnapshot
    snapshots: dict[int, MapSnapshot]
    baseline_ce: dict[str, float] | None
    truth: GroundTruth | None
    X: np.ndarray
    y: np.ndarray
    resumed_from: int = 0
    run_dir: Path | None = None

    @property
    def presses(self) -> np.ndarray:
        """``(k, 2)`` where every press went, mm."""
        return np.array([[s.x, s.y] for s in self.steps]).reshape(-1, 2)

    def series(self, key: str) -> np.ndarray:
        """A metric over the presses (NaN where it was not measured)."""
        return np.array(
            [np.nan if s.metrics is None else s.metrics.get(key, np.nan) for s in self.steps]
        )

    def phase_counts(self) -> dict[str, int]:
        """Presses per phase."""
        counts = {phase.value: 0 for phase in Phase}
        for step in self.steps:
            counts[step.phase] += 1
        return counts


OnStep = Callable[[StepRecord], None]


class _Episode:
    """The state of one running episode (see `run_episode`)."""

    def __init__(
        self,
        rig: Rig,
        policy: Policy,
        seed: int,
        budget: Budget,
        settings: EpisodeSettings,
        truth: GroundTruth | None,
    ) -> None:
        self.rig, self.policy, self.seed, self.budget = rig, policy, seed, budget
        self.settings, self.truth = settings, truth
        self.workspace = rig.workspace
        self.grid = self.workspace.grid(settings.metric_step_mm)
        self.candidates = Candidates(self.workspace, settings.candidate_step_mm)
        self.gp: LaplaceGPC = settings.gp.build()
        self.height = HeightMap(self.grid)
        self.presses: list[tuple[float, float]] = []
        self.obs_x: list[tuple[float, float]] = []
        self.obs_y: list[int] = []
        self.counts = {phase: 0 for phase in Phase}
        self.exploration_closed = False
        self.travel_mm = 0.0
        self.rig_time_s = 0.0
        self.steps: list[StepRecord] = []
        self.snapshot_at = set(settings.snapshots or default_snapshots(budget))
        self.snapshots: dict[int, MapSnapshot] = {}
        self._maps: tuple[int, np.ndarray, np.ndarray] | None = None
        policy_rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
        policy.reset(self.workspace, budget.prior, policy_rng)

    # ------------------------------------------------------------------ schedule

    def next_phase(self, state_latent: Callable[[], tuple[np.ndarray, np.ndarray]]) -> Phase | None:
        if self.counts[Phase.PRIOR] < self.budget.prior:
            return Phase.PRIOR
        if not self.exploration_closed:
            stop = self.budget.variance_stop
            low = stop is not None and float(np.mean(state_latent()[1])) < stop
            if self.counts[Phase.EXPLORATION] < self.budget.exploration and not low:
                return Phase.EXPLORATION
            self.exploration_closed = True
        if self.counts[Phase.MAPPING] < self.budget.mapping:
            return Phase.MAPPING
        return None

    def planning_state(self) -> PlanningState | None:
        state = PlanningState(
            self.workspace, Phase.PRIOR, len(self.presses), 0,
            np.array(self.presses).reshape(-1, 2), self.gp, self.candidates,
        )  # fmt: skip
        phase = self.next_phase(state.latent_on_candidates)
        if phase is None:
            return None
        state.phase, state.phase_step = phase, self.counts[phase]
        return state

    # ------------------------------------------------------------------ one step

    def absorb(self, x: float, y: float, observations: np.ndarray, cloud: np.ndarray) -> None:
        """Add one press's observations and cloud, then refit the classifier."""
        if self.presses:
            px, py = self.presses[-1]
            leg = math.hypot(x - px, y - py)
        else:
            leg = 0.0
        self.travel_mm += leg
        self.rig_time_s += self.settings.time_model.press_time_s(leg)
        self.presses.append((x, y))
        self.candidates.mark_pressed(x, y)
        for ox, oy, label in observations:
            self.obs_x.append((float(ox), float(oy)))
            self.obs_y.append(int(label))
        self.height.add(cloud)
        self.gp.fit(np.array(self.obs_x).reshape(-1, 2), np.array(self.obs_y))
        self._maps = None

    def maps(self) -> tuple[np.ndarray, np.ndarray]:
        """Probability and variance on the metric grid for the current fit (cached)."""
        n = len(self.presses)
        if self._maps is None or self._maps[0] != n:
            mean, var = self.gp.latent_grid(self.grid)
            self._maps = (n, probit_average(mean, var), var)
        return self._maps[1], self._maps[2]

    def measure(self, last: bool) -> dict[str, float] | None:
        n = len(self.presses)
        if self.truth is None or not (last or n % self.settings.metrics_every == 0):
            return None
        probability, variance = self.maps()
        metrics = evaluate_maps(probability, variance, self.height.height, self.truth)
        metrics["travel_mm"] = self.travel_mm
        metrics["rig_time_s"] = self.rig_time_s
        return metrics

    def keep_snapshot(self) -> None:
        n = len(self.presses)
        if n in self.snapshot_at:
            probability, variance = self.maps()
            self.snapshots[n] = MapSnapshot(
                n, probability.astype(np.float32), variance.astype(np.float32),
                self.height.height.copy(),
            )  # fmt: skip


def run_episode(
    rig: Rig,
    policy: Policy,
    *,
    seed: int,
    budget: Budget | None = None,
    settings: EpisodeSettings | None = None,
    ground_truth: GroundTruth | None = None,
    run_dir: str | Path | None = None,
    on_step: OnStep | None = None,
    resume: bool = False,
) -> EpisodeResult:
    """Run one exploration-and-mapping episode.

    Args:
        rig: The rig to press with (simulated or real).
        policy: Chooses the presses.
        seed: Seeds the policy's random choices (the rig has its own seed).
        budget: Presses per phase; the paper's 8 + 16 + 128 by default.
        settings: Perception, classifier, grids, snapshots; defaults follow the paper.
        ground_truth: Truth on the metric grid for metrics; by default the rig's, if it has one.
        run_dir: Directory to record the run in (created; must not hold another run unless
            ``resume``).
        on_step: Called after every press with its record (progress bars, live plots).
        resume: Continue the run recorded in ``run_dir``: its presses are replayed from disk
            (nothing is pressed again) and the episode goes on from the next one, ending with
            the same result as a run that never stopped.

    Returns:
        The `EpisodeResult`.

    Raises:
        WorkspaceError: The policy chose a press outside the workspace (nothing moved).
        ConfigurationError: ``resume`` with different settings than the run directory's.
        DataError: The run directory diverges from what this episode does.
    """
    budget = budget or Budget()
    settings = settings or EpisodeSettings()
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigurationError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    truth = ground_truth if ground_truth is not None else _rig_truth(rig, settings)
    episode = _Episode(rig, policy, seed, budget, settings, truth)
    if truth is not None and truth.grid.shape != episode.grid.shape:
        raise DataError(
            f"ground truth grid {truth.grid.shape} is not the metric grid {episode.grid.shape}"
        )
    if resume and run_dir is None:
        raise ConfigurationError("resume needs the run directory to resume")
    config = _run_config(rig, policy, seed, budget, settings, truth is not None)
    run, stored, replay = _open_run(run_dir, config, resume)
    started = time.perf_counter()
    state = episode.planning_state()
    while state is not None:
        state = _step(episode, state, run, stored, replay, on_step)
    result = _result(episode, run, replay)
    if run is not None:
        _write_final(run, result, time.perf_counter() - started)
    return result


def _rig_truth(rig: Rig, settings: EpisodeSettings) -> GroundTruth | None:
    method = getattr(rig, "ground_truth", None)
    if not callable(method):
        return None
    return method(rig.workspace.grid(settings.metric_step_mm))


def _run_config(
    rig: Rig, policy: Policy, seed: int, budget: Budget, settings: EpisodeSettings, truth: bool
) -> dict[str, Any]:
    describe = getattr(rig, "describe", None)
    return {
        "seed": seed,
        "policy": policy.describe(),
        "budget": asdict(budget),
        "settings": settings.to_json(),
        "workspace": asdict(rig.workspace),
        "rig": dict(describe()) if callable(describe) else {"class": type(rig).__name__},
        "ground_truth": truth,
        "versions": {
            "palpate": __version__,
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "opencv": cv2.__version__,
        },
    }


_CHECKED_KEYS = ("seed", "policy", "budget", "settings", "workspace")


def _open_run(
    run_dir: str | Path | None, config: dict[str, Any], resume: bool
) -> tuple[RunDirectory | None, list[dict[str, Any]], int]:
    """Create or reopen the run directory; return it, its valid step lines and presses to replay."""
    if run_dir is None:
        return None, [], 0
    if not resume:
        return RunDirectory.create(run_dir, config), [], 0
    run = RunDirectory.open(run_dir)
    check_compatible(
        {k: run.config.get(k) for k in _CHECKED_KEYS},
        {k: config[k] for k in _CHECKED_KEYS},
        "run",
    )
    stored_identity = run.config.get("rig", {}).get("identity")
    if stored_identity is not None:
        check_compatible(stored_identity, config["rig"].get("identity", {}), "rig.identity")
    steps = run.read_steps()
    if steps.damaged_line is not None:
        log.warning(
            "%s:%d: %s; keeping the %d records before it",
            run.steps_path, steps.damaged_line, steps.reason, len(steps.records),
        )  # fmt: skip
    replay = run.readable_touches()
    stored = steps.records[:replay]
    run.rewrite_steps(stored)
    log.info("resuming %s: replaying %d recorded presses", run.path, replay)
    return run, stored, replay


def _step(
    episode: _Episode,
    state: PlanningState,
    run: RunDirectory | None,
    stored: list[dict[str, Any]],
    replay: int,
    on_step: OnStep | None,
) -> PlanningState | None:
    """Carry out the press ``state`` plans; return the plan of the next one (None at the end)."""
    index = state.step
    timing: dict[str, float] = {}
    clock = time.perf_counter()
    x, y = episode.policy.choose(state)
    episode.workspace.check(x, y)
    timing["plan_s"] = _lap(clock)
    if index < replay:
        assert run is not None
        recorded = run.read_touch(index)
        if math.hypot(recorded.x - x, recorded.y - y) > _SAME_POINT_MM:
            raise DataError(
                f"{run.touch_path(index)}: recorded press at ({recorded.x:.3f}, {recorded.y:.3f}) "
                f"mm, but this episode chooses ({x:.3f}, {y:.3f}); the run directory does not "
                "belong to this configuration"
            )
        observations, cloud = recorded.observations, recorded.cloud
    else:
        clock = time.perf_counter()
        touch = episode.rig.press(x, y)
        timing["press_s"] = _lap(clock)
        clock = time.perf_counter()
        perception = perceive(touch, episode.settings.perception)
        observations = np.array([[o.x, o.y, o.label] for o in perception.observations])
        cloud = perception.cloud
        timing["perceive_s"] = _lap(clock)
        if run is not None:
            run.write_touch(index, touch, perception, episode.settings.save_images)
    clock = time.perf_counter()
    episode.absorb(x, y, observations, cloud)
    episode.counts[state.phase] += 1
    timing["fit_s"] = _lap(clock)
    next_state = episode.planning_state()
    last = next_state is None
    if index < len(stored):
        record = StepRecord.from_json(stored[index])
    else:
        clock = time.perf_counter()
        metrics = episode.measure(last)
        timing["metrics_s"] = _lap(clock)
        record = StepRecord(
            index, state.phase.value, x, y,
            tuple(Observation(float(a), float(b), int(c)) for a, b, c in observations),
            episode.gp.n, episode.gp.theta, episode.travel_mm, episode.rig_time_s,
            metrics, timing,
        )  # fmt: skip
        if run is not None:
            run.append_step(record.to_json())
    episode.keep_snapshot()
    episode.steps.append(record)
    if on_step is not None:
        on_step(record)
    return next_state


def _lap(start: float) -> float:
    return time.perf_counter() - start


def _result(episode: _Episode, run: RunDirectory | None, replay: int) -> EpisodeResult:
    probability, variance = episode.maps()
    final = MapSnapshot(
        len(episode.presses), probability.astype(np.float32), variance.astype(np.float32),
        episode.height.height.copy(),
    )  # fmt: skip
    truth = episode.truth
    baseline = (
        None
        if truth is None
        else {name: base_rate_cross_entropy(truth.mask(name)) for name in GroundTruth.MASKS}
    )
    return EpisodeResult(
        seed=episode.seed,
        policy=episode.policy.describe(),
        budget=episode.budget,
        steps=episode.steps,
        grid=episode.grid,
        final=final,
        snapshots=dict(sorted(episode.snapshots.items())),
        baseline_ce=baseline,
        truth=truth,
        X=np.array(episode.obs_x).reshape(-1, 2),
        y=np.array(episode.obs_y, dtype=int),
        resumed_from=replay,
        run_dir=None if run is None else run.path,
    )


def _write_final(run: RunDirectory, result: EpisodeResult, wall_s: float) -> None:
    """Write the final maps, the snapshots, the topography and a summary."""
    run.write_arrays("maps", _map_arrays(result.final, result.grid))
    snapshot_arrays: dict[str, np.ndarray] = {}
    for count, snap in result.snapshots.items():
        for name in ("probability", "variance", "height"):
            snapshot_arrays[f"{name}_{count:05d}"] = getattr(snap, name)
    run.write_arrays("snapshots", snapshot_arrays)
    run.write_arrays("training", {"X": result.X, "y": result.y})
    height = HeightMap(result.grid)
    height.height = result.final.height
    height.to_ply(run.path / "topography.ply")
    last = result.steps[-1] if result.steps else None
    run.write_json(
        "result",
        {
            "complete": True,
            "presses": len(result.steps),
            "phases": result.phase_counts(),
            "final_metrics": None if last is None else last.metrics,
            "baseline_ce": result.baseline_ce,
            "theta": None if last is None else list(last.theta),
            "resumed_from": result.resumed_from,
            "wall_time_s": wall_s,
        },
    )


def _map_arrays(snapshot: MapSnapshot, grid: Grid) -> dict[str, np.ndarray]:
    return {
        "xs": grid.xs,
        "ys": grid.ys,
        "probability": snapshot.probability,
        "variance": snapshot.variance,
        "height": snapshot.height,
        "presses": np.array(snapshot.presses),
    }


def load_result(path: str | Path) -> EpisodeResult:
    """Read an episode back from its run directory (complete or not) without running anything.

    An unfinished run gives its steps so far; its maps are those of the last snapshot written,
    or empty maps when the episode never finished.
    """
    run = RunDirectory.open(path)
    steps_log = run.read_steps()
    if steps_log.damaged_line is not None:
        log.warning("%s:%d: %s", run.steps_path, steps_log.damaged_line, steps_log.reason)
    steps = [StepRecord.from_json(r) for r in steps_log.records]
    budget = Budget(**run.config["budget"])
    complete = (run.path / "maps.npz").is_file()
    if complete:
        maps = run.read_arrays("maps")
        grid = Grid(maps["xs"], maps["ys"])
        final = MapSnapshot(
            int(maps["presses"]), maps["probability"], maps["variance"], maps["height"]
        )
        snapshots = _read_snapshots(run)
        training = run.read_arrays("training")
        X, y = training["X"], training["y"]
        summary = run.read_json("result")
        baseline = summary.get("baseline_ce")
        resumed = int(summary.get("resumed_from", 0))
    else:
        workspace = run.config["workspace"]
        step = float(run.config["settings"]["metric_step_mm"])
        grid = Workspace(**workspace).grid(step)
        empty = np.zeros(grid.shape, dtype=np.float32)
        final = MapSnapshot(len(steps), empty, empty, empty)
        snapshots, baseline, resumed = {}, None, 0
        X = np.array([[o.x, o.y] for s in steps for o in s.observations]).reshape(-1, 2)
        y = np.array([o.label for s in steps for o in s.observations], dtype=int)
    return EpisodeResult(
        seed=int(run.config["seed"]),
        policy=dict(run.config["policy"]),
        budget=budget,
        steps=steps,
        grid=grid,
        final=final,
        snapshots=snapshots,
        baseline_ce=baseline,
        truth=None,
        X=X,
        y=y,
        resumed_from=resumed,
        run_dir=run.path,
    )


def _read_snapshots(run: RunDirectory) -> dict[int, MapSnapshot]:
    arrays = run.read_arrays("snapshots")
    counts = sorted({int(name.rsplit("_", 1)[1]) for name in arrays})
    return {
        c: MapSnapshot(
            c,
            arrays[f"probability_{c:05d}"],
            arrays[f"variance_{c:05d}"],
            arrays[f"height_{c:05d}"],
        )
        for c in counts
    }
