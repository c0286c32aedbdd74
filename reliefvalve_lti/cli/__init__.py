"""The ``reliefvalve`` command line: a thin layer that parses and calls the library.

Every subcommand lives in a module of this package that exposes
``register(subparsers, common)``; ``main(argv=None) -> int`` returns the exit
status: 0 on success, 2 on bad input (one line on stderr, nothing on stdout).

Start-up: a command line that names a subcommand registers only the module that
defines it (:data:`COMMANDS`), and each handler imports the library modules it needs,
so ``reliefvalve poles`` loads neither the simulation nor the design studies.  A
command line without a known subcommand (``--help``, ``--version``, a typo) builds the
whole parser.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import warnings

from .. import __version__
from ..errors import ReliefValveError
from .common import check_outputs, common_parser

__all__ = ["main", "build_parser", "COMMANDS"]

MODULES = ("core", "frequency", "simulation", "design", "circuit", "calibration", "report", "explore")
"""The modules of this package that register subcommands, in the order of ``--help``."""

COMMANDS = {
    "params": "core", "operating-point": "core", "coefficients": "core", "poles": "core", "static": "core",
    "figures": "core",
    "loops": "frequency", "margins": "frequency", "condition": "frequency", "locus": "frequency",
    "simulate": "simulation",
    "sweep": "design", "map": "design", "uncertainty": "design", "recommend": "design", "hysteresis": "design",
    "circuit": "circuit", "fit": "calibration", "report": "report", "explore": "explore",
}
"""Subcommand -> the module of :data:`MODULES` that registers it (a test checks the table
against the registrations; a command missing here still works, through the whole parser)."""


class _Parser(argparse.ArgumentParser):
    """argparse with the toolkit's error convention: one line on stderr, status 2."""

    def error(self, message):
        raise _UsageError(f"{self.prog}: error: {message}")


class _UsageError(Exception):
    pass


def _modules(names=MODULES):
    return [importlib.import_module(f"{__name__}.{name}") for name in names]


def build_parser() -> argparse.ArgumentParser:
    """The whole ``reliefvalve`` parser, every subcommand registered."""
    return _build_parser(MODULES)


def _parser_for(argv) -> argparse.ArgumentParser:
    """The parser for one command line: only the module of its subcommand, if it names a known one."""
    command = argv[0] if argv else None
    return _build_parser((COMMANDS[command],) if command in COMMANDS else MODULES)


def _build_parser(modules) -> argparse.ArgumentParser:
    parser = _Parser(prog="reliefvalve",
                     description="Dynamics and stability of a pilot-operated relief valve with a dynamic "
                                 "pressure feedback orifice (Yin et al.): steady state, linearisation, "
                                 "frequency-domain analysis, nonlinear simulation, design exploration. "
                                 "SI units inside; values on the command line may carry units.")
    parser.add_argument("--version", action="version", version=f"reliefvalve_lti {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    common = common_parser()
    for mod in _modules(modules):
        mod.register(sub, common)
    return parser


def main(argv=None) -> int:
    """Run the CLI; return the exit status (0 ok, 2 bad input, 130 interrupted)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _parser_for(argv)
    try:
        args = parser.parse_args(argv)
    except _UsageError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help / --version
        return int(exc.code or 0)
    previous = _sigterm_as_interrupt()
    _SHOWN.clear()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _show_warning
            check_outputs(args)                   # every output file named, before anything runs
            if not getattr(args, "staged", True):   # a folder of results: each file lands when written
                return int(args.func(args) or 0)
            from ..export import staged_outputs
            with staged_outputs():                # a later output failing leaves none of the earlier
                return int(args.func(args) or 0)
    except ReliefValveError as exc:
        print(f"reliefvalve: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("reliefvalve: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _sigterm_as_interrupt():
    """Turn SIGTERM into KeyboardInterrupt so that an interrupted run cleans up its temporaries."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not in the main thread
        return None


_SHOWN: set = set()
"""Warnings printed by this command (each text once, whichever call raised it)."""


def _show_warning(message, category, filename, lineno, file=None, line=None):
    text = str(message)
    if text in _SHOWN:
        return
    _SHOWN.add(text)
    print(f"reliefvalve: warning: {text}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
