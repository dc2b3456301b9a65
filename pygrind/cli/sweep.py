"""CLI: `pygrind sweep SWEEP.toml ...` (run, submit, emit or report a sweep) and `pygrind scaleup SWEEP_DIR ...`.

Both are thin layers over the library: :func:`pygrind.scaleup.run_sweep`,
:func:`pygrind.scaleup.submit_sweep`, :func:`pygrind.scaleup.sweep_status` (-> SweepResult) and
:func:`pygrind.scaleup.scaleup` (-> ScaleupResult).  Also runnable on its own (the cluster jobs run
it): `python -m pygrind.cli.sweep sweep ...`.
"""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from ..errors import UserError


def cmd_sweep(a) -> int:
    from . import profile_from_args
    from ..scaleup import jobs, scheduler, spec as sp
    if a.status and Path(a.sweep).is_dir():
        return _print_status(jobs.sweep_status(a.sweep))
    spec = sp.load_sweep(a.sweep, quick=a.quick, base_overrides=sp.parse_set(a.set))
    profile = profile_from_args(a)       # validates --np, --profile and the environment up front
    if a.np is not None:
        spec = dataclasses.replace(spec, procs_per_point=a.np)
    if a.out == "":
        raise UserError("--out is empty; give a folder")
    out = Path(a.out) if a.out is not None else sp.default_sweep_dir(spec)
    if a.status:
        return _print_status(jobs.sweep_status(out))
    if a.list:
        for p in spec.points:
            print(f"{p.name:28s} reference {p.reference:28s} {json.dumps(p.overrides)}")
        return 0
    if a.emit_jobs:
        files = jobs.emit_jobs(spec, out, a.emit_jobs, profile_file=a.profile, launcher=a.launcher)
        print(f"{len(spec.points)} point commands: {files['commands']}")
        print(f"SLURM job array (not submitted): {files['sbatch']}")
        return 0
    if a.submit:
        res = jobs.submit_sweep(spec, out, profile_file=a.profile, launcher=a.launcher, only=a.only)
        sub = res.submitted or {}
        print(f"submitted job {sub['job_id']}: {len(sub['points'])} array task(s) ({', '.join(sub['points'].values())})"
              if sub.get("job_id") else "nothing to submit: every point is done, queued or running")
        return _print_status(res)
    res = scheduler.run_sweep(spec, out, cores=a.cores, only=a.only or None, progress=not a.no_progress,
                              launcher=a.launcher, profile=profile, log=print)
    for name, dest in res.moved.items():
        print(f"moved incomplete {name} to {dest}")
    print(f"ran {len(res.ran)} point(s)" + (f"; skipped (complete or running elsewhere): {', '.join(res.skipped)}"
                                            if res.skipped else ""))
    _print_status(res)
    return 0 if res.ok else 1


def _print_status(res) -> int:
    print(res.report())
    return 0


def cmd_scaleup(a) -> int:
    from ..scaleup.analysis import scaleup
    res = scaleup(a.sweep_dir, xE0=a.xE0, Eb=a.Eb, c=a.c, gamma_D=a.gammaD, reference_lifter_mm=a.reference_lifter)
    res.save(a.out, figures=not a.no_figures)
    print(json.dumps(res.to_dict(), indent=2, default=float) if a.json else res.report())
    return 0


def register(sub) -> None:
    p = sub.add_parser("sweep", help="run a sweep of operating conditions (one run folder per point), here or on SLURM")
    p.add_argument("sweep", metavar="SWEEP.toml", help="the sweep file (with --status also a sweep folder)")
    p.add_argument("--out", help="sweep folder (default sweeps/NAME, sweeps/NAME-quick with --quick)")
    p.add_argument("--quick", action="store_true", help="apply the sweep's [quick] overrides (short times)")
    p.add_argument("--cores", type=int, help="core budget (default: the sweep file's cores)")
    p.add_argument("--only", action="append", metavar="POINT", help="run only this point (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a field of the base condition of every point (repeatable)")
    p.add_argument("--launcher", help="LIGGGHTS launcher of the points, e.g. 'srun -n {n}' (default: the profile's)")
    from . import add_profile_args
    add_profile_args(p, no_progress=False, np_help="MPI ranks of each point (default: the sweep file's procs_per_point)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--submit", action="store_true", help="submit a SLURM array task per point not yet complete "
                   "(nor queued or running); docs/cluster.md")
    g.add_argument("--status", action="store_true", help="the points' state (queued, running, done, failed, "
                   "killed) from their run folders and squeue/sacct; run nothing")
    g.add_argument("--emit-jobs", metavar="DIR", help="write per-point commands and a SLURM job array; run nothing")
    g.add_argument("--list", action="store_true", help="list the points and their references; run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
    q = sub.add_parser("scaleup", help="S per sweep point and material, relative S vs Austin's relations")
    q.add_argument("sweep_dir", type=Path, metavar="SWEEP_DIR")
    q.add_argument("--xE0", type=float, nargs="+", help="xE0 values, J*mm/kg (default: the sweep's [analysis])")
    q.add_argument("--Eb", type=float, nargs="+", help="constant strengths E_b, J/kg (default: [analysis])")
    q.add_argument("--c", help="Eq. (3.26) coefficient: dry (1.2), wet (1.32) or a number")
    q.add_argument("--gammaD", type=float, default=None,
                   help="also S from the first-order slope with Tavares-King weakening (gamma_D)")
    q.add_argument("--reference-lifter", type=float, default=None,
                   help="lifter height (mm) whose reference point normalises S across lifters (default 12)")
    q.add_argument("--out", help="output folder (default SWEEP_DIR/scaleup)")
    q.add_argument("--no-figures", action="store_true")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_scaleup)


def main(argv=None) -> int:
    """Stand-alone entry (cluster jobs): the same error handling as `pygrind`."""
    from . import main as cli_main
    return cli_main(argv, commands=[register],
                    interrupted="interrupted; finished points are kept, unfinished ones re-run next time")


if __name__ == "__main__":
    sys.exit(main())
