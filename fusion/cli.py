"""The ``fusion`` command line: the parser and the dispatch, nothing else.

Each sub-command lives in a module of :mod:`fusion.commands` with two functions:
``register(subparsers)`` adds its parser (and sets ``run`` to its entry), and the entry
``run(args) -> int`` calls library functions and returns the exit code. The library
functions do the work and can be called from Python without the CLI (as in evo).

Exit codes (the contract): 0 done; 2 bad usage or an invalid map, rule or config file
(the message names the file, the line and what is wrong); 1 any other failure; 3 for
``fusion locate`` when no pose can be found.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from fusion.errors import InputError, UsageError

__all__ = ["EXIT_FAILURE", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

# Modules of fusion.commands, in the order their commands are listed in --help.
COMMANDS: tuple[str, ...] = (
    "run",
    "check",
    "explain",
    "locate",
    "simulate",
    "importcmd",
    "mapcmd",
    "vision",
    "compare",
    "export",
    "demo",
)


class _Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and a one-line message on bad usage (as argparse does),
    but never a traceback."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The full parser, with every sub-command of :data:`COMMANDS`."""
    parser = _Parser(
        prog="fusion",
        description="Robot self-localization: Hough map matching and rule-based fusion.",
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback of a failure"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"fusion.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (the console script exits with it)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    run: Callable[[argparse.Namespace], int] = args.run
    try:
        return run(args)
    except InputError as exc:
        if args.debug:
            raise
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    except UsageError as exc:
        if args.debug:
            raise
        print(f"fusion {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("fusion: interrupted", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as exc:
        if args.debug:
            raise
        print(f"fusion: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
