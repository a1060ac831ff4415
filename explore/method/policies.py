"""Sampling policies: where to press next, given what the episode knows so far.

`ProposedPolicy` is the paper's (space-filling prior, then Pareto choices over GP variance or
probability and discrepancy); `RandomPolicy` is its baseline. A new policy is one class.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from scipy.stats import qmc

from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.method.acquisition import (
    ClosestToIdeal,
    SelectionRule,
    centered_discrepancy_with_grid,
)
from palpate.explore.method.carried_settings import settings_for
from palpate.explore.method.footprint import Footprint
from palpate.explore.method.gp import LaplaceGPC, probit_average
from palpate.explore.rig import Grid, ObjectRegion, Workspace

if TYPE_CHECKING:
    from palpate.explore.method.settings import EpisodeSettings

__all__ = [
    "Candidates",
    "Phase",
    "PlanningState",
    "Policy",
    "PolicyWrapper",
    "ProposedPolicy",
    "RandomPolicy",
    "RanksCandidates",
    "space_filling_plan",
    "straddle",
]

# Bryan et al. (2005): a 95 % band of the latent function around its zero level.
STRADDLE_BETA = 1.96


class Phase(StrEnum):
    """Phases of an episode."""

    PRIOR = "prior"
    EXPLORATION = "exploration"
    MAPPING = "mapping"


class Candidates:
    """The candidate press points: a workspace grid minus the points already pressed.

    A press takes its nearest grid point out of the candidates when it lies within half a grid
    step of it along both axes (the prior's off-grid points take out the cell they fall in).

    Args:
        workspace: The workspace the grid covers, mm.
        step_mm: Grid spacing, mm.
        margin_mm: Leave out the grid points closer than this to the workspace's edge, mm.
        region: Keep only the grid points where objects can be (`ObjectRegion.covers`); kept as
            ``region`` for the policies that count which object sites a press has ruled out.
    """

    def __init__(
        self,
        workspace: Workspace,
        step_mm: float = 2.5,
        margin_mm: float = 0.0,
        region: ObjectRegion | None = None,
    ) -> None:
        self.workspace = workspace
        self.region = region
        self.step_mm = float(step_mm)
        self.grid: Grid = workspace.grid(step_mm)
        inside_x = (self.grid.xs >= workspace.x_min + margin_mm - 1e-9) & (
            self.grid.xs <= workspace.x_max - margin_mm + 1e-9
        )
        inside_y = (self.grid.ys >= workspace.y_min + margin_mm - 1e-9) & (
            self.grid.ys <= workspace.y_max - margin_mm + 1e-9
        )
        self.available = inside_y[:, None] & inside_x[None, :]
        if region is not None:
            self.available &= region.covers(self.grid.points()).reshape(self.grid.shape)
        if not self.available.any():
            raise ConfigurationError(
                f"a {margin_mm} mm margin and the object region leave no candidate points"
            )
        self.allowed = self.available.copy()  # before any press takes a point out
        self._unit_xs = (self.grid.xs - workspace.x_min) / workspace.width
        self._unit_ys = (self.grid.ys - workspace.y_min) / workspace.height

    @property
    def unit_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """The grid axes scaled to the unit square, (xs, ys)."""
        return self._unit_xs, self._unit_ys

    def mark_pressed(self, x: float, y: float) -> None:
        """Remove the candidate a press at (x, y) mm used up, if any."""
        (iy,), (ix,) = self.grid.index_of(np.array([[x, y]]))
        half = 0.5 * self.step_mm + 1e-9
        if abs(self.grid.xs[ix] - x) <= half and abs(self.grid.ys[iy] - y) <= half:
            self.available[iy, ix] = False

    def count(self) -> int:
        """Number of candidates left."""
        return int(self.available.sum())

    def point(self, flat_index: int) -> tuple[float, float]:
        """The (x, y) mm of a grid point given its row-major flat index."""
        iy, ix = np.unravel_index(flat_index, self.grid.shape)
        return float(self.grid.xs[ix]), float(self.grid.ys[iy])


@dataclass
class PlanningState:
    """What a policy may look at when it chooses the next press.

    Attributes:
        workspace: Where presses may go, mm.
        phase: The phase the next press belongs to.
        step: Index of the next press (0-based).
        phase_step: Index of the next press inside its phase (0-based).
        presses: ``(k, 2)`` where the previous presses went, mm.
        gp: The classifier fitted to every observation so far.
        candidates: The candidate grid and which of its points are still available.
        settings: The episode's settings (None for a state built by hand), so that a policy
            that needs settings of its own can check it got them.
        footprint: The sensor's detection curve as the rig reports it (`Rig.footprint`; None
            when the rig has none): a policy that reads P(felt | d) takes this sensor's.
    """

    workspace: Workspace
    phase: Phase
    step: int
    phase_step: int
    presses: np.ndarray
    gp: LaplaceGPC
    candidates: Candidates
    _latent: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    settings: EpisodeSettings | None = field(default=None, repr=False)
    footprint: Footprint | None = field(default=None, repr=False)

    def latent_on_candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """GP latent mean and variance on the candidate grid, ``(ny, nx)`` each (cached)."""
        if self._latent is None:
            self._latent = self.gp.latent_grid(self.candidates.grid)
        return self._latent


@runtime_checkable
class Policy(Protocol):
    """Chooses presses. `reset` starts an episode; `choose` is called once per press."""

    @property
    def name(self) -> str:
        """The policy's name in results (a dataclass field or a property)."""
        ...

    def reset(self, workspace: Workspace, n_prior: int, rng: np.random.Generator) -> None:
        """Start a new episode over ``workspace`` with ``n_prior`` prior presses."""
        ...

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """Return the next press (x, y) mm."""
        ...

    def describe(self) -> dict[str, Any]:
        """A JSON-able description of the policy and its parameters, for run.json."""
        ...


