"""CLI: `pygrind grind [CONFIG.toml] [--set k=v ...] --out GRIND_DIR --until 0.1 --cycle-fraction 0.7`.

Runs (or resumes: the same command again) the in-DEM grinding cycles with the real
LIGGGHTS; GRIND_DIR/summary.json and GRIND_DIR/figures/ hold the results.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .rate import add_material_args, material_from_args
from ..config import load_config
from ..errors import UserError


def settings_from_args(a):
    from ..grind.cycle import GrindSettings
    if getattr(a, "energy_basis", "total") != "total" or getattr(a, "wall_share", None) is not None:
        raise UserError("--energy-basis and --wall-share re-allocate energies for `pygrind rate` and `replay`; "
                        "the grind decides breakage on the stored energies (energy.wall_share_rock, total basis)")
    return GrindSettings(until=a.until, cycle_fraction=a.cycle_fraction, seed=a.seed, x_min_mm=a.x_min,
                         progeny_family=a.progeny_family, progeny_method=a.progeny_method, fines=a.fines,
                         max_segments=a.max_segments, max_cycles=a.max_cycles,
                         material=material_from_args(a))


def cmd_grind(a) -> int:
    from ..grind.cycle import load_state, run_grind, write_summary
    out = Path(a.out) if a.out else None
    if a.report:
        if out is None or load_state(out) is None:
            raise UserError(f"--report needs --out pointing at a grind folder with state.json (got {a.out})")
        s = write_summary(out, load_state(out))
        _print(out, s)
        if a.compare:
            from ..grind.plots import compare_first_order
            states = {out.name: load_state(out)}
            for other in a.compare:
                st = load_state(Path(other))
                if st is None:
                    raise UserError(f"--compare {other}: no state.json there (not a grind folder)")
                states[Path(other).name] = st
            print(f"comparison: {compare_first_order(states, out / 'figures' / 'first_order_compare.png')}")
        return 0
    from . import profile_from_args
    cfg = load_config(a.config, a.set)
    out = out or Path("runs") / f"grind-{cfg.name}"
    st = run_grind(cfg, out, settings_from_args(a), log=lambda m: print(m, file=sys.stderr, flush=True),
                   stop_after_cycles=a.stop_after, profile=profile_from_args(a))
    s = json.loads((out / "summary.json").read_text())
    _print(out, s)
    return 0 if st.status == "complete" or a.stop_after else 1


def _print(out: Path, s: dict) -> None:
    fo = s.get("first_order", {})
    print(f"grind folder: {out}; status {s['status']}, {s['cycles_done']} cycles, grinding time "
          f"{s['t_grind_s']:.3f} s, top size at {s['w_top']:.3f} of its initial mass")
    mb = s["mass_balance"]
    print(f"mass balance: charge {mb['charge_kg']:.6g} kg = DEM {mb['dem_rock_kg']:.6g} + pending "
          f"{mb['pending_kg']:.3g} + fines {mb['fines_kg']:.6g}; worst regeneration error {mb['max_abs_rel_error']:.1e}")
    if "S_grind_per_min" in fo:
        line = f"first-order slope S = {fo['S_grind_per_min']:.4g} /min"
        if "S_basic_per_min" in fo:
            line += (f"; S from the basic energy data (cycle 1) = {fo['S_basic_per_min']:.4g} /min, "
                     f"ratio {fo['S_ratio_grind_over_basic']:.3f}")
        print(line)
    st = fo.get("straightness")
    if st:
        print(f"straightness: cycle ends deviate from the line by up to {fo['max_abs_z_cycle_ends']:.2f} sigma; "
              f"{fo['n_eff_top']:.0f} particles at one rate give up to {st['max_abs_z_95_first_order']:.2f} "
              f"(95 %), p = {st['p_value']:.3f}: {'straight' if st['straight'] else 'bent'} within their scatter")


def register(subparsers) -> None:
    p = subparsers.add_parser("grind", help="grinding in the DEM: breakage per collision, progeny regenerated "
                                            "in cycles of LIGGGHTS runs (resumable)")
    from .run import add_config_args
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
    from . import add_profile_args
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
