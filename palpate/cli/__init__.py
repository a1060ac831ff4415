"""The ``palpate`` command line: parsing and dispatch to the subcommands, one line per error.

The composition root: only this package (and ``benchmarks/``) wires the method to the testbed
and the rig, and it imports them inside the subcommand that needs them.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from palpate import __version__
from palpate.cli.bench import add_bench, add_report
from palpate.cli.configs import add_configs
from palpate.cli.export import add_export
from palpate.cli.options import storage_message
from palpate.cli.rig import add_rig
from palpate.cli.run import add_run
from palpate.cli.sample import add_sample
from palpate.cli.view import add_view
from palpate.explore.errors import ConfigurationError, PalpateError

__all__ = ["build_parser", "main"]

Handler = Callable[[argparse.Namespace], int]

_SUBCOMMANDS = (
    add_sample,
    add_configs,
    add_run,
    add_bench,
    add_report,
    add_rig,
    add_view,
    add_export,
)


class _Parser(argparse.ArgumentParser):
    """A parser whose errors are one line, as every other palpate error (no usage block).

    Its subcommands' parsers are of this class too (`add_subparsers` makes them so).
    """

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE (PROG --help)`` on stderr and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of `palpate` with every subcommand."""
    parser = _Parser(
        prog="palpate",
        description="Tactile exploration and mapping of objects hidden in soft material.",
    )
    parser.add_argument("--version", action="version", version=f"palpate {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help=_VERBOSE)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in _SUBCOMMANDS:
        add(sub)
    _verbose_everywhere(sub)
    return parser


_VERBOSE = "show the log (-vv: debugging detail); anywhere on the line"


def _verbose_everywhere(sub: argparse._SubParsersAction) -> None:
    """``-v`` after any subcommand too (it leaves a ``-v`` given before it alone if absent)."""
    for parser in sub.choices.values():
        parser.add_argument(
            "-v", "--verbose", action="count", default=argparse.SUPPRESS, help=_VERBOSE
        )
        for action in parser._actions:  # nested subcommands: rig check, configs show, ...
            if isinstance(action, argparse._SubParsersAction):
                _verbose_everywhere(action)


def _quiet_opencv(verbose: int) -> None:
    """OpenCV's own messages (a camera it cannot open, codecs) only with ``-v``.

    palpate says what went wrong in its own line; OpenCV writes to the terminal from C++.
    """
    import cv2  # already loaded by the method (perception)

    logging_ = cv2.utils.logging
    logging_.setLogLevel(logging_.LOG_LEVEL_WARNING if verbose else logging_.LOG_LEVEL_SILENT)


def main(argv: Sequence[str] | None = None) -> int:
    """Run `palpate` with ``argv`` and return the exit status.

    Errors palpate raises on purpose (and I/O errors, and Ctrl-C) print one line on stderr and
    give a non-zero status; anything else is a bug and keeps its traceback.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # the command as typed, for advice
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    _quiet_opencv(args.verbose)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:  # `palpate`, `palpate rig` without what to do: say what there is
        _subparser(parser, args).print_help(sys.stderr)
        return 2
    try:
        _refuse_empty(_subparsers(parser, args), args)
        return handler(args)
    except BrokenPipeError:
        # The reader went away (`palpate configs show c01 | head -1`): a normal end for a
        # command-line tool. Python would report the pipe again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (PalpateError, OSError) as error:
        message = storage_message(error) if isinstance(error, OSError) else str(error)
        print(f"palpate: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("palpate: interrupted; everything recorded so far is kept", file=sys.stderr)
        return 130


def _subparser(
    parser: argparse.ArgumentParser, args: argparse.Namespace
) -> argparse.ArgumentParser:
    """The parser of the subcommand ``args`` stopped at (``palpate rig`` -> rig's)."""
    return _subparsers(parser, args)[-1]


def _subparsers(
    parser: argparse.ArgumentParser, args: argparse.Namespace
) -> list[argparse.ArgumentParser]:
    """The parsers ``args`` went through, the top one first (``palpate rig check``: three)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            chosen = getattr(args, action.dest, None)
            if chosen in action.choices:
                return [parser, *_subparsers(action.choices[chosen], args)]
    return [parser]


def _refuse_empty(parsers: list[argparse.ArgumentParser], args: argparse.Namespace) -> None:
    """Refuse an option given as an empty text (``--policy ''`` had silently meant the default).

    Raises:
        ConfigurationError: Naming the option.
    """
    for parser in parsers:
        for action in parser._actions:
            value = getattr(args, action.dest, None)
            if isinstance(value, str) and not value.strip():
                name = "/".join(action.option_strings) or action.metavar or action.dest
                raise ConfigurationError(
                    f"{name} is empty: give it a value, or leave it out for its default"
                )