_PLANS = ("sobol", "halton", "lhs", "random")


def space_filling_plan(
    kind: str, n: int, workspace: Workspace, rng: np.random.Generator
) -> np.ndarray:
    """Return ``n`` prior points of a sampling plan scaled to the workspace, ``(n, 2)`` mm.

    Args:
        kind: ``sobol`` (scrambled), ``halton`` (scrambled), ``lhs`` or ``random``.
        n: Number of points.
        workspace: The workspace to cover.
        rng: Source of the scrambling and of random points.
    """
    if n < 0:
        raise ConfigurationError(f"the prior needs a non-negative number of points, got {n}")
    if kind == "random":
        unit = rng.random((n, 2))
    elif kind in ("sobol", "halton", "lhs"):
        engine = {
            "sobol": lambda: qmc.Sobol(d=2, scramble=True, rng=rng),
            "halton": lambda: qmc.Halton(d=2, scramble=True, rng=rng),
            "lhs": lambda: qmc.LatinHypercube(d=2, rng=rng),
        }[kind]()
        with warnings.catch_warnings():
            # Sobol warns when n is not a power of two; any n is a valid (if less balanced) plan.
            warnings.simplefilter("ignore", UserWarning)
            unit = engine.random(n)
    else:
        raise ConfigurationError(f"unknown sampling plan {kind!r}; use one of {', '.join(_PLANS)}")
    return workspace.from_unit(unit)


def straddle(mean: np.ndarray, var: np.ndarray, beta: float = STRADDLE_BETA) -> np.ndarray:
    """The straddle score of Bryan et al. (2005), ``beta sigma - |mu|`` on the latent function.

    Its zero level is p = 0.5, so the score is highest where that boundary is least certain.

    Args:
        mean: Latent mean at the candidates.
        var: Latent variance at the candidates.
        beta: Width of the confidence band, in standard deviations.
    """
    return beta * np.sqrt(var) - np.abs(mean)


