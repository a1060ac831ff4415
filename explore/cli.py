"""The `palpate` command line: the composition root that wires the method to a rig.

Only this module (and `benchmarks/`) may import `sim` and `hardware`, inside the subcommand.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from explore import __version__
from explore.errors import PalpateError

log = logging.getLogger("palpate")

Handler = Callable[[argparse.Namespace], int]


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of `palpate` with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="palpate",
        description="Tactile exploration and mapping of objects hidden in soft material.",
    )
    parser.add_argument("--version", action="version", version=f"palpate {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in _SUBCOMMANDS:
        add(sub)
    return parser


_SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = []


def main(argv: Sequence[str] | None = None) -> int:
    """Run `palpate` with ``argv`` and return the exit status.

    Errors palpate raises on purpose (and I/O errors, and Ctrl-C) print one line on stderr and
    give a non-zero status; anything else is a bug and keeps its traceback.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        return handler(args)
    except PalpateError as error:
        print(f"palpate: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"palpate: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("palpate: interrupted; everything recorded so far is kept", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
