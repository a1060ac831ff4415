"""A policy learned in the env: PPO (stable-baselines3) on generated plates, judged as a policy.

``train`` learns in a vector of env processes at the env's defaults (fast reward, staged refit,
computed relief) on plates the env generates, with a Gaussian action (``--design gaussian``) or
a choice among the pooled map's cells scored by a convolution (``--design cells``,
`learn_cells`; ``cells-ap`` the same on the rise of AP instead of the cross-entropy drop;
``cells-cover`` that, also shown what the presses left unlooked-at, on `sim.families`' plates);
``evaluate`` runs the learned policies, ``random`` and the leaderboard's best
(``search-footprint``) through `PolicyAgent` on the bundled and the third held-out plates (the
same plates, seeds and metrics for all); ``report`` writes the tables, the paired tests of AP
and BENCHMARKS.md's block, with seeds past 0-2 (``--first-seed``) apart as a replication. Needs
the ``learn`` extra.

    python benchmarks/learn.py train [--design gaussian|cells|cells-ap|cells-cover]
    python benchmarks/learn.py evaluate [--policies ppo,ppo-cells-ap,random,...] [--model D=P]
    python benchmarks/learn.py report
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import resource
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import gymnasium
import numpy as np
from common import ROOT, commit, machine, write_generated
from gymnasium import spaces

from palpate.explore.method.catalog import PolicySpec
from palpate.explore.method.footprint import Footprint
from palpate.explore.method.gp import probit_average
from palpate.explore.method.policies import PlanningState, Policy
from palpate.explore.method.settings import Budget
from palpate.explore.method.soft_coverage import miss_probability
from palpate.explore.rig import Workspace
from palpate.sim.agent import PolicyAgent
from palpate.sim.env import EmbeddedBeadsEnv
from palpate.sim.families import FAMILIES, generate_family, third_heldout_set
from palpate.sim.plate import BeadConfiguration, bundled_configurations

RESULTS = ROOT / "benchmarks" / "results"
EVALUATION = RESULTS / "learn.json"
WORK = ROOT / "runs" / "learn"


@dataclass(frozen=True)
class Design:
    """One design's training: its action, its reward, its rate, and where it writes.

    Attributes:
        training: The training record (JSON).
        model: The policy file kept in git.
        work: Checkpoints and progress.
        policy: The name of its sampled policy; the other one presses the mean (Gaussian,
            ``-mean``) or the best cell (``-mode``).
        cells: The press is a choice among the pooled cells (`CellActions`, `learn_cells`).
        reward: The env's ``reward`` (`EmbeddedBeadsEnv`).
        learning_rate: PPO's.
        coverage: The network also sees ``unseen``, what the presses left unlooked-at
            (`unseen_map`).
        plates: ``"generate"`` (`sim.plate.generate`'s clustered plates, the env's own) or
            ``"families"`` (`TuningPlates`).
    """

    training: Path
    model: Path
    work: Path
    policy: str
    cells: bool = False
    reward: str = "cross_entropy"
    learning_rate: float = 3e-4
    coverage: bool = False
    plates: str = "generate"

    @property
    def policies(self) -> tuple[str, str]:
        """Its policies' names: sampled, then deterministic."""
        return self.policy, self.policy + ("-mode" if self.cells else "-mean")


def _cells(name: str, reward: str, coverage: bool = False, plates: str = "generate") -> Design:
    # 1e-3: at SB3's 3e-4 the softmax over 1,159 cells moved by an approximate KL of 2.5e-4 an
    # update (PPO's clip is tuned for about 0.01) and stayed uniform for 15 updates.
    stem = name.replace("-", "_")
    return Design(
        RESULTS / f"learn_{stem}_training.json",
        RESULTS / f"ppo_{stem}_policy.pt",
        WORK / name,
        f"ppo-{name}",
        cells=True,
        reward=reward,
        learning_rate=1e-3,
        coverage=coverage,
        plates=plates,
    )


DESIGNS = {
    "gaussian": Design(RESULTS / "learn_training.json", RESULTS / "ppo_policy.pt", WORK, "ppo"),
    "cells": _cells("cells", "cross_entropy"),
    # The leaderboard's own metric as the reward: the cross-entropy drop taught the cells to
    # clear empty ground at the rim (BENCHMARKS.md, section 3).
    "cells-ap": _cells("cells-ap", "average_precision"),
    # cells-ap did not beat random on the held-out plates, half of them lone beads that a map at
    # the classifier's length scale does not show as searched: the footprint's view of what was
    # looked at, and the families' plates (the tuning sets' make-up) to learn it on.
    "cells-cover": _cells("cells-cover", "average_precision", coverage=True, plates="families"),
}
TRAINING, MODEL = DESIGNS["gaussian"].training, DESIGNS["gaussian"].model
# The paper's prior and exploration and 16 mapping presses: checkpoints +8, +16 and +32 past the
# 8 prior presses. Short episodes: more plates per 200,000 steps, and cheaper steps (fewer points).
BUDGET = Budget(prior=8, exploration=16, mapping=16)
MARKS = (8, 16, 32)
METRICS = ("ap_clusters", "iou_clusters", "recall_groups", "ce_clusters")
BASELINES = ("random", "search-footprint")
# The maps at half the candidate grid's resolution (37 x 121 -> 19 x 61, area averages): a quarter
# of the network's first layer, so that PPO's updates cost less than the env's steps here.
POOLED = (61, 19)
MODEL_LIMIT_MB = 5.0
# The tables' seeds are 0-2; episodes of later seeds (`evaluate --first-seed 3`) are a
# replication, drawn after the tables were seen, and reported apart from them.
JUDGED_SEEDS = 3


