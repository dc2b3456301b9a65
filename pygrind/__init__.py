"""pygrind: ball-mill grinding research toolkit (Lee 2022 thesis methods).

Library use (each call returns a result object; :mod:`pygrind.api` has the walk-through)::

    import pygrind
    run = pygrind.run(pygrind.MillConfig(), "runs/base")      # DEM -> RunFolder
    S = pygrind.rate(run, pygrind.Material(gamma_D=2.0))      # -> RateResult; S.table, S.plot()
    k = pygrind.solve_kinetics("examples/kinetics_feed.toml")  # -> KineticsResult
    lib = pygrind.solve_liberation("examples/liberate_concentrate.toml")   # -> LiberationResult

Folders show the architecture, lowest layer first (each imports only from those above it):
  config.py, quantities.py, geometry.py, contact_law.py   the condition, what follows from it, the law
  runfolder.py  a run folder's layout, lock, status and summary (RunSummary)
  engine/      LIGGGHTS adapter: mesh and deck (write), launch (execute), readers (read), results
  energy/      contact dumps -> per-particle collision-energy histories (energy.h5), energy books
  breakage/    breakage probability, Tavares-King weakening, t10/t_n progeny, rate of breakage S
  kinetics/    size-only batch grinding (Reid solution, BII, fitting)
  liberation/  coupled size-grade (Andrews-Mika / King) model, degree of liberation
  grind/       grinding in the DEM: breakage cycles on the particle bed
  refdem/      reduced pure-numpy DEM with the same contact law (cross-check)
  scaleup/     sweeps (local or SLURM) and Austin's empirical scale-up relations
  api.py       the library entry points and their result objects
  cli/         the `pygrind` commands, thin layers over api

The names below other than the configuration are imported when first used, so ``import pygrind``
(and every ``pygrind`` command's start) stays light.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from ._lazy import lazy_exports
from .config import ConfigError, MillConfig, load_config  # noqa: F401
from .errors import UserError  # noqa: F401

from ._version import __version__  # noqa: F401

_LAZY = {
    "run": "pygrind.api", "rate": "pygrind.api", "replay": "pygrind.api", "crosscheck": "pygrind.api",
    "open_grind": "pygrind.api", "run_sweep": "pygrind.api", "scale_up": "pygrind.api",
    "RunFolder": "pygrind.api", "RunReplay": "pygrind.api", "EnergyReport": "pygrind.api",
    "GrindResult": "pygrind.api", "CrosscheckResult": "pygrind.api", "SweepResult": "pygrind.api",
    "ScaleupResult": "pygrind.api", "RunSummary": "pygrind.runfolder",
    "RateResult": "pygrind.breakage.report",
    "Material": "pygrind.breakage.params",
    "Histories": "pygrind.breakage.histories",
    "solve_kinetics": "pygrind.kinetics.batch", "KineticsResult": "pygrind.kinetics.batch",
    "solve_liberation": "pygrind.liberation.batch", "LiberationResult": "pygrind.liberation.batch",
    "KineticsSpec": "pygrind.kinetics.spec", "LiberateSpec": "pygrind.liberation.spec",
    "load_kinetics_spec": "pygrind.kinetics.spec", "load_liberate_spec": "pygrind.liberation.spec",
    "LiggghtsProfile": "pygrind.engine.profile", "resolve_profile": "pygrind.engine.profile",
}

__all__ = ["MillConfig", "load_config", "ConfigError", "UserError", *_LAZY]


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())


if TYPE_CHECKING:   # for type checkers and editors: the same names, imported eagerly
    from .api import (CrosscheckResult, EnergyReport, GrindResult, RunFolder, RunReplay, ScaleupResult,  # noqa: F401
                      SweepResult, crosscheck, open_grind, rate, replay, run, run_sweep, scale_up)
    from .breakage.histories import Histories  # noqa: F401
    from .breakage.params import Material  # noqa: F401
    from .breakage.report import RateResult  # noqa: F401
    from .engine.profile import LiggghtsProfile, resolve_profile  # noqa: F401
    from .kinetics.batch import KineticsResult, solve_kinetics  # noqa: F401
    from .kinetics.spec import KineticsSpec, load_kinetics_spec  # noqa: F401
    from .liberation.batch import LiberationResult, solve_liberation  # noqa: F401
    from .liberation.spec import LiberateSpec, load_liberate_spec  # noqa: F401
    from .runfolder import RunSummary  # noqa: F401
