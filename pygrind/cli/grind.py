"""CLI: `pygrind grind [CONFIG.toml] [--set k=v ...] --out GRIND_DIR --until 0.1 --cycle-fraction 0.7`.

Runs (or resumes: the same command again) the in-DEM grinding cycles with the real
LIGGGHTS; GRIND_DIR/summary.json and GRIND_DIR/figures/ hold the results.
"""
from __future__ import annotations

import sys
from pathlib import Path

from .. import api
from ..config import load_config
from ..errors import UserError
from ..grind.cycle import GrindSettings
from ..runfolder import safe_subdir
from . import add_profile_args, profile_from_args
from .rate import add_material_args, material_from_args
from .run import add_config_args


def settings_from_args(a) -> GrindSettings:
    if getattr(a, "energy_basis", "total") != "total" or getattr(a, "wall_share", None) is not None:
        raise UserError("--energy-basis and --wall-share re-allocate energies for `pygrind rate` and `replay`; "
                        "the grind decides breakage on the stored energies (energy.wall_share_rock, total basis)")
    return GrindSettings(until=a.until, cycle_fraction=a.cycle_fraction, seed=a.seed, x_min_mm=a.x_min,
                         progeny_family=a.progeny_family, progeny_method=a.progeny_method, fines=a.fines,
                         max_segments=a.max_segments, max_cycles=a.max_cycles,
                         material=material_from_args(a))


def cmd_grind(a) -> int:
    if a.report:
        if a.out is None or not (Path(a.out) / "state.json").is_file():
            raise UserError(f"--report needs --out pointing at a grind folder with state.json (got {a.out})")
        res = api.open_grind(a.out)
        print(res.report())
        if a.compare:
            others = {Path(o).name: api.open_grind(o) for o in a.compare}
            print(f"comparison: {res.compare(others, safe_subdir(res.folder, 'figures'))[0]}")
        return 0
    cfg = load_config(a.config, a.set)
    res = api.grind(cfg, a.out, settings_from_args(a), stop_after=a.stop_after, profile=profile_from_args(a),
                    log=lambda m: print(m, file=sys.stderr, flush=True))
    print(res.report())
    return 0 if res.state.status == "complete" or a.stop_after else 1


def register(subparsers) -> None:
    p = subparsers.add_parser("grind", help="grinding in the DEM: breakage per collision, progeny regenerated "
                                            "in cycles of LIGGGHTS runs (resumable)")
    add_config_args(p)
    p.add_argument("--out", help="grind folder (default runs/grind-NAME); the same folder resumes")
    p.add_argument("--until", type=float, default=0.1,
                   help="stop when the top size holds this fraction of its initial mass (0, 1); default 0.1")
    p.add_argument("--cycle-fraction", type=float, default=0.7,
                   help="regenerate when the top mass falls to this fraction of its value at the cycle's "
                        "start (0, 1); 0.7 as §3.4.1, 0.8 for the shorter-cycle variant")
    p.add_argument("--seed", type=int, default=1, help="seed of the breakage random numbers (recorded)")
    p.add_argument("--x-min", type=float, default=1.72,
                   help="lower end of the finest DEM size class, mm (default 1.72, §3.3.2)")
    p.add_argument("--fines", choices=("keep", "remove"), default="keep",
                   help="progeny finer than --x-min: 'keep' them in the finest class, so the rock mass and U "
                        "stay those of the feed (default, §3.3.2), or 'remove' them from the DEM")
    p.add_argument("--progeny-method", choices=("BII", "BI"), default="BII",
                   help="cumulative breakage of the progeny from the t_n curve: Austin's BII form (default, "
                        "§3.3.2) or the plain renormalisation BI (pygrind.breakage.progeny)")
    p.add_argument("--progeny-family", choices=("rosin_rammler", "beta"), default="rosin_rammler",
                   help="t_n family of the progeny (pygrind.breakage.progeny)")
    p.add_argument("--max-segments", type=int, default=4, help="DEM runs per cycle before it ends anyway")
    p.add_argument("--max-cycles", type=int, default=60, help="safety limit on the number of cycles")
    p.add_argument("--stop-after", type=int, default=None, help="stop after this many cycles (resume later)")
    p.add_argument("--report", action="store_true", help="only rewrite summary.json and figures of --out")
    p.add_argument("--compare", nargs="+", metavar="GRIND_DIR", default=None,
                   help="with --report: also plot these grinds' first-order curves with --out's "
                        "(figures/first_order_compare.png, Fig. 3.9 style: 70 %% vs 80 %% cycles, M)")
    add_profile_args(p)
    add_material_args(p)
    p.set_defaults(func=cmd_grind)


def main(argv: list[str] | None = None) -> int:
    """`python -m pygrind.cli.grind grind ...`: the grind command on its own, with the same error
    handling as `pygrind`."""
    from . import main as cli_main
    return cli_main(argv, commands=[register])


if __name__ == "__main__":
    sys.exit(main())
