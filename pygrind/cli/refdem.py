"""CLI: `pygrind refdem [CONFIG.toml] [--set k=v ...] [--out DIR] [--max-steps N] [--settled DUMP]` - the
reference numpy DEM."""
from __future__ import annotations

import json
import time
from pathlib import Path

from ..config import load_config
from ..errors import UserError


def cmd_refdem(args) -> int:
    from ..refdem.run import run_refdem
    cfg = load_config(args.config, args.set)
    if args.max_steps is not None and args.max_steps < 1:
        raise UserError(f"--max-steps = {args.max_steps}; allowed [1, inf)")
    settled = None
    if args.settled:
        from ..refdem.run import particles_from_dump
        settled = particles_from_dump(args.settled)        # run_refdem checks its atom types
    out = Path(args.out) if args.out else Path("runs") / f"{cfg.name}-refdem-{time.strftime('%Y%m%d-%H%M%S')}"
    s = run_refdem(cfg, out, max_steps=args.max_steps, progress=False if args.no_progress else None,
                   settled=settled)
    print(f"run folder: {out}")
    print(f"status: {s['status']}; balls {s['n_balls']}, rocks {s['n_rocks']}; dt {s['dt_s']:.3g} s; "
          f"{s['n_steps']} steps in {s['wall_time_s']['run']:.0f} s "
          f"({s['particle_steps_per_s']:.3g} particle-steps/s)")
    if s.get("mean_power_W_after_stabilization") is not None:
        print(f"mean power draw after stabilization: {s['mean_power_W_after_stabilization']:.2f} W")
    print(f"collision events recorded: {s['n_events']} (energy.h5, exact dissipation)")
    if args.json:
        print(json.dumps(s, indent=2, default=float))
    return 0 if s["complete"] else 1


def register(sub) -> None:
    p = sub.add_parser("refdem", help="run the reduced pure-numpy reference DEM on one condition")
    from .run import add_config_args
    add_config_args(p)
    p.add_argument("--out", help="run folder (default runs/NAME-refdem-TIMESTAMP)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps (smoke runs)")
    p.add_argument("--settled", metavar="DUMP", help="start the rotation from this settled bed (the last "
                   "frame of a LIGGGHTS dump, e.g. a run's post/initial.dump) instead of inserting and settling")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.set_defaults(func=cmd_refdem)
