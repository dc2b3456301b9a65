"""`pygrind` command line.  Each area registers its own sub-commands.

Command modules (each defines ``register(subparsers)`` and sets ``func`` on its parser):
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMAND_MODULES = [
    "pygrind.engine.commands",      # run, config
    "pygrind.energy.commands",      # energy
    "pygrind.breakage.commands",    # rate, replay
    "pygrind.kinetics.commands",    # kinetics, liberate
    "pygrind.refdem.commands",      # refdem
    "pygrind.refdem.crosscheck",    # crosscheck
    "pygrind.grind.commands",       # grind
    "pygrind.scaleup.commands",     # sweep, scaleup
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pygrind", description="Ball-mill grinding research toolkit "
                                "(DEM collision energies, breakage rates, size-grade liberation).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return p


def dispatch(parser: argparse.ArgumentParser, argv: list[str] | None = None,
             interrupted: str = "interrupted; everything written so far is kept") -> int:
    """Parse argv, run the chosen command; user errors become one-line messages and exit codes
    (2 configuration, 1 other error, 130 interrupted). Shared by stand-alone entry points."""
    from .config import ConfigError
    from .errors import UserError
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        print(f"pygrind: configuration error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pygrind: {interrupted}", file=sys.stderr)
        return 130
    except UserError as e:
        print(f"pygrind: error: {e}", file=sys.stderr)
        return 1


def main(argv: list[str] | None = None) -> int:
    return dispatch(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
