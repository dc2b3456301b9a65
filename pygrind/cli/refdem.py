"""CLI: `pygrind refdem [CONFIG.toml] [--set k=v ...] [--out DIR] [--max-steps N] [--settled DUMP]` - the
reference numpy DEM (pygrind.api.refdem)."""
from __future__ import annotations

from .. import api
from ..config import load_config
from . import as_flags
from .run import add_config_args, report_outcome


def cmd_refdem(args) -> int:
    with as_flags(max_steps="--max-steps"):
        folder = api.refdem(load_config(args.config, args.set), args.out, max_steps=args.max_steps,
                            progress=False if args.no_progress else None, settled=args.settled)
    s = folder.summary
    steps_s = s.engine["particle_steps_per_s"]
    print(f"run folder: {folder.path}")
    print(f"status: {s.status}; balls {s.counts['n_balls']}, rocks {s.counts['n_rocks']}; dt {s.dt_s:.3g} s; "
          f"{s.steps['total']} steps in {s.wall_time_s['run']:.0f} s ({steps_s:.3g} particle-steps/s)")
    return report_outcome(s, "exact dissipation", args.json)


def register(sub) -> None:
    p = sub.add_parser("refdem", help="run the reduced pure-numpy reference DEM on one condition")
    add_config_args(p)
    p.add_argument("--out", help="run folder (default runs/NAME-refdem-TIMESTAMP)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps (smoke runs)")
    p.add_argument("--settled", metavar="DUMP", help="start the rotation from this settled bed (the last "
                   "frame of a LIGGGHTS dump, e.g. a run's post/initial.dump) instead of inserting and settling")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.set_defaults(func=cmd_refdem)
