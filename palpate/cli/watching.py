"""Watching and steering an episode from the command line: ``--view``, map snapshots, ``--ask``.

A `Watch` holds the viewer of one command; the operator prints the policy's top candidates and
reads the answer from standard input.
"""

from __future__ import annotations

import argparse
import sys

from palpate.explore.episode import Observer
from palpate.explore.errors import ConfigurationError, DataError
from palpate.explore.method.policies import Policy
from palpate.explore.method.settings import EpisodeSettings
from palpate.explore.runs.journal import RunDirectory
from palpate.explore.views.live import LiveView, Viewer, open_viewer
from palpate.explore.views.operator import STOP, Decision, Proposal, SteeredPolicy, parse_answer
from palpate.explore.views.watch import MapSnapshots

__all__ = ["TerminalOperator", "Watch", "add_ask_option", "add_view_options"]

DEFAULT_SNAPSHOT_EVERY = 8


def add_view_options(parser: argparse.ArgumentParser, snapshots: bool = True) -> None:
    """``--view [TARGET]`` and (for commands with run directories) ``--snapshot-every N``."""
    parser.add_argument(
        "--view",
        nargs="?",
        const="spawn",
        metavar="TARGET",
        help="watch in Rerun: spawn a viewer (no TARGET), connect to rerun+http://HOST:PORT/proxy, "
        "or record FILE.rrd (needs the [viz] extra)",
    )
    if snapshots:
        parser.add_argument(
            "--snapshot-every",
            type=int,  # None until given: a resume tells it from the run's recorded value
            metavar="N",
            help="write the maps as PNG into RUN_DIR/watch/ every N presses (default "
            f"{DEFAULT_SNAPSHOT_EVERY}; 0: never)",
        )


def add_ask_option(parser: argparse.ArgumentParser) -> None:
    """``--ask``: an operator at the terminal decides every exploration and mapping press."""
    parser.add_argument(
        "--ask",
        action="store_true",
        help="before each exploration or mapping press, show the policy's top candidates and "
        "let the operator accept, pick another, type X,Y (mm) or stop",
    )


class Watch:
    """The viewer (if any) and the per-run observers and policies of one command.

    Args:
        args: The parsed options (``view``, ``snapshot_every``, ``ask`` where present).
        name: The recording's name in the viewer.
    """

    def __init__(self, args: argparse.Namespace, name: str) -> None:
        every = getattr(args, "snapshot_every", 0)
        if every is None:
            every = DEFAULT_SNAPSHOT_EVERY
        if every < 0:
            raise ConfigurationError(f"--snapshot-every must be 0 or more, got {every}")
        self.snapshot_every = every
        self.ask = bool(getattr(args, "ask", False))
        self.viewer: Viewer | None = open_viewer(getattr(args, "view", None), name)
        self._views: dict[str, LiveView] = {}

    def observers(self, label: str, run: RunDirectory, settings: EpisodeSettings) -> list[Observer]:
        """The observers of one episode: its live view and its map snapshots."""
        found: list[Observer] = []
        if self.viewer is not None:
            view = self.viewer.episode(label, settings.metric_step_mm)
            self._views[label] = view
            found.append(view)
        if self.snapshot_every:
            found.append(MapSnapshots(run, self.snapshot_every))
        return found

    def policy(self, policy: Policy, label: str, run: RunDirectory) -> Policy:
        """The policy to run: steered at the terminal with ``--ask``.

        A run an operator steered replays the decisions recorded in ``run`` (with or without
        ``--ask``); otherwise ``policy`` itself.
        """
        recorded = RunDirectory.holds_run(run.path) and run.has_decisions()
        if not (self.ask or recorded):
            return policy
        view = self._views.get(label)
        on_proposal = None if view is None else view.proposal
        operator = TerminalOperator() if self.ask else None
        return SteeredPolicy(policy, operator, run, on_proposal=on_proposal)

    def close(self) -> None:
        """Close the viewer (an .rrd file is complete after this)."""
        if self.viewer is not None:
            self.viewer.close()


class TerminalOperator:
    """The operator at the terminal: candidates on standard output, answers from standard input."""

    def decide(self, proposal: Proposal) -> Decision:
        """Show the proposal and read an answer (end of input stops the run)."""
        print(f"press {proposal.step} ({proposal.phase}): the policy offers")
        for number, (x, y) in enumerate(proposal.candidates, start=1):
            print(f"  {number}. ({x:.2f}, {y:.2f}) mm{'  <- its choice' if number == 1 else ''}")
        while True:
            print("Enter accepts, N picks candidate N, X,Y presses there (mm), s stops: ", end="")
            sys.stdout.flush()
            line = sys.stdin.readline()
            if not line:
                print()
                return Decision(STOP, why="standard input ended with no answer")
            try:
                return parse_answer(line, proposal)
            except DataError as error:
                print(f"  {error}")

    def rejected(self, proposal: Proposal, reason: str) -> None:
        """Say why the answer was refused (the proposal is asked again)."""
        print(f"  refused: {reason}")
