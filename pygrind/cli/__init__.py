"""`pygrind` command line.  Each area registers its own sub-commands.

A command module defines ``register(subparsers)``, which adds its sub-parsers and sets ``func`` on
each; :data:`COMMAND_MODULES` lists the modules of `pygrind`.  :func:`build_parser` and :func:`main`
take any list of modules or register functions, so a module can also run its commands on their own
(``python -m pygrind.cli.grind grind ...``: ``main(argv, commands=[register])``).
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
import warnings
from typing import Callable, Iterable, Union

from ..errors import UserError
from ..validation import one_line

Registrar = Union[str, Callable[[argparse._SubParsersAction], None]]

COMMAND_MODULES = [
    "pygrind.cli.run",              # run, config
    "pygrind.cli.energy",           # energy
    "pygrind.cli.rate",             # rate, replay
    "pygrind.cli.kinetics",         # kinetics
    "pygrind.cli.liberate",         # liberate
    "pygrind.cli.refdem",           # refdem
    "pygrind.cli.crosscheck",       # crosscheck
    "pygrind.cli.grind",            # grind
    "pygrind.cli.sweep",            # sweep, scaleup
]


def build_parser(commands: Iterable[Registrar] = COMMAND_MODULES) -> argparse.ArgumentParser:
    """The `pygrind` parser with the sub-commands of ``commands``: module names (their ``register``
    is called) or register functions themselves."""
    p = argparse.ArgumentParser(prog="pygrind", description="Ball-mill grinding research toolkit "
                                "(DEM collision energies, breakage rates, size-grade liberation).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for c in commands:
        (importlib.import_module(c).register if isinstance(c, str) else c)(sub)
    return p


def add_profile_args(p, no_progress: bool = True, np_help: str | None = None) -> None:
    """The LIGGGHTS profile options every engine-running command shares: --np, --no-progress,
    --profile (pygrind.engine.profile: machine settings, never read from a condition file)."""
    p.add_argument("--np", type=int, metavar="N", help=np_help or "MPI ranks of LIGGGHTS (default: the "
                   "profile's n_ranks, 2; also PYGRIND_NP)")
    if no_progress:
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--profile", metavar="FILE", help="LIGGGHTS profile TOML ([liggghts] executable, launcher, "
                   "n_ranks, extractor_core, progress); default $PYGRIND_PROFILE, else "
                   "~/.config/pygrind/profile.toml if it exists")


def profile_from_args(a, **defaults):
    """The LIGGGHTS profile of parsed arguments: resolve_profile(--profile) with --np and
    --no-progress as explicit overrides; `defaults` apply where those were not given."""
    from ..config import ConfigError
    from ..engine.profile import MAX_RANKS, resolve_profile
    np_ = getattr(a, "np", None)
    if np_ is not None and not 1 <= np_ <= MAX_RANKS:
        raise ConfigError(f"--np = {np_}; allowed [1, {MAX_RANKS}]")
    over = dict(defaults)
    if np_ is not None:
        over["n_ranks"] = np_
    if getattr(a, "no_progress", False):
        over["progress"] = False
    return resolve_profile(getattr(a, "profile", None), **over)


@contextlib.contextmanager
def as_flags(**flags: str):
    """Within it, a pygrind error raised by a library call that names a parameter first (``n_times
    = 0 ...``) names the command-line option instead (``--n-times = 0 ...``): `flags` maps parameter
    names to options. The error keeps its type (and so its exit code)."""
    try:
        yield
    except UserError as e:
        msg = str(e)
        for name, flag in flags.items():
            if msg.startswith(f"{name} = ") or msg.startswith(f"{name}: "):
                raise type(e)(flag + msg[len(name):]) from None
        raise


def _format_warning(message, category, filename, lineno, line=None):
    from ..config import ConfigWarning
    if issubclass(category, ConfigWarning):
        return f"pygrind: warning: {message}\n"
    return _FORMAT_WARNING(message, category, filename, lineno, line)


_FORMAT_WARNING = warnings.formatwarning


def dispatch(parser: argparse.ArgumentParser, argv: list[str] | None = None,
             interrupted: str = "interrupted; everything written so far is kept") -> int:
    """Parse argv, run the chosen command; user errors become one-line messages and exit codes
    (2 bad input: a configuration, file, folder or argument to change; 1 the engine or the
    extractor failed; 130 interrupted). Shared by stand-alone entry points."""
    from ..config import ConfigError
    from ..errors import EngineError, ExtractError, UserError
    warnings.formatwarning = _format_warning
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        return _refusal(f"configuration error: {e}", 2)
    except KeyboardInterrupt:
        return _refusal(interrupted, 130)
    except (EngineError, ExtractError) as e:
        return _refusal(f"error: {e}", 1)
    except UserError as e:
        return _refusal(f"error: {e}", 2)
    except OSError as e:            # a file system refusal: permission, space, a file where a folder goes
        where = f": {e.filename}" if getattr(e, "filename", None) else ""
        return _refusal(f"error: {e.strerror or e}{where}", 2)


def _refusal(message: str, code: int) -> int:
    """Print message as one bounded line on stderr (pygrind.validation.one_line); returns code."""
    print(one_line(f"pygrind: {message}"), file=sys.stderr)
    return code


def main(argv: list[str] | None = None, commands: Iterable[Registrar] = COMMAND_MODULES,
         interrupted: str = "interrupted; everything written so far is kept") -> int:
    """Run `pygrind` (or only the sub-commands of ``commands``) on argv; returns the exit code."""
    return dispatch(build_parser(commands), argv, interrupted)


if __name__ == "__main__":
    sys.exit(main())