# ---------------------------------------------------------------------- what the network sees


def features(
    probability: np.ndarray,
    variance: np.ndarray,
    presses: int,
    position: np.ndarray,
    variance_high: float,
    unseen: np.ndarray | None = None,
) -> dict[str, Any]:
    """The network's input from the env's observation parts: pooled maps, variance in [0, 1].

    ``unseen`` (`unseen_map`, already on the pooled cells) is added as it is when given.
    """
    pooled = cv2.resize(np.asarray(probability, np.float32), POOLED, interpolation=cv2.INTER_AREA)
    spread = cv2.resize(np.asarray(variance, np.float32), POOLED, interpolation=cv2.INTER_AREA)
    shown = {
        "probability": np.clip(pooled, 0.0, 1.0).astype(np.float32),
        "variance": np.clip(spread / variance_high, 0.0, 1.0).astype(np.float32),
        "presses": np.int64(presses),
        "position": np.asarray(position, np.float64),
    }
    if unseen is not None:
        shown["unseen"] = np.asarray(unseen, np.float32)
    return shown


def feature_space(budget: Budget, coverage: bool = False) -> spaces.Dict:
    """The observation space of `features` (with ``unseen`` for a coverage design)."""
    shape = (POOLED[1], POOLED[0])
    maps = ("probability", "variance", "unseen") if coverage else ("probability", "variance")
    return spaces.Dict(
        {
            **{name: spaces.Box(0.0, 1.0, shape, np.float32) for name in maps},
            "presses": spaces.Discrete(budget.total + 1),
            "position": spaces.Box(-1.0, 1.0, (2,), np.float64),
        }
    )


def unseen_map(
    presses_mm: np.ndarray, footprint: Footprint | None, centres: np.ndarray
) -> np.ndarray:
    """``(rows, cols)`` per pooled cell, P(every press so far would miss a bead at its centre).

    The footprint's view of what was looked at (`soft_coverage.miss_probability`), felt or not:
    1 where no press reached, near 0 under a press. The probability map says what was felt.

    Raises:
        ValueError: The rig reports no footprint.
    """
    if footprint is None:
        raise ValueError("a coverage design needs the sensor's measured footprint")
    miss = miss_probability(footprint, presses_mm, centres)
    return miss.reshape(POOLED[1], POOLED[0]).astype(np.float32)


