"""The LIGGGHTS adapter, in three pieces as ASE's file-IO calculators: writing the input (frame,
mesh, deck, dumps), executing the engine (launch, runner, with a LiggghtsProfile of machine
settings), reading the results (readers, dumpfiles, logparse: pure parsers that need no engine;
results: collect and record). plots draws a run folder's figures.

Exported (imported on first use): LiggghtsProfile, resolve_profile, PreparedRun, prepare_run,
run_condition, build_deck.
"""
from __future__ import annotations

from .._lazy import lazy_exports

_LAZY = {"LiggghtsProfile": "pygrind.engine.profile", "resolve_profile": "pygrind.engine.profile",
         "PreparedRun": "pygrind.engine.runner", "prepare_run": "pygrind.engine.runner",
         "run_condition": "pygrind.engine.runner", "build_deck": "pygrind.engine.deck"}
__all__ = list(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
