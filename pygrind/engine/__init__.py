"""The LIGGGHTS adapter, in three pieces as ASE's file-IO calculators: writing the input (mesh, deck),
executing the engine (runner, with a LiggghtsProfile of machine settings), reading the results
(results, dumpfiles, logparse: pure parsers that need no engine).

Exported (imported on first use): LiggghtsProfile, resolve_profile, prepare_run, run_condition,
RunResult, build_deck.
"""
from __future__ import annotations

from .._lazy import lazy_exports

_LAZY = {"LiggghtsProfile": "pygrind.engine.profile", "resolve_profile": "pygrind.engine.profile",
         "prepare_run": "pygrind.engine.runner", "run_condition": "pygrind.engine.runner",
         "RunResult": "pygrind.engine.runner", "build_deck": "pygrind.engine.deck"}
__all__ = list(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