@runtime_checkable
class RanksCandidates(Protocol):
    """A policy that can rank its candidates (`ProposedPolicy.ranked`)."""

    def ranked(self, state: PlanningState, k: int) -> list[tuple[float, float]]:
        """The ``k`` best candidates, best first, mm."""
        ...


class PolicyWrapper:
    """A policy around another, forwarding the whole `Policy` interface to it.

    As Gymnasium's ``Wrapper`` forwards an environment's, a subclass overrides only what it
    changes. ``ranked`` answers with the wrapped policy's ranking when it has one
    (`RanksCandidates`) and with none otherwise, so a wrapper stands wherever the policy stood.

    Args:
        policy: The wrapped policy.
    """

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    @property
    def name(self) -> str:
        """The wrapped policy's name in results."""
        return self.policy.name

    @property
    def unwrapped(self) -> Policy:
        """The innermost policy, under every wrapper."""
        policy = self.policy
        while isinstance(policy, PolicyWrapper):
            policy = policy.policy
        return policy

    def reset(self, workspace: Workspace, n_prior: int, rng: np.random.Generator) -> None:
        """Start a new episode."""
        self.policy.reset(workspace, n_prior, rng)

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """Return the next press (x, y) mm."""
        return self.policy.choose(state)

    def ranked(self, state: PlanningState, k: int) -> list[tuple[float, float]]:
        """The wrapped policy's ``k`` best candidates when it ranks them (else none), mm."""
        if isinstance(self.policy, RanksCandidates):  # the raster and random do not rank
            return self.policy.ranked(state, k)
        return []

    def describe(self) -> dict[str, Any]:
        """The wrapped policy's description."""
        return self.policy.describe()

    def episode_settings(self, base: EpisodeSettings) -> EpisodeSettings:
        """The settings the wrapped policy runs with (`carried_settings.settings_for`)."""
        return settings_for(self.policy, base)


