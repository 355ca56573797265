"""What every sub-command of ``fusion`` shares: how its parser is added.

A command module's ``register(subparsers)`` calls :func:`add_command` with its name, its
entry ``run`` and the one line ``fusion --help`` lists it with; the command's description
(``fusion NAME --help``) is the docstring of ``run``, as click takes a command's help from
its function, so that the text a user reads and the text a reader of the code reads are
one. The errors of an entry become exit codes in :func:`fusion.cli.main`: an
:class:`~fusion.errors.InputError` or :class:`~fusion.errors.UsageError` gives 2.
"""

from __future__ import annotations

import argparse
import inspect
from collections.abc import Callable
from typing import Any

__all__ = ["Entry", "add_actions", "add_command"]

Entry = Callable[[argparse.Namespace], int]
"""A sub-command's entry: the parsed command line in, the exit code out."""


def add_command(sub: Any, name: str, run: Entry, help: str) -> argparse.ArgumentParser:
    """Add the parser of ``fusion NAME`` to the ``fusion`` sub-parsers ``sub``, or of an
    action ``fusion COMMAND NAME`` to a command's actions.

    Parameters
    ----------
    sub : argparse sub-parsers
        What :func:`fusion.cli.build_parser` hands every command's ``register``, or what
        :func:`add_actions` returns.
    name : str
        The sub-command's (or the action's) name.
    run : callable
        Its entry; its docstring is the command's description.
    help : str
        The line ``fusion --help`` lists the command with.

    Returns
    -------
    argparse.ArgumentParser
        The command's parser, for its options; parsing a command line sets ``run``.
    """
    description = inspect.getdoc(run)
    if not description:
        raise ValueError(f"the entry of fusion {name} needs a docstring (its description)")
    parser: argparse.ArgumentParser = sub.add_parser(name, help=help,
                                                     description=description)
    parser.set_defaults(run=run)
    return parser


def add_actions(parser: argparse.ArgumentParser, dest: str, metavar: str) -> Any:
    """The sub-parsers of a command made of actions (``fusion map build``), one of which
    a command line must name; the action's name goes to ``dest``. Their parsers are of
    ``parser``'s class, so they report bad usage as the command does."""
    actions = parser.add_subparsers(dest=dest, metavar=metavar)
    actions.required = True
    return actions
