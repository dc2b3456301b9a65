"""CLI sub-command ``crosscheck``: LIGGGHTS against the reduced numpy DEM (pygrind.refdem.crosscheck)."""
from __future__ import annotations

from pathlib import Path

from .. import api
from ..refdem.crosscheck import CROSSCHECK_RANKS, DEFAULT_RECORD_S, QUICK_RECORD_S
from . import add_profile_args, as_flags, profile_from_args
from .run import add_config_args


def cmd_crosscheck(args) -> int:
    if args.from_dir:
        with as_flags(from_dir="--from"):
            print(api.crosscheck_from(args.from_dir).report())
        return 0
    out = args.out if args.out is not None else ("runs/crosscheck-quick" if args.quick else "runs/crosscheck")
    res = api.crosscheck(args.config, args.set, out, quick=args.quick, sequential=args.sequential,
                         profile=profile_from_args(args, n_ranks=CROSSCHECK_RANKS))
    print(res.report())
    w = res.result["wall_time_s"]
    print(f"wall time {w['crosscheck'] / 60:.1f} min (LIGGGHTS run {w['liggghts'] / 60:.1f} min, numpy DEM "
          f"{w['numpy'] / 60:.1f} min, {'side by side' if w['concurrent'] else 'one after the other'})")
    print(f"wrote {Path(out) / 'crosscheck.json'}, {res.result['figure']}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("crosscheck", help="run LIGGGHTS and the numpy reference DEM on a small condition "
                       "and compare power, charge angles, speeds, collision statistics and S, each ratio "
                       "with a 95 %% interval and a verdict")
    add_config_args(p, "condition TOML (default: base mill with a coarse feed; --set applies after)")
    p.add_argument("--out", help="folder for both runs and the table (default runs/crosscheck, "
                   "runs/crosscheck-quick with --quick)")
    p.add_argument("--quick", action="store_true", help=f"a {QUICK_RECORD_S:g} s record instead of "
                   f"{DEFAULT_RECORD_S:g} s: a smoke test (most rows come out inconclusive)")
    p.add_argument("--sequential", action="store_true", help="run the numpy DEM after LIGGGHTS instead of "
                   "beside its rotation (the default on a machine with 2 cores or more)")
    p.add_argument("--from", dest="from_dir", metavar="DIR", help="recompute the table from DIR/crosscheck.json "
                   "(its per-block values) without running either engine")
    add_profile_args(p, np_help=f"MPI ranks of the LIGGGHTS run (default {CROSSCHECK_RANKS})")
    p.set_defaults(func=cmd_crosscheck)
