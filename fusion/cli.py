"""The ``fusion`` command line: the parser and the dispatch, nothing else.

Each sub-command lives in a module of :mod:`fusion.commands` with two functions:
``register(subparsers)`` adds its parser with :func:`fusion.commands.common.add_command`
(which sets ``run`` to its entry and takes the command's description from the entry's
docstring), and the entry ``run(args) -> int`` calls library functions and returns the
exit code. The library
functions do the work and can be called from Python without the CLI (as in evo).

Exit codes (the contract): 0 done; 2 bad usage or an invalid map, rule or config file
(the message names the file, the line and what is wrong); 1 any other failure; 3 for
``fusion locate`` when no pose can be found.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any

from fusion.errors import InputError, UsageError
from fusion.outputs import silence_stdout

__all__ = ["EXIT_FAILURE", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]

_NEGATIVE_VALUE = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?:,.*)?$")
"""A negative number, alone or first in a comma list (no option of the CLI looks so)."""

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

# Modules of fusion.commands, in the order their commands are listed in --help.
COMMANDS: tuple[str, ...] = (
    "run",
    "check",
    "calibrate",
    "explain",
    "locate",
    "simulate",
    "importcmd",
    "mapcmd",
    "vision",
    "compare",
    "export",
    "demo",
    "warmup",
)

COMMAND_NAMES: dict[str, str] = {m.removesuffix("cmd"): m for m in COMMANDS}
"""The sub-command each module of :data:`COMMANDS` adds (``fusion NAME``), so that a
command line imports only its own command's module (``fusion run`` needs none of the
others: 0.15 s of imports): a module's name, less a ``cmd`` suffix where the command's
name is a Python keyword or builtin (``importcmd``, ``mapcmd``). A test checks it against
what the modules register."""


class _Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and a one-line message on bad usage (as argparse does),
    but never a traceback; and a value that starts with a negative number is a value, not
    an option, also in a comma list (``--guess -1.2,3,0.5``; argparse alone knows only
    ``-1.2``)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_VALUE

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The full parser, with every sub-command of :data:`COMMANDS`; or, given the name of
    one sub-command (a key of :data:`COMMAND_NAMES` whose module is in ``COMMANDS``), the
    parser with that sub-command only, which parses its command lines the same way."""
    modules = COMMANDS
    if command is not None and COMMAND_NAMES.get(command) in COMMANDS:
        modules = (COMMAND_NAMES[command],)
    parser = _Parser(
        prog="fusion",
        description="Robot self-localization: Hough map matching and rule-based fusion.",
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback of a failure"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in modules:
        module = importlib.import_module(f"fusion.commands.{name}")
        module.register(sub)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The sub-command a command line names, when only that one's parser is needed: the
    first argument that is not an option (the main parser's options, ``--debug``, take no
    value). None when a help option comes first (``fusion --help`` lists every command) or
    there is no such argument: the full parser is needed for its help or its error."""
    for arg in argv:
        if arg == "--":
            return None
        if arg.startswith("-"):
            if arg == "-h" or (arg.startswith("--h") and "--help".startswith(arg)):
                return None
            continue
        return arg
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (the console script exits with it)."""
    if argv is None:
        argv = sys.argv[1:]
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    run: Callable[[argparse.Namespace], int] = args.run
    status: int | None = None
    try:
        status = run(args)
        sys.stdout.flush()  # here, so that a closed pipe is seen now (below)
        return status
    except BrokenPipeError:
        # the reader of stdout has gone (`fusion ... | head`): stop quietly, as head
        # users expect, with the status of the work when it was done (a command that
        # prints as it goes keeps its own: outputs.quiet_broken_pipe)
        silence_stdout()
        return EXIT_FAILURE if status is None else status
    except (InputError, UsageError) as exc:
        if args.debug:
            raise
        # an input error names its file already; a usage error names its command
        text = str(exc) if isinstance(exc, InputError) else f"fusion {args.command}: error: {exc}"
        print(text, file=sys.stderr)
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
