"""Any `palpate.explore` policy as an agent of `EmbeddedBeadsEnv`, and whole rollouts.

`run_policy` presses exactly where `run_episode` would for the same seed and settings, so an env
made with ``paper=True`` can have its rewards checked against the episode's own metrics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from palpate.explore.errors import ConfigurationError
from palpate.explore.method.carried_settings import settings_for
from palpate.explore.method.policies import Policy
from palpate.explore.seeding import policy_generator
from palpate.sim.env import EmbeddedBeadsEnv, EnvStateError

__all__ = ["PolicyAgent", "Rollout", "run_policy"]


class PolicyAgent:
    """Runs an `explore` policy (`ProposedPolicy`, `RandomPolicy`, ...) as an agent of the env.

    The policy gets ``policy_generator(env.episode_seed)`` at `begin`, as `run_episode` gives it,
    and each action presses the candidate point it chooses, so an episode's presses and rewards
    match `run_episode` on ``SimRig(configuration, seed=episode_seed, sensor=env.sensor)`` with
    the same budget and settings (the rewards with ``reward_grid="metric"``, as ``paper=True``
    makes them). Action-transforming wrappers would break that correspondence.

    Args:
        policy: The policy.
    """

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def begin(self, env: gymnasium.Env[Any, Any]) -> None:
        """Start the policy on the episode ``env`` was just reset to.

        Raises:
            ConfigurationError: The policy carries settings (a fixed method's) the env was not
                made with.
        """
        base = _base(env)
        needed = settings_for(self.policy, base.settings)
        if needed != base.settings:
            raise ConfigurationError(
                f"policy {self.policy.name!r} runs with settings the environment was not made "
                "with (a fixed method's fixes); make it with "
                "EmbeddedBeadsEnv(settings=PolicySpec(...).settings(EpisodeSettings()))"
            )
        self.policy.reset(base.workspace, base.budget.prior, policy_generator(base.episode_seed))

    def act(self, env: gymnasium.Env[Any, Any]) -> np.ndarray:
        """The action of the policy's next press.

        Raises:
            EnvStateError: The episode is over.
        """
        base = _base(env)
        state = base.planning_state
        if state is None:
            raise EnvStateError("the press budget is spent: nothing left to choose")
        with base.blas_limit():
            x, y = self.policy.choose(state)
        return base.action_for(x, y)


@dataclass(frozen=True, eq=False)
class Rollout:
    """One episode an agent played.

    Attributes:
        seed: The episode seed.
        actions: ``(n, 2)`` actions sent.
        presses: ``(n, 2)`` where the presses went, mm.
        rewards: ``(n,)`` rewards.
        phases: Phase of each press.
        metrics: Metrics after each press.
        initial_metrics: Metrics of the no-data map.
    """

    seed: int
    actions: np.ndarray
    presses: np.ndarray
    rewards: np.ndarray
    phases: tuple[str, ...]
    metrics: tuple[dict[str, float], ...]
    initial_metrics: dict[str, float]

    @property
    def total_reward(self) -> float:
        """Sum of the rewards."""
        return float(np.sum(self.rewards))


def run_policy(
    env: gymnasium.Env[Any, Any],
    policy: Policy,
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
) -> Rollout:
    """Reset ``env`` and play one whole episode with ``policy`` as the agent.

    Args:
        env: An `EmbeddedBeadsEnv`, possibly wrapped (``gymnasium.make``).
        policy: The policy to run.
        seed: Passed to ``env.reset``.
        options: Passed to ``env.reset``.

    Returns:
        The `Rollout`.
    """
    _, info = env.reset(seed=seed, options=options)
    agent = PolicyAgent(policy)
    agent.begin(env)
    actions, presses, rewards, phases, metrics = [], [], [], [], []
    done = False
    while not done:
        action = agent.act(env)
        _, reward, terminated, truncated, step_info = env.step(action)
        done = terminated or truncated
        actions.append(action)
        presses.append(step_info["press_mm"])
        rewards.append(reward)
        phases.append(step_info["phase"])
        metrics.append(step_info["metrics"])
    return Rollout(
        seed=int(info["seed"]),
        actions=np.array(actions).reshape(-1, 2),
        presses=np.array(presses).reshape(-1, 2),
        rewards=np.array(rewards, dtype=float),
        phases=tuple(phases),
        metrics=tuple(metrics),
        initial_metrics=info["metrics"],
    )


def _base(env: gymnasium.Env[Any, Any]) -> EmbeddedBeadsEnv:
    base = env.unwrapped
    if not isinstance(base, EmbeddedBeadsEnv):
        raise ConfigurationError(
            f"a policy agent needs an EmbeddedBeadsEnv, got {type(base).__name__}"
        )
    return base
