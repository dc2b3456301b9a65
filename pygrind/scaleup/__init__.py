"""pygrind.scaleup: operating-condition sweeps and the scale-up of S (Lee 2022, §3.4.5-3.4.6).

* :mod:`.spec`       sweep files: parsing, validation, points, references, ``[cluster]`` options
* :mod:`.status`     a point's status from its run folder, the sweep folder and its sweep.json,
                     the sweep folder's lock, :class:`SweepResult`
* :mod:`.scheduler`  running the points on this machine, cores // procs_per_point at a time
* :mod:`.jobs`       SLURM: the job-array files, submission, the points' state from squeue/sacct
* :mod:`.cost`       what a sweep costs: work per point, measured throughput, projected wall time
* :mod:`.analysis`   S per point and material from energy.h5, relative S vs Austin, figures
* :mod:`.austin`     Austin's empirical relations, Eqs. (3.26)-(3.28), as functions
* CLI: `pygrind sweep` and `pygrind scaleup` (:mod:`pygrind.cli.sweep`)

Library entries (imported on first use)::

    from pygrind.scaleup import run_sweep, scaleup
    res = run_sweep("scripts/sweeps/phi.toml", "sweeps/phi", quick=True)   # -> SweepResult
    print(res.table)                                  # points, state, run folders, wall times
    up = scaleup("sweeps/phi")                        # -> ScaleupResult
    print(up.table); up.save(); up.plot("figures/")   # relative S with intervals vs Eqs. 3.26-3.28
"""
from __future__ import annotations

from .._lazy import lazy_exports

_LAZY = {
    "load_sweep": "pygrind.scaleup.spec", "parse_sweep": "pygrind.scaleup.spec", "SweepSpec": "pygrind.scaleup.spec",
    "run_sweep": "pygrind.scaleup.scheduler",
    "SweepResult": "pygrind.scaleup.status",
    "submit_sweep": "pygrind.scaleup.jobs", "sweep_status": "pygrind.scaleup.jobs", "emit_jobs": "pygrind.scaleup.jobs",
    "scaleup": "pygrind.scaleup.analysis", "ScaleupResult": "pygrind.scaleup.analysis",
}
__all__ = list(_LAZY)

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