@dataclass
class ProposedPolicy:
    """The paper's policy: space-filling prior, exploration, then mapping.

    Exploration picks over (-Sigma(x*), CD(X u {x*})), mapping over (-p(x*), CD(X u {x*})), where X
    are the presses so far in the unit square; ``rule`` picks one candidate from the two objectives.

    Attributes:
        prior: Sampling plan of the prior presses (``sobol``, ``halton``, ``lhs``, ``random``).
        rule: Selection rule in exploration.
        mapping_rule: Selection rule in mapping (defaults to ``rule``).
        name: Policy name used in results and tables.
        mapping_objective: ``"probability"`` (the paper's: press where p is high, to map the
            shapes) or ``"straddle"`` (press where the p = 0.5 boundary is least certain, 1.96
            sigma - |mu|, to keep finding and outlining objects).
        exploration_objective: ``"variance"`` (the paper's) or ``"straddle"``.
    """

    prior: str = "sobol"
    rule: SelectionRule = field(default_factory=ClosestToIdeal)
    mapping_rule: SelectionRule | None = None
    name: str = "proposed"
    mapping_objective: str = "probability"
    exploration_objective: str = "variance"
    _plan: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), init=False, repr=False)

    def __post_init__(self) -> None:
        if self.prior not in _PLANS:
            raise ConfigurationError(f"unknown sampling plan {self.prior!r}")
        if self.mapping_objective not in ("probability", "straddle"):
            raise ConfigurationError(
                f"mapping_objective must be probability or straddle, got {self.mapping_objective!r}"
            )
        if self.exploration_objective not in ("variance", "straddle"):
            raise ConfigurationError(
                "exploration_objective must be variance or straddle, got "
                f"{self.exploration_objective!r}"
            )

    def reset(self, workspace: Workspace, n_prior: int, rng: np.random.Generator) -> None:
        """Draw the prior plan for a new episode."""
        self._plan = space_filling_plan(self.prior, n_prior, workspace, rng)

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """Return the next press (x, y) mm."""
        if state.phase is Phase.PRIOR:
            if state.phase_step >= len(self._plan):
                raise DataError("the prior plan is exhausted; call reset with the prior's size")
            x, y = self._plan[state.phase_step]
            return float(x), float(y)
        available, objectives, rule = self._objectives(state)
        return state.candidates.point(int(available[rule.select(objectives)]))

    def ranked(self, state: PlanningState, k: int) -> list[tuple[float, float]]:
        """The ``k`` best candidates of an exploration or mapping press, best first, mm.

        The first is `choose`'s point; each next one is the rule's choice once the ones before it
        are taken out (what an operator steering the run is offered).
        """
        available, objectives, rule = self._objectives(state)
        left = np.arange(available.size)
        best: list[tuple[float, float]] = []
        while left.size and len(best) < k:
            pick = int(rule.select(objectives[left]))
            best.append(state.candidates.point(int(available[left[pick]])))
            left = np.delete(left, pick)
        return best

    def _objectives(self, state: PlanningState) -> tuple[np.ndarray, np.ndarray, SelectionRule]:
        """Available candidates (flat indices), their two objectives, and the phase's rule."""
        mean, var = state.latent_on_candidates()
        exploring = state.phase is Phase.EXPLORATION
        rule = self.rule if exploring else self.mapping_rule or self.rule
        chosen = self.exploration_objective if exploring else self.mapping_objective
        if chosen == "variance":
            objective = -var
        elif chosen == "straddle":
            objective = -straddle(mean, var)
        else:
            objective = -probit_average(mean, var)
        xs_unit, ys_unit = state.candidates.unit_axes
        presses_unit = state.workspace.to_unit(state.presses)
        discrepancy = centered_discrepancy_with_grid(presses_unit, xs_unit, ys_unit)
        available = np.flatnonzero(state.candidates.available.ravel())
        if available.size == 0:
            raise DataError("no candidate points left to press")
        objectives = np.column_stack([objective.ravel()[available], discrepancy.ravel()[available]])
        return available, objectives, rule

    def describe(self) -> dict[str, Any]:
        """A JSON-able description of the policy."""
        out = {
            "name": self.name,
            "class": type(self).__name__,
            "prior": self.prior,
            "rule": _describe_rule(self.rule),
            "mapping_rule": _describe_rule(self.mapping_rule or self.rule),
        }
        if self.mapping_objective != "probability":  # the paper's runs keep their description
            out["mapping_objective"] = self.mapping_objective
        if self.exploration_objective != "variance":
            out["exploration_objective"] = self.exploration_objective
        return out


@dataclass
class RandomPolicy:
    """The baseline: random prior points, then uniform picks from the unused candidate grid.

    Attributes:
        name: Policy name used in results and tables.
    """

    name: str = "random"
    _rng: np.random.Generator | None = field(default=None, init=False, repr=False)
    _plan: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), init=False, repr=False)

    def reset(self, workspace: Workspace, n_prior: int, rng: np.random.Generator) -> None:
        """Draw the random prior for a new episode."""
        self._rng = rng
        self._plan = space_filling_plan("random", n_prior, workspace, rng)

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """Return the next press (x, y) mm."""
        if self._rng is None:
            raise DataError("RandomPolicy.choose called before reset")
        if state.phase is Phase.PRIOR and state.phase_step < len(self._plan):
            x, y = self._plan[state.phase_step]
            return float(x), float(y)
        available = np.flatnonzero(state.candidates.available.ravel())
        if available.size == 0:
            raise DataError("no candidate points left to press")
        return state.candidates.point(int(self._rng.choice(available)))

    def describe(self) -> dict[str, Any]:
        """A JSON-able description of the policy."""
        return {"name": self.name, "class": type(self).__name__, "prior": "random"}


def _describe_rule(rule: SelectionRule) -> dict[str, Any]:
    params = {k: v for k, v in vars(rule).items() if k != "name"}
    return {"name": rule.name, **params}