class Features(gymnasium.ObservationWrapper[dict[str, Any], np.ndarray, dict[str, Any]]):
    """The env's observation as `features` (training); `LearnedPolicy` builds the same."""

    def __init__(
        self, env: gymnasium.Env[dict[str, Any], np.ndarray], coverage: bool = False
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        assert isinstance(base, EmbeddedBeadsEnv)
        self.base = base
        self.variance_high = base.variance_high
        self.coverage = coverage
        self.centres = cell_centres(base.workspace, base.settings.candidate_step_mm)
        self.observation_space = feature_space(base.budget, coverage)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """The env's observation, pooled (and what its presses left unlooked-at)."""
        unseen = None
        if self.coverage:
            episode = self.base.episode
            unseen = unseen_map(np.array(episode.presses), episode.footprint, self.centres)
        return features(
            observation["probability"],
            observation["variance"],
            int(observation["presses"]),
            observation["position"],
            self.variance_high,
            unseen,
        )


def state_features(
    state: PlanningState, variance_high: float, coverage: bool = False
) -> dict[str, Any]:
    """`features` of the observation the env shows before the press ``state`` plans."""
    mean, var = state.latent_on_candidates()
    presses = np.asarray(state.presses, dtype=float).reshape(-1, 2)
    if len(presses):
        position = np.clip(2.0 * state.workspace.to_unit(presses[-1:])[0] - 1.0, -1.0, 1.0)
    else:
        position = np.zeros(2)
    unseen = None
    if coverage:
        centres = cell_centres(state.workspace, state.candidates.step_mm)
        unseen = unseen_map(presses, state.footprint, centres)
    return features(
        probit_average(mean, var).astype(np.float32),
        np.clip(var, 0.0, variance_high).astype(np.float32),
        len(presses),
        position,
        variance_high,
        unseen,
    )


class _Sampled:
    """What both learned policies share: the episode's generator, and their description."""

    name: str
    sample: bool
    _rng: np.random.Generator | None

    def reset(self, workspace: Workspace, n_prior: int, rng: np.random.Generator) -> None:
        """Start an episode; ``rng`` draws the sampled actions."""
        self._rng = rng

    def _generator(self) -> np.random.Generator:
        if self._rng is None:
            raise RuntimeError(f"{type(self).__name__}.choose called before reset")
        return self._rng

    def describe(self) -> dict[str, Any]:
        """A JSON-able description of the policy."""
        return {"name": self.name, "class": type(self).__name__, "sample": self.sample}


@dataclass
class LearnedPolicy(_Sampled):
    """A trained network as an `explore` policy: its Gaussian action, sampled or at its mean.

    PPO learns a Gaussian policy, so ``ppo`` samples it as it was trained (from the episode's
    policy generator, so an episode is reproducible from its seed) and ``ppo-mean`` presses at
    the mean; either action is clipped to the box, as in training.

    Attributes:
        predict: ``features -> (mean, standard deviation)`` of the action, ``(2,)`` each.
        variance_high: The env's variance bound (the observation's scale).
        sample: Sample the action (else its mean).
        name: Policy name in results.
    """

    predict: Callable[[dict[str, Any]], tuple[np.ndarray, np.ndarray]]
    variance_high: float
    sample: bool = True
    name: str = "ppo"
    _rng: np.random.Generator | None = field(default=None, init=False, repr=False)

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """Return the next press (x, y) mm."""
        mean, std = self.predict(state_features(state, self.variance_high))
        action = np.asarray(mean, dtype=np.float64).reshape(2)
        if self.sample:
            noise = self._generator().normal(size=2)
            action = action + np.asarray(std, dtype=np.float64).reshape(2) * noise
        unit = (np.clip(action, -1.0, 1.0) + 1.0) / 2.0
        x, y = state.workspace.from_unit(unit.reshape(1, 2))[0]
        return float(x), float(y)


def load_policy(path: Path, sample: bool = True) -> LearnedPolicy:
    """The `LearnedPolicy` of a policy file `train` saved (needs torch and stable-baselines3)."""
    import torch
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    torch.set_num_threads(1)
    network = MultiInputActorCriticPolicy.load(str(path), device="cpu")
    network.set_training_mode(False)

    def predict(observation: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        tensor, _ = network.obs_to_tensor(observation)
        with torch.no_grad():
            normal = network.get_distribution(tensor).distribution
            return normal.mean.numpy()[0], normal.stddev.numpy()[0]

    name = "ppo" if sample else "ppo-mean"
    return LearnedPolicy(predict, EmbeddedBeadsEnv(budget=BUDGET).variance_high, sample, name)


# A constant of the workspace (frozen) and the grid step, read at every choice: kept, read-only.
@functools.lru_cache(maxsize=8)
def cell_centres(workspace: Workspace, step_mm: float) -> np.ndarray:
    """``(cells, 2)`` mm: each pooled cell's centre, the mean of the candidates it pools.

    `features` pools the candidate grid by area (``INTER_AREA``), which is linear in what it
    pools, so pooling the candidates' own coordinates gives each cell's centre exactly.
    """
    grid = workspace.grid(step_mm)
    gx, gy = np.meshgrid(grid.xs, grid.ys)
    centres = np.column_stack(
        [cv2.resize(g, POOLED, interpolation=cv2.INTER_AREA).ravel() for g in (gx, gy)]
    )
    centres.flags.writeable = False
    return centres


class CellActions(gymnasium.ActionWrapper[dict[str, Any], np.int64, np.ndarray]):
    """The env's press as a choice among the pooled cells (``--design cells``), row-major."""

    def __init__(self, env: gymnasium.Env[dict[str, Any], np.ndarray]) -> None:
        super().__init__(env)
        base = env.unwrapped
        assert isinstance(base, EmbeddedBeadsEnv)
        self.workspace = base.workspace
        self.centres = cell_centres(base.workspace, base.settings.candidate_step_mm)
        self.action_space = spaces.Discrete(self.centres.shape[0])

    def action(self, action: np.int64) -> np.ndarray:
        """The env's action (in [-1, 1]) that presses at the cell's centre."""
        unit = self.workspace.to_unit(self.centres[int(action)])[0]
        return np.clip(2.0 * unit - 1.0, -1.0, 1.0)


@dataclass
class LearnedCells(_Sampled):
    """A trained cell scorer as an `explore` policy: a cell drawn from its softmax, or its best.

    ``ppo-cells`` draws the cell as it was trained (from the episode's policy generator);
    ``ppo-cells-mode`` takes the highest score. The press goes to the cell's centre, as
    `CellActions` sends it in training.

    Attributes:
        scores: ``features -> (cells,)`` the network's logits.
        variance_high: The env's variance bound (the observation's scale).
        sample: Draw the cell (else the best one).
        name: Policy name in results.
        coverage: Show the network ``unseen`` too (a coverage design).
    """

    scores: Callable[[dict[str, Any]], np.ndarray]
    variance_high: float
    sample: bool = True
    name: str = "ppo-cells"
    coverage: bool = False
    _rng: np.random.Generator | None = field(default=None, init=False, repr=False)

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """Return the next press (x, y) mm."""
        shown = state_features(state, self.variance_high, self.coverage)
        logits = np.asarray(self.scores(shown), np.float64)
        if self.sample:
            weights = np.exp(logits - logits.max())
            cell = int(self._generator().choice(logits.size, p=weights / weights.sum()))
        else:
            cell = int(np.argmax(logits))
        x, y = cell_centres(state.workspace, state.candidates.step_mm)[cell]
        return float(x), float(y)


# ---------------------------------------------------------------------- training


# The tuning sets' make-up (`sim.families.lone_heavy_set(seed, 1, 4)`): four single and four
# sparse plates to one of each other family. No empty plate: AP, the reward, is undefined there.
TUNING_WEIGHTS = {
    family: 4.0 if family in ("single", "sparse") else 1.0
    for family in FAMILIES
    if family != "empty"
}
# The plates' stream is (seed, this tag): apart from the env's own stream of the same seed.
_PLATE_STREAM = 19


class TuningPlates(gymnasium.Wrapper[dict[str, Any], np.ndarray, dict[str, Any], np.ndarray]):
    """Each reset presses a plate of `sim.families`, a family drawn by `TUNING_WEIGHTS`.

    The plates come from their own stream, seeded by the reset's seed (else ``seed``), not from
    the held-out sets' (set seed, family, index). A family with few plates repeats them: a
    single bead sits in one of 340 holes, so training sees the held-out sets' single plates too
    (under other rig noise).
    """

    def __init__(self, env: gymnasium.Env[dict[str, Any], np.ndarray], seed: int) -> None:
        super().__init__(env)
        self._rng = np.random.default_rng([seed, _PLATE_STREAM])
        self._families = list(TUNING_WEIGHTS)
        weights = np.array(list(TUNING_WEIGHTS.values()))
        self._weights = weights / weights.sum()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """The env's reset on the next drawn plate."""
        if seed is not None:
            self._rng = np.random.default_rng([seed, _PLATE_STREAM])
        family = self._families[int(self._rng.choice(len(self._families), p=self._weights))]
        configuration = generate_family(family, self._rng)
        return self.env.reset(
            seed=seed, options={**(options or {}), "configuration": configuration}
        )


def make_env(seed: int, design: str = "gaussian") -> Callable[[], gymnasium.Env[Any, Any]]:
    """A training env at the defaults with the design's reward; plates from ``seed``'s stream."""
    chosen = DESIGNS[design]

    def build() -> gymnasium.Env[Any, Any]:
        base: gymnasium.Env[Any, Any] = EmbeddedBeadsEnv(budget=BUDGET, reward=chosen.reward)
        if chosen.plates == "families":
            base = TuningPlates(base, seed)
        env: gymnasium.Env[Any, Any] = Features(base, chosen.coverage)
        if chosen.cells:
            env = CellActions(env)
        env.reset(seed=seed)
        return env

    return build


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a live process, s (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _keep_model(path: Path, keep: bool = True, model: Path = MODEL) -> float:
    """Copy a trained policy to ``model`` (the one in git) if it is small enough; size in MB."""
    size_mb = path.stat().st_size / 2**20
    if keep and size_mb < MODEL_LIMIT_MB:
        model.write_bytes(path.read_bytes())
    return size_mb


def train(args: argparse.Namespace) -> None:
    """PPO in a vector of env processes; checkpoints in runs/learn, the policy and a log."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor, VecNormalize

    torch.set_num_threads(1)

    class Updates(PPO):
        """PPO whose gradient steps take ``--update-threads``: the envs wait while it updates."""

        def train(self) -> None:
            torch.set_num_threads(args.update_threads)
            try:
                super().train()
            finally:
                torch.set_num_threads(1)

    design = DESIGNS[args.design]
    design.work.mkdir(parents=True, exist_ok=True)
    # spawn: the workers are this process's children, so their CPU time is counted at the end.
    venv = SubprocVecEnv(
        [make_env(args.seed + 1000 * i, args.design) for i in range(args.envs)],
        start_method="spawn",
    )
    workers = [p.pid for p in venv.processes if p.pid is not None]
    # The rewards are drops of cross-entropy (a few 0.01 nats a press) or rises of AP (a few
    # 0.01): scaled for the critic.
    env = VecNormalize(VecMonitor(venv), norm_obs=False, norm_reward=True, gamma=0.99)
    if design.cells:
        from learn_cells import CellPolicy

        policy: Any = CellPolicy
        policy_kwargs: dict[str, Any] = {}
    else:
        policy = "MultiInputPolicy"
        # Actions are clipped to the box: a start at sigma = 0.6 presses the rims less often.
        policy_kwargs = {"net_arch": {"pi": [64, 64], "vf": [64, 64]}, "log_std_init": -0.5}
    model = Updates(
        policy,
        env,
        n_steps=args.n_steps,
        batch_size=256,
        n_epochs=5,
        learning_rate=design.learning_rate,
        gamma=0.99,
        gae_lambda=0.95,
        policy_kwargs=policy_kwargs,
        seed=args.seed,
        device="cpu",
        verbose=1,
    )
    progress: list[dict[str, Any]] = []
    start_wall, start_cpu = time.perf_counter(), time.process_time()

    class Progress(BaseCallback):
        """Logs time, CPU and returns after every rollout; saves a checkpoint every so often."""

        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []
            self.saved_at = 0

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.returns.append(float(info["episode"]["r"]))
            return True

        def _on_rollout_end(self) -> None:
            steps = self.num_timesteps
            row = {
                "steps": steps,
                "wall_s": time.perf_counter() - start_wall,
                "cpu_s_learner": time.process_time() - start_cpu,
                "cpu_s_envs": sum(_cpu_s(pid) for pid in workers),
                "load_average": os.getloadavg(),
                "episodes": len(self.returns),
                "return_mean_last_20": float(np.mean(self.returns[-20:]))
                if self.returns
                else math.nan,
            }
            progress.append(row)
            (design.work / "progress.json").write_text(json.dumps(progress, indent=1) + "\n")
            if steps - self.saved_at >= args.checkpoint_every:
                model.policy.save(str(design.work / f"policy_{steps}.pt"))
                self.saved_at = steps

    callback = Progress()
    model.learn(total_timesteps=args.steps, callback=callback)
    wall, learner_cpu = time.perf_counter() - start_wall, time.process_time() - start_cpu
    env_cpu = sum(_cpu_s(pid) for pid in workers)
    path = design.work / "policy_final.pt"
    model.policy.save(str(path))
    env.close()
    size_mb = _keep_model(path, keep=not args.smoke, model=design.model)
    report = {
        "commit": commit(),
        "machine": machine(),
        "steps": model.num_timesteps,
        "envs": args.envs,
        "n_steps": args.n_steps,
        "seed": args.seed,
        "design": args.design,
        "reward": design.reward,
        "learning_rate": design.learning_rate,
        "coverage": design.coverage,
        "plates": design.plates,
        "update_threads": args.update_threads,
        "budget": [BUDGET.prior, BUDGET.exploration, BUDGET.mapping],
        "wall_s": wall,
        "cpu_s_learner": learner_cpu,
        "cpu_s_envs": env_cpu,
        "cpu_s_children_rusage": resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
        + resource.getrusage(resource.RUSAGE_CHILDREN).ru_stime,
        "steps_per_s": model.num_timesteps / wall,
        "load_average_end": os.getloadavg(),
        "episodes": len(callback.returns),
        "returns": callback.returns,
        "progress": progress,
        "model_mb": size_mb,
        "model_in_git": size_mb < MODEL_LIMIT_MB,
        "torch": torch.__version__,
    }
    out = design.work / "training_smoke.json" if args.smoke else design.training
    out.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    print(
        f"{model.num_timesteps} steps in {wall:.0f} s ({model.num_timesteps / wall:.1f} steps/s); "
        f"CPU learner {learner_cpu:.0f} s, envs {env_cpu:.0f} s; model {size_mb:.2f} MB; "
        f"load {os.getloadavg()}; wrote {out}"
    )


# ---------------------------------------------------------------------- evaluation


def plates(sets: Sequence[str]) -> dict[str, dict[str, BeadConfiguration]]:
    """The plates by set: ``bundled`` (c01-c10) and ``heldout`` (the third held-out set)."""
    chosen: dict[str, dict[str, BeadConfiguration]] = {}
    if "bundled" in sets:
        chosen["bundled"] = {p.stem: BeadConfiguration.read(p) for p in bundled_configurations()}
    if "heldout" in sets:
        chosen["heldout"] = third_heldout_set(per_family=1, lone_per_family=4)
    return chosen


def learned_design(name: str) -> str | None:
    """The design whose policy ``name`` is, or None (a policy of the catalog)."""
    return next((key for key, design in DESIGNS.items() if name in design.policies), None)


def policy_named(name: str, model: Path | None = None) -> tuple[Policy, EmbeddedBeadsEnv]:
    """The policy ``name`` and an env at the defaults with the settings it runs with.

    ``model`` is a learned policy's file (None: its design's file in results/).
    """
    key = learned_design(name)
    if key is not None:
        design = DESIGNS[key]
        path = str(model or design.model)
        sample = name == design.policy
        env = EmbeddedBeadsEnv(budget=BUDGET)
        if not design.cells:
            return load_policy(Path(path), sample=sample), env
        from learn_cells import load_scores

        cells = LearnedCells(load_scores(path), env.variance_high, sample, name, design.coverage)
        return cells, env
    spec = PolicySpec(name)
    env = EmbeddedBeadsEnv(budget=BUDGET)
    return spec.build(), EmbeddedBeadsEnv(budget=BUDGET, settings=spec.settings(env.settings))


def episode(
    env: EmbeddedBeadsEnv, policy: Policy, configuration: BeadConfiguration, seed: int
) -> dict[str, Any]:
    """One episode through `PolicyAgent`; the full metrics at each checkpoint, and the presses."""
    env.reset(seed=seed, options={"configuration": configuration})
    agent = PolicyAgent(policy)
    agent.begin(env)
    marks = {BUDGET.prior + k: k for k in MARKS}
    metrics: dict[str, dict[str, float]] = {}
    start, done = time.perf_counter(), False
    while not done:
        _, _, done, _, _ = env.step(agent.act(env))
        k = marks.get(len(env.episode.presses))
        if k is not None:
            with env.blas_limit():
                measured = env.episode.measure(last=True)
            assert measured is not None
            metrics[str(k)] = {name: float(measured[name]) for name in METRICS}
    return {
        "metrics": metrics,
        "presses": np.asarray(env.episode.presses, dtype=float).reshape(-1, 2).tolist(),
        "wall_s": time.perf_counter() - start,
    }


def _merge(name: str, episodes: dict[str, Any], extra: dict[str, Any]) -> None:
    """Write ``name``'s episodes into learn.json, keeping the other policies' as they are now.

    The file is read again just before each write, so evaluations of different policies may
    run in parallel processes.
    """
    report = json.loads(EVALUATION.read_text()) if EVALUATION.is_file() else {}
    report.setdefault("episodes", {})[name] = episodes
    report.setdefault("runs", {})[name] = extra
    EVALUATION.write_text(json.dumps(report) + "\n", encoding="utf-8")


def evaluate(args: argparse.Namespace) -> None:
    """Run the policies on the plates and seeds; merge the episodes into learn.json."""
    done = json.loads(EVALUATION.read_text()) if EVALUATION.is_file() else {}
    chosen = plates(args.sets.split(","))
    names = args.policies.split(",")
    if args.store_as and len(names) != 1:
        raise SystemExit("--store-as names one policy's results: give one policy")
    if any("=" not in item for item in args.model):
        raise SystemExit(f"--model takes DESIGN=PATH, got {args.model}")
    chosen_files = dict(item.split("=", 1) for item in args.model)
    unknown = sorted(set(chosen_files) - set(DESIGNS))
    if unknown:
        raise SystemExit(f"--model names designs {sorted(DESIGNS)}, got {unknown}")
    files = {key: Path(chosen_files.get(key, design.model)) for key, design in DESIGNS.items()}
    if "gaussian" not in chosen_files and not files["gaussian"].is_file():
        files["gaussian"] = WORK / "policy_final.pt"
    for name in names:
        design = learned_design(name)
        policy, env = policy_named(name, None if design is None else files[design])
        stored = args.store_as or name
        episodes = dict(done.get("episodes", {}).get(stored, {}))
        start, cpu = time.perf_counter(), time.process_time()
        for set_name, set_plates in chosen.items():
            for plate_name, configuration in set_plates.items():
                for seed in range(args.first_seed, args.first_seed + args.seeds):
                    key = f"{set_name}/{plate_name}/{seed}"
                    if key not in episodes:
                        episodes[key] = episode(env, policy, configuration, seed)
            extra = {
                "commit": commit(),
                "machine": machine(),
                "model": None if design is None else str(files[design]),
                "wall_s": time.perf_counter() - start,
                "cpu_s": time.process_time() - cpu,
                "load_average_end": os.getloadavg(),
            }
            _merge(stored, episodes, extra)
        env.close()
        print(f"{stored}: {len(episodes)} episodes, {time.perf_counter() - start:.0f} s")


def stopped(args: argparse.Namespace) -> None:
    """A training stopped at a checkpoint: its progress as learn_training.json, its policy kept.

    The policy file goes to benchmarks/results/ when it is under 5 MB.
    """
    progress = json.loads((WORK / "progress.json").read_text())
    path = WORK / f"policy_{args.checkpoint}.pt"
    row = next(r for r in progress if r["steps"] == args.checkpoint)
    size_mb = _keep_model(path)
    report = {
        "commit": commit(),
        "machine": machine(),
        "stopped_at_checkpoint": args.checkpoint,
        "steps_target": args.target,
        "steps": row["steps"],
        "envs": args.envs,
        "budget": [BUDGET.prior, BUDGET.exploration, BUDGET.mapping],
        "wall_s": row["wall_s"],
        "cpu_s_learner": row["cpu_s_learner"],
        "cpu_s_envs": row["cpu_s_envs"],
        "steps_per_s": row["steps"] / row["wall_s"],
        "env_cpu_ms_per_step": 1000.0 * row["cpu_s_envs"] / row["steps"],
        "learner_cpu_ms_per_step": 1000.0 * row["cpu_s_learner"] / row["steps"],
        "progress": progress,
        "model_mb": size_mb,
        "model_in_git": size_mb < MODEL_LIMIT_MB,
    }
    TRAINING.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {TRAINING}; policy {size_mb:.2f} MB")


# ---------------------------------------------------------------------- report


def seed_of(key: str) -> int:
    """The seed of episode ``key`` (set/plate/seed)."""
    return int(key.rsplit("/", 1)[1])


def judged(key: str, set_name: str, replication: bool = False) -> bool:
    """Whether episode ``key`` (set/plate/seed) is of the set: in the tables, or the replication."""
    return key.startswith(f"{set_name}/") and (seed_of(key) >= JUDGED_SEEDS) == replication


# The head of a table of `paired` tests, one column a mark.
PAIRED_HEAD = [
    "| paired (AP) | " + " | ".join(f"+{k}: won, mean difference, p" for k in MARKS) + " |",
    "|---|" + "---|" * len(MARKS),
]


def paired(
    report: dict[str, Any],
    first: str,
    second: str,
    set_name: str,
    k: int,
    replication: bool = False,
) -> str:
    """``won/pairs (share), p`` of ``first`` against ``second`` on AP at +k (Wilcoxon)."""
    from scipy import stats

    a_eps, b_eps = report["episodes"].get(first, {}), report["episodes"].get(second, {})
    keys = sorted(key for key in a_eps if key in b_eps and judged(key, set_name, replication))
    a = np.array([a_eps[key]["metrics"][str(k)]["ap_clusters"] for key in keys])
    b = np.array([b_eps[key]["metrics"][str(k)]["ap_clusters"] for key in keys])
    both = np.isfinite(a) & np.isfinite(b)  # AP is undefined on a plate without beads
    a, b, keys = a[both], b[both], [key for key, ok in zip(keys, both, strict=True) if ok]
    if not keys:
        return "-"
    won = int(np.sum(a > b))
    p = math.nan if np.all(a == b) else float(stats.wilcoxon(a, b, zero_method="wilcox").pvalue)
    return f"{won}/{len(keys)} ({won / len(keys):.0%}), mean {np.mean(a - b):+.3f}, p={p:.2g}"


def press_pattern(presses: np.ndarray, workspace: Workspace, upto: int) -> dict[str, float]:
    """Where the first ``upto`` presses went: spacing, the rim's share, the spread over the plate.

    ``nearest_mm``: median distance from each press to the nearest earlier one; ``rim``: share
    within 5 mm of the workspace's edge; ``cells``: share of the 20 x 6 cells of 15 mm that got
    a press.
    """
    xy = presses[:upto]
    gaps = [float(np.min(np.hypot(*(xy[:i] - xy[i]).T))) for i in range(1, len(xy))]
    margin = 5.0
    rim = (
        (xy[:, 0] < workspace.x_min + margin)
        | (xy[:, 0] > workspace.x_max - margin)
        | (xy[:, 1] < workspace.y_min + margin)
        | (xy[:, 1] > workspace.y_max - margin)
    )
    unit = workspace.to_unit(xy)
    cells = {(min(int(u * 20), 19), min(int(v * 6), 5)) for u, v in unit}
    return {
        "nearest_mm": float(np.median(gaps)) if gaps else math.nan,
        "rim": float(np.mean(rim)),
        "cells": len(cells) / 120.0,
    }


def tables(report: dict[str, Any]) -> str:
    """BENCHMARKS.md's block: per set, the checkpoint means and the paired tests."""
    lines = []
    names = list(report["episodes"])
    workspace = EmbeddedBeadsEnv(budget=BUDGET).workspace
    for set_name in ("bundled", "heldout"):
        lines += [
            "",
            f"**{set_name}**",
            "",
            "| policy | episodes | " + " | ".join(f"AP +{k}" for k in MARKS) + " | IoU +16 | "
            f"groups +16 | groups +{MARKS[-1]} | first 24 presses: nearest earlier, mm | "
            "on the rim | 15 mm cells pressed |",
            "|---|---|" + "---|" * (len(MARKS) + 6),
        ]
        for name in names:
            eps = [e for key, e in report["episodes"][name].items() if judged(key, set_name)]
            if not eps:
                continue

            def mean(metric: str, k: int, eps: list[dict[str, Any]] = eps) -> str:
                values = [e["metrics"][str(k)][metric] for e in eps]
                return f"{np.nanmean(values):.3f}" if values else "-"

            cells = [mean("ap_clusters", k) for k in MARKS]
            cells += [mean("iou_clusters", 16), mean("recall_groups", 16)]
            cells += [mean("recall_groups", MARKS[-1])]
            upto = BUDGET.prior + 16
            pattern = [press_pattern(np.array(e["presses"]), workspace, upto) for e in eps]
            cells += [
                f"{np.nanmedian([q['nearest_mm'] for q in pattern]):.1f}",
                f"{np.mean([q['rim'] for q in pattern]):.0%}",
                f"{np.mean([q['cells'] for q in pattern]):.0%}",
            ]
            lines.append(f"| {name} | {len(eps)} | " + " | ".join(cells) + " |")
        learned = [n for n in names if n.startswith("ppo")]
        others = [n for n in names if not n.startswith("ppo")]
        if learned and others:
            lines += ["", *PAIRED_HEAD]
            for first in learned:
                for other in others:
                    cells = [paired(report, first, other, set_name, k) for k in MARKS]
                    lines.append(f"| {first} against {other} | " + " | ".join(cells) + " |")
    return "\n".join(lines + replication_table(report))


def replication_table(report: dict[str, Any]) -> list[str]:
    """The paired tests against random on the seeds past the tables' (none: no lines)."""
    rows = []
    for set_name in ("bundled", "heldout"):
        for name, episodes in report["episodes"].items():
            seeds = {seed_of(key) for key in episodes if judged(key, set_name, True)}
            if not name.startswith("ppo") or not seeds:
                continue
            cells = [paired(report, name, "random", set_name, k, replication=True) for k in MARKS]
            label = f"{set_name}, seeds {min(seeds)}-{max(seeds)}"
            rows.append(f"| {name} against random, {label} | " + " | ".join(cells) + " |")
    if not rows:
        return []
    return [
        "",
        "**Replication** (seeds past the tables' 0-2, run after the tables were seen)",
        "",
        *PAIRED_HEAD,
        *rows,
    ]


def training_line(design: str, run: dict[str, Any]) -> str:
    """A sentence on one design's training: steps, wall clock, CPU, the policy file."""
    stop = run.get("stopped_at_checkpoint")
    return (
        f" Training ({design}): {run['steps']:,} steps"
        + (f" (stopped at a checkpoint, of {run['steps_target']:,})" if stop else "")
        + f" in {run['wall_s'] / 60:.0f} min over {run['envs']} env processes "
        f"({run['steps'] / run['wall_s']:.1f} steps/s), CPU {run['cpu_s_envs'] / 60:.0f} min "
        f"in the envs and {run['cpu_s_learner'] / 60:.1f} min in the learner; policy file "
        f"{run['model_mb']:.2f} MB."
    )


def report_command(args: argparse.Namespace) -> None:
    """Print the tables and write them into BENCHMARKS.md's generated block."""
    report = json.loads(EVALUATION.read_text())
    body = tables(report)
    head = (
        f"Written by `benchmarks/learn.py report` at commit `{commit()}`; machine: {machine()}.\n\n"
        f"Budget {BUDGET.prior} + {BUDGET.exploration} + {BUDGET.mapping}, the env's defaults "
        "(fast reward, staged refit, computed relief; `search-footprint` with its fixes), "
        "through `PolicyAgent`; pairs are plate x seed (seeds 0-2), Wilcoxon signed-rank."
    )
    for name, design in DESIGNS.items():
        if design.training.is_file():
            head += training_line(name, json.loads(design.training.read_text()))
    print(head + "\n" + body)
    if not args.no_write:
        write_generated(ROOT / "BENCHMARKS.md", head + "\n" + body, "benchmarks/learn.py")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    learn = commands.add_parser("train", help="train PPO in the vector env")
    learn.add_argument(
        "--design", choices=sorted(DESIGNS), default="gaussian", help="the action and reward"
    )
    learn.add_argument("--steps", type=int, default=200_000, help="env steps (default 200000)")
    learn.add_argument("--envs", type=int, default=2, help="env processes (default 2)")
    learn.add_argument("--n-steps", type=int, default=1024, help="steps per env per rollout")
    learn.add_argument("--seed", type=int, default=0, help="seed of PPO and of the plates")
    learn.add_argument("--checkpoint-every", type=int, default=20_480, help="steps")
    learn.add_argument(
        "--update-threads", type=int, default=2, help="torch threads in PPO's updates (default 2)"
    )
    learn.add_argument("--smoke", action="store_true", help="a short run: nothing in results/")
    judge = commands.add_parser("evaluate", help="run the policies through PolicyAgent")
    judge.add_argument("--policies", default="ppo,ppo-mean,random,search-footprint")
    judge.add_argument("--sets", default="bundled,heldout")
    judge.add_argument("--seeds", type=int, default=3, help="how many seeds (default 3)")
    judge.add_argument("--first-seed", type=int, default=0, help="the first seed (default 0)")
    judge.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="DESIGN=PATH",
        help="a design's policy file (default: its file in results/; for gaussian, else "
        "runs/learn's final)",
    )
    stop = commands.add_parser("stopped", help="a training stopped at a checkpoint: its record")
    stop.add_argument("--checkpoint", type=int, required=True, help="the checkpoint's steps")
    stop.add_argument("--target", type=int, default=200_000, help="the steps it was to take")
    stop.add_argument("--envs", type=int, default=2, help="env processes it ran")
    judge.add_argument("--store-as", help="store one policy's episodes under this name")
    write = commands.add_parser("report", help="tables and the paired tests")
    write.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    commands_run = {"train": train, "evaluate": evaluate, "stopped": stopped}
    {**commands_run, "report": report_command}[args.command](args)


if __name__ == "__main__":
    main()
