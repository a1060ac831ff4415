"""The exploration problem as a Gymnasium environment (`EmbeddedBeadsEnv`) over a `SimRig`.

Each step is the method's own `Episode.press`; importing this module registers the env as
``palpate/EmbeddedBeads-v0``. `palpate.sim.agent` runs any policy in it.
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import math
from collections.abc import Mapping
from contextlib import AbstractContextManager, nullcontext
from dataclasses import fields
from os import PathLike
from typing import Any, TypeVar

import cv2
import gymnasium
import numpy as np
from gymnasium import spaces
from threadpoolctl import ThreadpoolController

from palpate.explore.episode import Episode
from palpate.explore.errors import ConfigurationError, PalpateError, WorkspaceError
from palpate.explore.method.gp import GPParams, probit_average
from palpate.explore.method.metrics import average_precision, cross_entropy
from palpate.explore.method.perception import deformation
from palpate.explore.method.policies import PlanningState
from palpate.explore.method.settings import Budget, EpisodeSettings
from palpate.explore.rig import GroundTruth, Workspace
from palpate.explore.seeding import check_seed
from palpate.explore.views.watch import maps_picture
from palpate.sim.geometry import PlateGeometry
from palpate.sim.params import SensorParams
from palpate.sim.plate import BeadConfiguration, generate
from palpate.sim.rig import SimRig
from palpate.sim.sensor import DenseTact, reference_image
from palpate.sim.window import PictureWindow

__all__ = [
    "DEFORMATION_LIMIT_MM",
    "ENV_ID",
    "LEARNING_REFIT_EVERY",
    "LEARNING_SENSOR",
    "LEARNING_SETTINGS",
    "REWARDS",
    "ActionError",
    "EmbeddedBeadsEnv",
    "EnvStateError",
    "register_env",
]

log = logging.getLogger(__name__)

ENV_ID = "palpate/EmbeddedBeads-v0"
# Upper bound of the deformation observation, mm. The gel deforms by a few mm at most
# (ARCHITECTURE.md, Testbed), so the clip only guards the declared space against a pathological
# sensor setting.
DEFORMATION_LIMIT_MM = 20.0
_SEED_RANGE = 2**32
_GENERATOR_OPTIONS = tuple(
    name for name in inspect.signature(generate).parameters if name not in ("rng", "plate")
)
_RESET_OPTIONS = ("configuration",)
# What a step's reward is the gain of: the map's negated cross-entropy (the default), or its
# average precision (what the leaderboard ranks policies by).
REWARDS = ("cross_entropy", "average_precision")
# The env's defaults are for learning (docs/gymnasium.md): theta refitted at every 8th press, a
# cadence chosen from benchmarks/refit_cadence.py (how far the reward moves against the full
# refit's), the candidates' variance in single precision (the observation is float32 anyway),
# and the relief computed from the holes' circles and the beads' spheres rather than ray cast.
# `paper=True` gives the paper's settings instead (what `palpate run` uses).
LEARNING_REFIT_EVERY = 8
LEARNING_SETTINGS = EpisodeSettings(
    gp=GPParams(refit_every=LEARNING_REFIT_EVERY, grid_precision="single")
)
LEARNING_SENSOR = SensorParams(renderer="computed")

Configuration = BeadConfiguration | str | PathLike[str]
_Params = TypeVar("_Params", Budget, SensorParams, EpisodeSettings)


class ActionError(WorkspaceError):
    """An action is not a finite point of the action box [-1, 1]^2 (nothing was pressed)."""


class EnvStateError(PalpateError, RuntimeError):
    """The environment cannot step now: not reset yet, the episode is over, or it is closed."""


class EmbeddedBeadsEnv(gymnasium.Env[dict[str, Any], np.ndarray]):
    """Tactile exploration of beads under foam: choose presses, learn the bead map.

    Each episode presses a `SimRig` over one bead configuration, and the method's `Episode`
    (perception, Laplace GP classifier, metrics) absorbs every press. The press budget and its
    phases are those of `run_episode`; the agent chooses every press, prior ones included.

    Action: ``Box(-1, 1, (2,), float64)``, the next press (ax, ay), mapped to the workspace by
    ``Workspace.from_unit((a + 1) / 2)`` (-1 is x_min or y_min, +1 x_max or y_max) and pressed
    exactly there. A NaN, infinite or out-of-box action raises `ActionError`.

    Observation, a Dict (sizes for the default plate, sensor and ``deformation_px=64``):

    - ``deformation``: ``(64, 64)`` float32 mm in [0, 20]: ``|depth - reference|`` of the latest
      press over the gel (not thresholded), area-averaged from the 640 x 640 sensor image
      (0.55 mm per pixel, 35.2 mm across); image convention, column along +x, row along -y;
      zeros before the first press.
    - ``probability``: ``(37, 121)`` float32 in [0, 1]: presence probability on the candidate
      grid (2.5 mm), indexed ``[iy, ix]`` with row 0 at y = y_min.
    - ``variance``: ``(37, 121)`` float32 in ``[0, amplitude_bound^2]`` (400 by default): the
      GP's latent variance on the same grid.
    - ``presses``: ``Discrete(budget.total + 1)``, presses so far.
    - ``position``: ``(2,)`` float64 in [-1, 1]: the latest press in action units ((0, 0) before
      the first), so a travel cost stays Markov.

    Reward: the drop of the cross-entropy of the probability map against the ``mask`` of the
    ground truth, minus ``travel_cost_per_mm`` times the travel from the previous press. Without
    travel cost an episode's rewards sum to the no-data map's cross-entropy (ln 2 with the
    paper's zero prior mean) minus the final one. With ``reward="average_precision"`` it is the
    rise of the map's average precision against the mask instead (the episode's rewards sum to
    the final AP less the no-data map's, the base rate; 0 on a plate without beads, where AP is
    undefined). ``info`` holds the step's ``metrics``, the press's ``phase`` and the
    ``next_phase`` (None at the end). With ``reward_grid="candidates"`` (the default) the
    reward is taken on the 2.5 mm candidate grid, from the maps the observation needs anyway,
    and ``metrics`` holds only the cross-entropy (and the AP, with that reward), travel and rig
    time; with ``"metric"`` (``paper=True``) it is taken on the 0.5 mm metric
    grid and ``metrics`` holds every metric (see `explore.method.metrics.evaluate_maps`, plus
    ``travel_mm`` and ``rig_time_s``), as `run_episode` records them.

    Defaults are for learning: the candidate-grid reward, theta refitted at every
    `LEARNING_REFIT_EVERY`-th press (`LEARNING_SETTINGS`; the Newton mode still moves at every
    press), the grid variance's product in single precision (`GPParams.grid_precision`) and
    the computed relief (`LEARNING_SENSOR`, `sim.computed_relief`). ``paper=True``
    makes the defaults the paper's (`EpisodeSettings()`, `SensorParams()`, the metric-grid
    reward): the steps `palpate run` takes. Arguments given explicitly win over either set.

    The episode terminates when the press budget is spent (never truncates). ``reset(seed=s)``
    draws the configuration from the env's generator (unless ``options={"configuration": ...}``
    or the constructor's ``configuration`` gives one) and uses ``s`` as the rig's noise seed
    and the episode seed, so ``reset(seed=s, options={"configuration": c})`` presses the same
    rig as ``palpate run c --seed s``. A reset without a seed draws the episode seed from the
    generator. Render modes: ``rgb_array`` (probability | variance | ground truth on the metric
    grid, +y up, presses marked), ``human`` (the same picture in a window, redrawn at every
    reset and step, at most ``metadata["render_fps"]`` a second; needs the ``human`` extra,
    pygame) and ``depth_array`` (the sensor's depth image, full size, float32 mm: the gel at
    rest before the first press, then the latest press's).

    Args:
        budget: Presses per phase (a `Budget` or a mapping of its fields); the paper's 8 + 16 +
            128 by default.
        sensor: Sensor parameters: a `SensorParams` (used as given) or a mapping of fields that
            replace the defaults' (`LEARNING_SENSOR`, or `SensorParams()` with ``paper``).
        settings: Perception, classifier and grids: an `EpisodeSettings` (used as given) or a
            mapping of fields that replace the defaults' (`LEARNING_SETTINGS`, or
            `EpisodeSettings()` with ``paper``). The reward needs the metrics at every press, so
            ``metrics_every`` is not used; images and snapshots are not kept. ``blas_threads``
            holds for the env's work (one thread by default, as in `run_episode`).
        plate: Plate geometry (the paper's by default).
        configuration: Bead configuration (or plate file) of every episode; None draws one per
            reset.
        generator: Options of `sim.plate.generate` for the drawn configurations (``clusters``,
            ``beads_mean``, ...).
        mask: Ground-truth mask of the reward, ``"clusters"`` (headline) or ``"beads"``.
        travel_cost_per_mm: Reward subtracted per mm of travel between presses (>= 0).
        deformation_px: Side of the deformation observation, px (at most the sensor's image).
        render_mode: ``"rgb_array"``, ``"human"``, ``"depth_array"`` or None.
        reward_grid: ``"candidates"`` (the 2.5 mm candidate grid, the cross-entropy only: many
            times faster) or ``"metric"`` (the 0.5 mm grid, every metric each step); None is
            ``"candidates"``, or ``"metric"`` with ``paper``.
        reward: What the reward is the gain of: ``"cross_entropy"`` (its drop) or
            ``"average_precision"`` (its rise), on ``reward_grid``.
        paper: Make the paper's settings the defaults of ``sensor``, ``settings`` and
            ``reward_grid`` instead of the learning ones.

    Raises:
        ConfigurationError: A parameter is invalid (the message names it), or
            ``render_mode="human"`` without pygame (the message names the extra).
    """

    metadata = {"render_modes": ["rgb_array", "human", "depth_array"], "render_fps": 2}  # noqa: RUF012

    def __init__(
        self,
        *,
        budget: Budget | Mapping[str, Any] | None = None,
        sensor: SensorParams | Mapping[str, Any] | None = None,
        settings: EpisodeSettings | Mapping[str, Any] | None = None,
        plate: PlateGeometry | None = None,
        configuration: Configuration | None = None,
        generator: Mapping[str, Any] | None = None,
        mask: str = "clusters",
        travel_cost_per_mm: float = 0.0,
        deformation_px: int = 64,
        render_mode: str | None = None,
        reward_grid: str | None = None,
        paper: bool = False,
        reward: str = "cross_entropy",
    ) -> None:
        if not isinstance(paper, bool):
            raise ConfigurationError(f"paper must be True or False, got {paper!r}", key="paper")
        self.paper = paper
        self.budget = _params(budget, Budget(), "budget")
        self.sensor = _params(sensor, SensorParams() if paper else LEARNING_SENSOR, "sensor")
        self.settings = _params(
            settings, EpisodeSettings() if paper else LEARNING_SETTINGS, "settings"
        )
        if reward_grid is None:
            reward_grid = "metric" if paper else "candidates"
        self.plate = plate or PlateGeometry()
        self.workspace: Workspace = self.plate.workspace()
        self.generator = _generator_options(generator)
        self.mask = _check_mask(mask)
        if reward_grid not in ("metric", "candidates"):
            raise ConfigurationError(
                f"reward_grid must be metric or candidates, got {reward_grid!r}", key="reward_grid"
            )
        self.reward_grid = reward_grid
        if reward not in REWARDS:
            raise ConfigurationError(
                f"reward must be one of {list(REWARDS)}, got {reward!r}", key="reward"
            )
        self.reward = reward
        self._coarse: GroundTruth | None = None
        self.travel_cost_per_mm = _check_travel_cost(travel_cost_per_mm)
        self.deformation_px = _check_deformation_px(deformation_px, self.sensor)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigurationError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}",
                key="render_mode",
            )
        self.render_mode = render_mode
        # Checked here, not at the first step: a missing extra is a construction error.
        self._window = (
            PictureWindow(ENV_ID, self.metadata["render_fps"]) if render_mode == "human" else None
        )
        self.configuration = (
            None if configuration is None else _load_configuration(configuration, self.plate)
        )
        # The reward needs the metrics at every press; the env keeps no snapshots or images.
        self._episode_settings = dataclasses.replace(
            self.settings, metrics_every=1, curves="metric", snapshots=(), save_images=False
        )
        self.variance_high = _variance_bound(self.settings)
        self._threadpools = ThreadpoolController()
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.observation_space = self._observation_space()
        self._rig: SimRig | None = None
        self._device: DenseTact | None = None
        self._episode: Episode | None = None
        self._episode_seed: int | None = None
        self._score = -math.log(2.0)
        self._deformation = np.zeros((self.sensor.image_px,) * 2, dtype=np.float32)
        self._depth = self._rest_depth()
        self._position = np.zeros(2)

    def _observation_space(self) -> spaces.Dict:
        side = self.deformation_px
        grid = self.workspace.grid(self.settings.candidate_step_mm).shape
        return spaces.Dict(
            {
                "deformation": spaces.Box(0.0, DEFORMATION_LIMIT_MM, (side, side), np.float32),
                "probability": spaces.Box(0.0, 1.0, grid, np.float32),
                "variance": spaces.Box(0.0, self.variance_high, grid, np.float32),
                "presses": spaces.Discrete(self.budget.total + 1),
                "position": spaces.Box(-1.0, 1.0, (2,), np.float64),
            }
        )

    # ------------------------------------------------------------------ state

    @property
    def rig(self) -> SimRig:
        """The rig of the current episode."""
        if self._rig is None:
            raise EnvStateError("the environment has no rig: call reset first")
        return self._rig

    @property
    def episode(self) -> Episode:
        """The method's state of the current episode (presses, classifier, maps)."""
        if self._episode is None:
            raise EnvStateError("the environment has no episode: call reset first")
        return self._episode

    @property
    def episode_seed(self) -> int:
        """The current episode's seed: the rig's noise seed, and the seed an agent's policy gets."""
        if self._episode_seed is None:
            raise EnvStateError("the environment has no episode: call reset first")
        return self._episode_seed

    @property
    def planning_state(self) -> PlanningState | None:
        """What a policy sees before the next press (phase, presses, GP); None at the end."""
        return self.episode.state

    # ------------------------------------------------------------------ Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode on a new (or the given) configuration; see the class docstring.

        Args:
            seed: Seeds the env's generator; also the episode's and the rig's noise seed.
            options: ``{"configuration": BeadConfiguration | path}`` overrides the draw.

        Returns:
            The first observation and an info dict with the episode ``seed``, the
            ``configuration`` (plate file text), ``beads``, the ``next_phase`` and the
            no-data ``metrics``.

        Raises:
            ConfigurationError: A bad seed, an unknown option, or an unreadable plate file.
        """
        if seed is not None:
            seed = check_seed(seed)
        super().reset(seed=seed)
        configuration = _reset_configuration(options, self.plate) or self.configuration
        episode_seed = int(self.np_random.integers(_SEED_RANGE)) if seed is None else int(seed)
        if configuration is None:
            configuration = generate(self.np_random, plate=self.plate, **self.generator)
        with self.blas_limit():
            return self._start(configuration, episode_seed)

    def _start(
        self, configuration: BeadConfiguration, episode_seed: int
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Open the episode of ``configuration`` and ``episode_seed``; the reset's return."""
        rig = self._rig_for(configuration, episode_seed)
        truth = rig.ground_truth(self.workspace.grid(self.settings.metric_step_mm))
        self._episode = Episode(
            self.workspace,
            self.budget,
            self._episode_settings,
            truth,
            region=rig.object_region(),
            footprint=rig.footprint(),
        )
        self._episode_seed = episode_seed
        if self.reward_grid == "candidates":
            self._coarse = rig.ground_truth(self.workspace.grid(self.settings.candidate_step_mm))
        metrics = self._measure()
        self._score = self._scored(metrics)
        self._deformation = np.zeros((self.sensor.image_px,) * 2, dtype=np.float32)
        self._depth = self._rest_depth()
        self._position = np.zeros(2)
        info = {
            "seed": episode_seed,
            "configuration": configuration.to_text(),
            "beads": configuration.count,
            "next_phase": self._next_phase(),
            "metrics": metrics,
        }
        observation = self._observation()
        self._show()
        return observation, info

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Press where ``action`` points, absorb the touch, and score the new map.

        Returns:
            ``(observation, reward, terminated, truncated, info)``; ``terminated`` once the
            press budget is spent, ``truncated`` always False.

        Raises:
            ActionError: The action is not a finite point of [-1, 1]^2 (nothing was pressed).
            EnvStateError: Before `reset`, after the episode ended, or after `close`.
        """
        episode = self.episode
        if episode.state is None:
            raise EnvStateError("the press budget is spent: call reset to start a new episode")
        unit = _check_action(action)
        with self.blas_limit():
            return self._press(episode, unit)

    def _press(
        self, episode: Episode, unit: np.ndarray
    ) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Press at the checked action ``unit``: the episode's own step; the step's return."""
        x, y = (float(v) for v in self.workspace.from_unit((unit + 1.0) / 2.0)[0])
        fast = self.reward_grid == "candidates"
        step = episode.press(self.rig, x, y, measure=not fast)
        metrics = self._measure() if fast else self._with_ap(step.record.metrics)
        assert step.touch is not None and step.perception is not None
        score = self._scored(metrics)
        reward = (score - self._score) - self.travel_cost_per_mm * step.leg_mm
        self._score = score
        self._deformation = deformation(step.touch, eps_mm=0.0)
        self._depth = step.touch.depth
        self._position = unit.copy()
        info = {
            "phase": step.record.phase,
            "next_phase": self._next_phase(),
            "press_mm": (x, y),
            "leg_mm": step.leg_mm,
            "clusters": len(step.perception.clusters),
            "metrics": metrics,
        }
        observation = self._observation()
        self._show()
        return observation, float(reward), episode.state is None, False, info

    def render(self) -> np.ndarray | None:
        """The picture of ``render_mode``: an (H, W, 3) uint8 RGB image, or (H, W) float32 mm.

        ``rgb_array`` shows probability | variance | ground truth (the reward's mask) on the
        metric grid with +y up (viridis, inferno and viridis; variance relative to the current
        fit's prior variance), presses as rings coloured by phase on the first two, titled with
        the press count and phase, a colour bar under each map; ``human`` draws the same
        picture in the window (reset and step already do) and returns None; ``depth_array``
        is the sensor's depth image at its full size, mm behind the plane of the dome's tip:
        the undeformed gel (the sensor's reference) before the first press, then the latest
        press's (its deformation is the observation's ``deformation``).
        """
        if self.render_mode is None:
            return None
        episode = self.episode
        if self.render_mode == "depth_array":
            return self._depth.copy()
        with self.blas_limit():
            picture = maps_picture(episode, self.mask)
        if self._window is not None:
            self._window.show(picture)
            return None
        return picture

    def close(self) -> None:
        """Free the simulator and close the window; a closed environment can be reset again."""
        if self._window is not None:
            self._window.close()
        if self._rig is not None:
            self._rig.close()  # the rig only borrows the sensor: it is closed next
        self._close_device()
        self._rig, self._episode = None, None

    # ------------------------------------------------------------------ helpers

    def blas_limit(self) -> AbstractContextManager[Any]:
        """A context holding BLAS to ``settings.blas_threads`` threads, as `run_episode` does.

        The env's own calls run inside it; an agent that calls into the method (a policy's
        choice) should too, to compute the same floats as `run_episode`.
        """
        limit = self.settings.blas_threads
        if limit is None:
            return nullcontext()
        return self._threadpools.limit(limits=limit, user_api="blas")

    def action_for(self, x: float, y: float) -> np.ndarray:
        """The float64 action that presses at (x, y) mm.

        Points the workspace's own scaling produced (the policies' prior plans) come back
        exactly; others may land a few 1e-14 mm away, since not every float in mm is the image
        of an action.

        Raises:
            WorkspaceError: (x, y) lies outside the workspace.
        """
        self.workspace.check(x, y)
        unit = self.workspace.to_unit(np.array([x, y]))[0]
        return np.clip(2.0 * unit - 1.0, -1.0, 1.0)

    def _rig_for(self, configuration: BeadConfiguration, seed: int) -> SimRig:
        """The rig of (configuration, seed), on the current sensor if the plate is the same.

        The sensor (its scene and relief cache) depends on the plate only, so a new seed on the
        same plate presses the same relief with other noise, as `sim.rig.sim_rig` does.
        """
        rig = self._rig
        if rig is not None and rig.seed == seed and rig.configuration == configuration:
            return rig
        if rig is not None:
            rig.close()  # it leaves the sensor open: the env owns that
        if self._device is None or rig is None or rig.configuration != configuration:
            self._close_device()
            log.debug("building the sensor for %d beads", configuration.count)
            self._device = DenseTact(configuration, self.plate, self.sensor, self.workspace)
        self._rig = SimRig(
            configuration,
            seed=seed,
            sensor=self.sensor,
            plate=self.plate,
            workspace=self.workspace,
            device=self._device,
        )
        return self._rig

    def _show(self) -> None:
        """Redraw the window (``human`` mode), as Gymnasium's envs do at each reset and step."""
        if self._window is not None:
            self.render()

    def _rest_depth(self) -> np.ndarray:
        """What the sensor shows pressing nothing: its reference image (writable copy)."""
        return np.array(reference_image(self.sensor), dtype=np.float32)

    def _close_device(self) -> None:
        if self._device is not None:
            self._device.close()
        self._device = None

    def _scored(self, metrics: Mapping[str, float]) -> float:
        """What the reward is the gain of, from a step's metrics (higher is better)."""
        if self.reward == "cross_entropy":
            return -metrics[f"ce_{self.mask}"]
        ap = metrics[f"ap_{self.mask}"]
        return 0.0 if math.isnan(ap) else ap  # no beads: nothing to rank, nothing to gain

    def _with_ap(self, metrics: dict[str, float] | None) -> dict[str, float]:
        """A step's metric-grid metrics, with its AP if the reward needs it and they lack it.

        Between checkpoints `Episode.measure` leaves the ranking metrics out (the costly sort).
        """
        assert metrics is not None  # the episode was given the rig's ground truth
        key = f"ap_{self.mask}"
        if self.reward != "average_precision" or key in metrics:
            return metrics
        truth = self.episode.truth
        assert truth is not None
        return metrics | {key: average_precision(self.episode.maps()[0], truth.mask(self.mask))}

    def _measure(self) -> dict[str, float]:
        """The metrics of the current maps: all of them, or the fast reward's (candidate grid)."""
        episode = self.episode
        if self._coarse is None:
            metrics = episode.measure(last=True)
            assert metrics is not None  # the episode was given the rig's ground truth
            return metrics
        mean, var = self._candidate_latent()
        probability, mask = probit_average(mean, var), self._coarse.mask(self.mask)
        metrics = {f"ce_{self.mask}": cross_entropy(probability, mask)}
        if self.reward == "average_precision":
            metrics[f"ap_{self.mask}"] = average_precision(probability, mask)
        return metrics | {"travel_mm": episode.travel_mm, "rig_time_s": episode.rig_time_s}

    def _candidate_latent(self) -> tuple[np.ndarray, np.ndarray]:
        """Latent maps on the candidate grid (cached in the planning state for the policy)."""
        if self.episode.state is not None:
            return self.episode.state.latent_on_candidates()
        return self.episode.gp.latent_grid(self.episode.candidates.grid)

    def _next_phase(self) -> str | None:
        state = self.episode.state
        return None if state is None else state.phase.value

    def _observation(self) -> dict[str, Any]:
        mean, var = self._candidate_latent()
        side = self.deformation_px
        image = cv2.resize(self._deformation, (side, side), interpolation=cv2.INTER_AREA)
        return {
            "deformation": np.clip(image, 0.0, DEFORMATION_LIMIT_MM).astype(np.float32),
            "probability": probit_average(mean, var).astype(np.float32),
            "variance": np.clip(var, 0.0, self.variance_high).astype(np.float32),
            "presses": np.int64(len(self.episode.presses)),
            "position": self._position.copy(),
        }


def register_env() -> None:
    """Register ``palpate/EmbeddedBeads-v0`` with Gymnasium (once; later calls do nothing).

    Importing this module calls it, so ``import palpate.sim.env`` (or
    ``gymnasium.register_envs(palpate.sim.env)``) makes the id known.

    ``gymnasium.make(ENV_ID, budget=..., sensor=..., ...)`` passes the keyword arguments of
    `EmbeddedBeadsEnv`.
    """
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        ENV_ID,
        entry_point="palpate.sim.env:EmbeddedBeadsEnv",
        kwargs={"budget": None, "sensor": None},
    )


# ---------------------------------------------------------------------- validation


def _params(value: _Params | Mapping[str, Any] | None, default: _Params, name: str) -> _Params:
    """``value`` as a ``default``'s class: None gives ``default``, a mapping its fields replaced."""
    cls = type(default)
    if value is None:
        return default
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        known = {spec.name for spec in fields(cls) if spec.init}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ConfigurationError(
                f"unknown {name} field(s) {unknown}; {cls.__name__} has {sorted(known)}", key=name
            )
        return dataclasses.replace(default, **value)
    raise ConfigurationError(
        f"{name} must be a {cls.__name__} or a mapping of its fields, got {type(value).__name__}",
        key=name,
    )


def _generator_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    options = dict(options or {})
    unknown = sorted(set(options) - set(_GENERATOR_OPTIONS))
    if unknown:
        raise ConfigurationError(
            f"unknown generator option(s) {unknown}; expected some of {list(_GENERATOR_OPTIONS)}",
            key="generator",
        )
    return options


def _check_mask(mask: str) -> str:
    if mask not in GroundTruth.MASKS:
        raise ConfigurationError(
            f"mask must be one of {GroundTruth.MASKS}, got {mask!r}", key="mask"
        )
    return mask


def _check_travel_cost(cost: float) -> float:
    ok = isinstance(cost, int | float) and not isinstance(cost, bool)
    if not (ok and math.isfinite(cost) and cost >= 0):
        raise ConfigurationError(
            f"travel_cost_per_mm must be a non-negative number, got {cost!r}",
            key="travel_cost_per_mm",
        )
    return float(cost)


def _check_deformation_px(side: int, sensor: SensorParams) -> int:
    if isinstance(side, bool) or not isinstance(side, int) or not 1 <= side <= sensor.image_px:
        raise ConfigurationError(
            f"deformation_px must be an integer from 1 to the sensor's {sensor.image_px} px, "
            f"got {side!r}",
            key="deformation_px",
        )
    return side


def _variance_bound(settings: EpisodeSettings) -> float:
    """Largest latent variance: the prior's, the amplitude squared at its largest."""
    return float(max(settings.gp.theta[1], settings.gp.bounds[1][1]) ** 2)


def _load_configuration(value: Any, plate: PlateGeometry) -> BeadConfiguration:
    if isinstance(value, BeadConfiguration):
        return value
    if isinstance(value, str | PathLike):
        try:
            return BeadConfiguration.read(value, plate)
        except OSError as error:
            raise ConfigurationError(
                f"cannot read the plate file ({error.strerror or error})", path=value
            ) from error
    raise ConfigurationError(
        f"configuration must be a BeadConfiguration or a plate file path, got "
        f"{type(value).__name__}",
        key="configuration",
    )


def _reset_configuration(
    options: Mapping[str, Any] | None, plate: PlateGeometry
) -> BeadConfiguration | None:
    if not options:
        return None
    unknown = sorted(set(options) - set(_RESET_OPTIONS))
    if unknown:
        raise ConfigurationError(
            f"unknown reset option(s) {unknown}; expected some of {list(_RESET_OPTIONS)}",
            key="options",
        )
    value = options.get("configuration")
    return None if value is None else _load_configuration(value, plate)


def _check_action(action: Any) -> np.ndarray:
    """The action as a float64 ``(2,)`` array in [-1, 1]^2, or `ActionError`."""
    raw = np.asarray(action)
    if raw.dtype.kind not in "iuf":
        raise ActionError(f"action {action!r} must be two real numbers, got dtype {raw.dtype}")
    if raw.shape != (2,):
        raise ActionError(f"action {action!r} must have shape (2,), got {raw.shape}")
    unit = raw.astype(np.float64)
    if not np.all(np.isfinite(unit)):
        raise ActionError(f"action {unit.tolist()} has a NaN or infinite component")
    if np.any(np.abs(unit) > 1.0):
        raise ActionError(f"action {unit.tolist()} lies outside the action box [-1, 1]^2")
    return unit


register_env()
