"""Entry point of the ``ranger-est`` command.

Every module in this package other than ``main`` and ``common`` is a subcommand: it defines
``register(subparsers)``, which adds its parser and sets ``handler`` (a function taking the
parsed arguments and returning the exit code). Errors in the user's input (``ValueError``,
``OSError``, and a ``MemoryError`` from a run too long for the machine) are reported as one line
on stderr with exit code 2, never as a traceback.

Every subcommand takes ``--quiet``; otherwise ``args.progress`` is the
:class:`~.common.ProgressRenderer` the handler passes to the library's ``progress=`` parameters,
and numba's compile events of this process print the compile notice once.

``--plugin MODULE`` (before or after the subcommand, repeatable) imports a module that registers
estimators (:mod:`ranger_est.fusion.registry`) before the parser is built, so its estimators
appear in every command's help and run in every command, worker processes included.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import warnings

from .. import __version__
from ..errors import OutputExistsError, PluginWarning
from ..fusion import registry
from .common import add_plugin_option, add_quiet, compile_notices, progress_for

_NOT_COMMANDS = {"main", "common"}


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every subcommand module registered."""
    parser = argparse.ArgumentParser(
        prog="ranger-est",
        description="State estimation, sensor fusion and balance simulation for the Cornell Ranger.",
    )
    parser.add_argument("--version", action="version", version=f"ranger-est {__version__}")
    add_plugin_option(parser, dest="global_plugins")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    package = importlib.import_module(__package__)
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name in _NOT_COMMANDS:
            continue
        importlib.import_module(f"{__package__}.{info.name}").register(subparsers)
    _add_quiet_to_leaves(subparsers)
    return parser


def _add_quiet_to_leaves(subparsers: argparse._SubParsersAction) -> None:
    """``--quiet`` on every command that runs (not on a group such as ``dataset``)."""
    for parser in dict.fromkeys(subparsers.choices.values()):
        nested = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if nested:
            for group in nested:
                _add_quiet_to_leaves(group)
        else:
            add_quiet(parser)


def _plugins_named(argv: list[str]) -> list[str]:
    """The ``--plugin`` modules anywhere on the command line (before the full parser exists)."""
    pre = argparse.ArgumentParser(prog="ranger-est", add_help=False, allow_abbrev=False)
    pre.add_argument("--plugin", action="append", default=[])
    return pre.parse_known_args(argv)[0].plugin


def _load_plugins(modules: list[str]) -> None:
    """Load the plugins (and the installed ones); a broken installed plugin is one warning line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PluginWarning)
        registry.load_plugins(modules)
    for w in caught:
        if issubclass(w.category, PluginWarning):
            print(f"ranger-est: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        _load_plugins(_plugins_named(argv))
    except ValueError as exc:
        print(f"ranger-est: error: {exc}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    args.progress = progress_for(args)
    try:
        registry.load_plugins(args.global_plugins + getattr(args, "plugins", []))
        with compile_notices(args.progress):
            return int(args.handler(args) or 0)
    except OutputExistsError as exc:
        print(f"ranger-est {args.command}: error: {exc.cli_message()}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f"ranger-est {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # a run too long for this machine (numpy names the allocation)
        print(f"ranger-est {args.command}: error: out of memory: {exc}; ask for a shorter run",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ranger-est {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
