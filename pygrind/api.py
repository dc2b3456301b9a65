"""The library interface of pygrind, each entry point returning a result object::

    import pygrind
    cfg = pygrind.MillConfig().replace(name="demo", sim={"record_time_s": 2.0})
    run = pygrind.run(cfg, "runs/demo")                   # -> RunFolder (LIGGGHTS)
    S = pygrind.rate(run, pygrind.Material(gamma_D=2.0))  # -> RateResult
    print(S.table)                                        # one row per size class, 1/min
    S.save(); S.plot("figures/")                          # rate.json, first_order.png, survival.png
    k = pygrind.solve_kinetics("examples/kinetics_feed.toml")      # -> KineticsResult
    lib = pygrind.solve_liberation("examples/liberate_concentrate.toml", target=0.8)

The command line (``pygrind run|rate|kinetics|liberate``) is a thin layer over the same calls.
"""
from __future__ import annotations

from pathlib import Path

from .breakage.report import RateResult, analyse_rate
from .config import MillConfig, load_config
from .errors import UserError
from .runfolder import RunFolder

__all__ = ["run", "rate", "RunFolder", "RateResult"]


def run(condition, out=None, profile=None, overwrite: bool = False, force: bool = False) -> RunFolder:
    """Run the DEM (LIGGGHTS) on one condition and open the run folder it wrote.

    condition: a MillConfig or the path of a condition TOML; out: the run folder (default
    runs/NAME-TIMESTAMP), refused if it holds anything unless overwrite (pygrind's own outputs in
    it are removed first, :func:`pygrind.runfolder.claim_run_dir`); profile: how the engine is
    launched (ranks per stage); force: start a condition beyond the size limits
    (:func:`pygrind.engine.runner.check_size`).  A failed or interrupted run keeps its folder;
    the error propagates."""
    from .engine.runner import run_condition
    if isinstance(condition, (str, Path)):
        cfg = load_config(condition)
    elif isinstance(condition, MillConfig):
        cfg = condition
    else:
        raise UserError(f"condition: a MillConfig or the path of a condition TOML, not {type(condition).__name__}")
    return RunFolder(run_condition(cfg, out, profile=profile, overwrite=overwrite, force=force).run_dir)


def rate(source, material=None, classes=None, block_s=None, **kw) -> RateResult:
    """Specific rate of breakage S per size class of a run (RunFolder, run folder path, energy.h5
    path, EnergyData) or of collision Histories; see :func:`pygrind.breakage.report.analyse_rate`
    (keywords size_basis, energy_basis, wall_share)."""
    return analyse_rate(source, material, classes, block_s, **kw)
