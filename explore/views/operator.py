"""A hand on the next press: an operator accepts the policy's choice, picks another, or types one.

`SteeredPolicy` wraps any policy: before each exploration or mapping press it offers the
policy's top candidates to an `Operator` and records the decision in the run directory; on resume
the recorded decisions are replayed instead of asked again.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from palpate.explore.errors import DataError, PalpateError
from palpate.explore.method.policies import Phase, PlanningState, Policy, PolicyWrapper
from palpate.explore.rig import Workspace
from palpate.explore.runs.journal import RunDirectory

__all__ = [
    "Decision",
    "Operator",
    "OperatorStop",
    "Proposal",
    "ScriptedOperator",
    "SteeredPolicy",
    "parse_answer",
]

log = logging.getLogger(__name__)

ACCEPT, CANDIDATE, POINT, STOP = "accept", "candidate", "point", "stop"
_STOP_WORDS = ("s", "stop", "q", "quit")
_ACCEPT_WORDS = ("", "a", "accept", "y", "yes")


class OperatorStop(PalpateError):
    """The operator stopped the run before press ``step``; every press before it is recorded.

    Attributes:
        step: The press that was not made.
        why: What stopped it (the operator's ``s``, or the end of their input).
    """

    def __init__(self, step: int, why: str = "stopped by the operator") -> None:
        self.step, self.why = step, why
        super().__init__(f"{why} before press {step}")


@dataclass(frozen=True)
class Proposal:
    """What the operator is shown before a press.

    Attributes:
        step: Index of the press (0-based).
        phase: ``exploration`` or ``mapping``.
        candidates: The policy's top candidates (x, y) mm, its own choice first.
        workspace: Where a typed point must lie, mm.
    """

    step: int
    phase: str
    candidates: tuple[tuple[float, float], ...]
    workspace: Workspace


@dataclass(frozen=True)
class Decision:
    """An operator's answer.

    Attributes:
        kind: ``accept`` (the policy's choice), ``candidate`` (another offered one), ``point``
            (typed coordinates) or ``stop``.
        index: The candidate picked (0-based), for ``candidate``.
        point: The typed point (x, y) mm, for ``point``.
        why: For ``stop``, what stopped the run, as the message says it.
    """

    kind: str
    index: int = 0
    point: tuple[float, float] | None = None
    why: str = "stopped by the operator"  # for ``stop``: what stopped the run


class Operator(Protocol):
    """Whoever answers proposals: a person at a terminal, or a script in tests."""

    def decide(self, proposal: Proposal) -> Decision:
        """Answer ``proposal``."""
        ...

    def rejected(self, proposal: Proposal, reason: str) -> None:
        """The last answer to ``proposal`` was refused for ``reason``; `decide` is asked again."""
        ...


def parse_answer(text: str, proposal: Proposal) -> Decision:
    """Read a typed answer to ``proposal``.

    Enter or ``a`` accepts, ``N`` picks candidate N (1-based), ``X,Y`` presses there (mm), ``s``
    stops.

    Raises:
        DataError: The answer is none of these, or names a candidate that was not offered.
    """
    word = text.strip().lower()
    if word in _ACCEPT_WORDS:
        return Decision(ACCEPT)
    if word in _STOP_WORDS:
        return Decision(STOP)
    if word.isdigit():
        number = int(word)
        if not 1 <= number <= len(proposal.candidates):
            raise DataError(f"there is no candidate {number}; pick 1 to {len(proposal.candidates)}")
        return Decision(ACCEPT) if number == 1 else Decision(CANDIDATE, index=number - 1)
    try:
        x, y = (float(part) for part in word.replace(" ", "").split(","))
    except ValueError:
        raise DataError(
            f"cannot read {text.strip()!r}: press Enter to accept, a candidate number, X,Y in mm, "
            "or s to stop"
        ) from None
    return Decision(POINT, point=(x, y))


class ScriptedOperator:
    """An operator answering from a list of typed answers (tests, scripted demonstrations).

    Args:
        answers: The answers in order, as typed (see `parse_answer`); when they run out, every
            further proposal is accepted.

    Attributes:
        shown: Every proposal it was shown, in order.
        refusals: Every reason one of its answers was refused.
    """

    def __init__(self, answers: Iterable[str]) -> None:
        self._answers = list(answers)
        self.shown: list[Proposal] = []
        self.refusals: list[str] = []

    def decide(self, proposal: Proposal) -> Decision:
        """The next scripted answer (accept once the script is done)."""
        self.shown.append(proposal)
        while self._answers:
            try:
                return parse_answer(self._answers.pop(0), proposal)
            except DataError as error:
                self.refusals.append(str(error))
        return Decision(ACCEPT)

    def rejected(self, proposal: Proposal, reason: str) -> None:
        """Keep the reason; the next answer comes from the script."""
        self.refusals.append(reason)


class SteeredPolicy(PolicyWrapper):
    """A policy with an operator's hand on its exploration and mapping presses.

    The wrapped policy still chooses every press (so its random state runs as without an
    operator); the operator then accepts, picks another candidate, types a point inside the
    workspace, or stops. Each decision is appended to the run directory's operator log before the
    press; a decision recorded there (a resumed run) is replayed without asking. With no operator
    it only replays, and accepts the policy's choice for new presses.

    Args:
        policy: The policy.
        operator: Who decides; None replays recorded decisions only.
        run: The run directory the decisions are recorded in (and replayed from): the one the
            episode records in.
        top: Candidates offered per press.
        on_proposal: Also shown each proposal's state and candidates (a live view).
    """

    def __init__(
        self,
        policy: Policy,
        operator: Operator | None,
        run: RunDirectory,
        top: int = 5,
        on_proposal: Callable[[PlanningState, Sequence[tuple[float, float]]], None] | None = None,
    ) -> None:
        super().__init__(policy)
        self.operator, self.top = operator, max(1, int(top))
        self.run = run
        self.on_proposal = on_proposal
        self._recorded: dict[int, dict[str, Any]] = {}
        self._pressed = 0

    def reset(self, workspace: Workspace, n_prior: int, rng: np.random.Generator) -> None:
        """Start the wrapped policy; read the decisions and presses already recorded."""
        self.policy.reset(workspace, n_prior, rng)
        self._recorded = {int(d["index"]): d for d in self.run.read_decisions()}
        self._pressed = self.run.touch_count()

    def choose(self, state: PlanningState) -> tuple[float, float]:
        """The press the operator settles on (the policy's own in the prior phase).

        Raises:
            OperatorStop: The operator stopped the run.
        """
        x, y = self.policy.choose(state)
        if state.phase is Phase.PRIOR:
            return x, y
        recorded = self._recorded.get(state.step)
        if recorded is not None:
            cx, cy = recorded["chosen"]
            return float(cx), float(cy)
        if self.operator is None or state.step < self._pressed:
            return x, y  # a press recorded without an operator, or none asked for
        return self._ask(state, (x, y))

    def _ask(self, state: PlanningState, choice: tuple[float, float]) -> tuple[float, float]:
        assert self.operator is not None
        offered = [choice]
        ranked = self.ranked(state, self.top)  # none when the policy does not rank
        offered += [p for p in ranked if not _same_point(p, choice)][: self.top - 1]
        proposal = Proposal(state.step, state.phase.value, tuple(offered), state.workspace)
        if self.on_proposal is not None:
            self.on_proposal(state, offered)
        while True:
            decision = self.operator.decide(proposal)
            if decision.kind == STOP:
                raise OperatorStop(state.step, decision.why)
            try:
                chosen = _resolve(decision, proposal)
            except DataError as error:
                self.operator.rejected(proposal, str(error))
                continue
            break
        self.run.append_decision(
            {
                "index": state.step,
                "phase": state.phase.value,
                "by": "policy" if decision.kind == ACCEPT else "operator",
                "answer": decision.kind,
                "policy": list(choice),
                "chosen": list(chosen),
                "offered": [list(p) for p in offered],
            }
        )
        log.info("press %d: %s at (%.2f, %.2f) mm", state.step, decision.kind, *chosen)
        return chosen


def _resolve(decision: Decision, proposal: Proposal) -> tuple[float, float]:
    """The point a decision names; a typed point must lie in the workspace."""
    if decision.kind == ACCEPT:
        return proposal.candidates[0]
    if decision.kind == CANDIDATE:
        if not 0 <= decision.index < len(proposal.candidates):
            raise DataError(f"there is no candidate {decision.index + 1}")
        return proposal.candidates[decision.index]
    if decision.kind == POINT and decision.point is not None:
        x, y = decision.point
        if not proposal.workspace.contains(x, y):
            ws = proposal.workspace
            raise DataError(
                f"({x:g}, {y:g}) mm is outside the workspace x in [{ws.x_min:g}, {ws.x_max:g}], "
                f"y in [{ws.y_min:g}, {ws.y_max:g}] mm"
            )
        return float(x), float(y)
    raise DataError(f"unknown decision {decision!r}")


def _same_point(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-9
