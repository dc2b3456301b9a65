"""CLI: `pygrind run [CONFIG.toml] [--set k=v ...] [--out DIR]`, `pygrind config --defaults`."""
from __future__ import annotations

import json
import sys

from .. import api
from ..config import dump_toml, load_config
from ..runfolder import wall_time_s
from . import add_profile_args, profile_from_args


def cmd_config(args) -> int:
    cfg = load_config(args.config, args.set)
    sys.stdout.write(dump_toml(cfg, comments=True))
    return 0


def cmd_run(args) -> int:
    folder = api.run(load_config(args.config, args.set), args.out, profile=profile_from_args(args),
                     overwrite=args.overwrite, force=args.force)
    s = folder.summary
    print(f"run folder: {folder.path}")
    print(f"status: {s.status}; balls {s.counts['n_balls_expected']}, rocks {s.counts['n_rocks_expected']}; "
          f"critical speed {s.critical_speed_rpm:.1f} rpm, running at {s.speed_rpm:.1f} rpm; dt {s.dt_s:.3g} s")
    d = s.durations_s
    print(f"settle {d['settle']:.2f} s, stabilization {d['stabilization']:.2f} s, recording {d['record']:.2f} s "
          f"(simulated); wall time {wall_time_s(s.to_dict()):.0f} s")
    return report_outcome(s, f"complete={s.energy['complete']}" if s.energy else "", args.json)


def report_outcome(s, energy_note: str, as_json: bool) -> int:
    """The closing lines of a run's report (power draw, events, the summary as JSON if asked) and the
    command's exit code: 0 if the run completed, else 1."""
    if s.mean_power_W_after_stabilization is not None:
        print(f"mean power draw after stabilization: {s.mean_power_W_after_stabilization:.1f} W")
    if s.energy:
        print(f"collision events recorded: {s.energy['events']} (energy.h5, {energy_note})")
    if as_json:
        print(json.dumps(s.to_dict(), indent=2, default=float))
    return 0 if s.complete else 1


def add_config_args(p, help_config: str = "operating condition TOML (default: the thesis base case)"):
    """The CONFIG positional and repeatable --set overrides every condition-taking command shares."""
    p.add_argument("config", nargs="?", help=help_config)
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one field, e.g. --set mill.speed_fraction=0.5 (repeatable)")


def register(sub) -> None:
    p = sub.add_parser("run", help="run the DEM (LIGGGHTS) on one operating condition")
    add_config_args(p)
    p.add_argument("--out", help="run folder (default runs/NAME-TIMESTAMP); one that holds anything is refused "
                   "unless --overwrite")
    p.add_argument("--overwrite", action="store_true",
                   help="clear pygrind's own outputs from --out first (a folder holding other files is still "
                        "refused; links are removed, never followed); a run cannot be resumed")
    p.add_argument("--force", action="store_true",
                   help="start even a condition beyond the size limits (particles, mesh triangles)")
    add_profile_args(p)
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("config", help="print the resolved configuration as commented TOML")
    add_config_args(p)
    p.add_argument("--defaults", action="store_true", help="print the built-in defaults (thesis base case)")
    p.set_defaults(func=cmd_config)
