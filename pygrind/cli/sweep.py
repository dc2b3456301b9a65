"""CLI: `pygrind sweep SWEEP.toml ...` (run or emit a sweep) and `pygrind scaleup SWEEP_DIR ...`.

Also runnable on its own (used by the emitted cluster jobs): `python -m pygrind.cli.sweep sweep ...`.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def cmd_sweep(a) -> int:
    import dataclasses

    from . import profile_from_args
    from ..scaleup.sweep import default_sweep_dir, emit_jobs, load_sweep, parse_set, run_sweep
    spec = load_sweep(a.sweep, quick=a.quick, base_overrides=parse_set(a.set))
    profile = profile_from_args(a)       # validates --np, --profile and the environment up front
    if a.np is not None:
        spec = dataclasses.replace(spec, procs_per_point=a.np)
    out = Path(a.out) if a.out else default_sweep_dir(spec)
    if a.list:
        for p in spec.points:
            print(f"{p.name:28s} reference {p.reference:28s} {json.dumps(p.overrides)}")
        return 0
    if a.emit_jobs:
        files = emit_jobs(spec, out, a.emit_jobs, profile_file=a.profile)
        print(f"{len(spec.points)} point commands: {files['commands']}")
        print(f"SLURM job array (not submitted): {files['sbatch']}")
        return 0
    res = run_sweep(spec, out, cores=a.cores, only=a.only or None, progress=not a.no_progress,
                    launcher=a.launcher, profile=profile)
    print(f"sweep folder: {res.sweep_dir}")
    if res.skipped:
        print(f"skipped (already complete or running elsewhere): {', '.join(res.skipped)}")
    for name, dest in res.moved.items():
        print(f"moved incomplete {name} to {dest}")
    bad = {k: v for k, v in res.status.items() if v != "complete"}
    print(f"ran {len(res.ran)} point(s); status: " +
          ", ".join(f"{k} {v}" for k, v in sorted(res.doc.get("counts", {}).items())))
    for k, v in bad.items():
        err = next((p.get("error") for p in res.doc["points"] if p["name"] == k), None)
        print(f"  {k}: {v}" + (f" ({err})" if err else ""))
    return 0 if not bad else 1


def cmd_scaleup(a) -> int:
    from ..errors import UserError
    from ..scaleup.analysis import analyse_sweep
    try:
        res = analyse_sweep(a.sweep_dir, xE0=a.xE0, Eb=a.Eb, c=a.c, gamma_D=a.gammaD, out_dir=a.out,
                            reference_lifter_mm=a.reference_lifter, figures=not a.no_figures)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:     # a damaged sweep.json or point summary
        raise UserError(f"{a.sweep_dir}: a sweep file is not valid JSON ({e}); `pygrind sweep` rewrites "
                        f"sweep.json from the point folders") from None
    if a.json:
        print(json.dumps(res.summary(), indent=2, default=float))
    else:
        print(res.report())
    return 0


def register(sub) -> None:
    p = sub.add_parser("sweep", help="run a sweep of operating conditions (one run folder per point)")
    p.add_argument("sweep", metavar="SWEEP.toml")
    p.add_argument("--out", help="sweep folder (default sweeps/NAME, sweeps/NAME-quick with --quick)")
    p.add_argument("--quick", action="store_true", help="apply the sweep's [quick] overrides (short times)")
    p.add_argument("--cores", type=int, help="core budget (default: the sweep file's cores)")
    p.add_argument("--only", action="append", metavar="POINT", help="run only this point (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a field of the base condition of every point (repeatable)")
    p.add_argument("--launcher", help="LIGGGHTS launcher of the points, e.g. 'srun -n {n}' (default: the profile's)")
    from . import add_profile_args
    add_profile_args(p, no_progress=False, np_help="MPI ranks of each point (default: the sweep file's procs_per_point)")
    p.add_argument("--emit-jobs", metavar="DIR", help="write per-point commands and a SLURM job array; run nothing")
    p.add_argument("--list", action="store_true", help="list the points and their references; run nothing")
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
