"""CLI: `pygrind rate RUN_DIR ...` and `pygrind replay RUN_DIR --seed N`.

Both read RUN_DIR/energy.h5 (never modify it) and write into RUN_DIR/analysis/.  `rate` is a thin
layer over :func:`pygrind.breakage.report.analyse_rate`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .. import api
from ..breakage.params import Material
from ..breakage.report import analysis_dir
from ..errors import UserError
from ..runfolder import safe_subdir
from . import as_flags

#: gamma_D of the command line when none is given: weakening on, as Fig. 3.10 (a Material's own
#: default is None, no weakening)
CLI_GAMMA_D = 2.0

#: command-line flag (its dest is the flag without dashes), Material field, help; the default shown
#: is the field's default, and an omitted flag leaves the field at it
MATERIAL_FLAGS = (
    ("--xE0", "xE0_Jmm_per_kg", "size x threshold energy, J*mm/kg (E_0 = xE0/x)"),
    ("--Eb", "Eb_J_per_kg", "constant strength E_b, J/kg"),
    ("--Einf", "Einf_J_per_kg", "E_inf of Eq. (3.8), J/kg (selects Eq. 3.8)"),
    ("--x0f", "x0f_mm", "x_0f of Eq. (3.8), mm"),
    ("--chi", "chi", "chi of Eq. (3.8)"),
    ("--M", "M", "maximum t10 of Eq. (3.13), (0, 1]"),
    ("--emin", "e_min_J_per_kg", "ignore events below this energy, J/kg (§3.4.4)"),
)
SIZE_STRENGTH_FLAGS = ("Einf", "x0f", "chi")     # any of them selects the strength of Eq. (3.8)


def add_material_args(p: argparse.ArgumentParser) -> None:
    """The material options of `rate`, `replay` and `grind`, defaults from :class:`Material`."""
    d = Material()
    g = p.add_argument_group(f"material (defaults: thesis §3.4.1, xE0 = {d.xE0_Jmm_per_kg:g} J*mm/kg, "
                             f"E_b = {d.Eb_J_per_kg:g} J/kg)")
    for flag, name, text in MATERIAL_FLAGS:
        g.add_argument(flag, type=float, default=None, help=f"{text} (default {getattr(d, name):g})")
    g.add_argument("--gammaD", type=float, default=CLI_GAMMA_D,
                   help="Tavares-King damage constant gamma_D (default %(default)g, as Fig. 3.10); "
                        "0 or negative is rejected, use --no-weakening to switch it off")
    g.add_argument("--no-weakening", action="store_true", help="only the results without weakening")
    g.add_argument("--size-basis", choices=("particle", "class"), default="particle",
                   help="x in E_0 = xE0/x and E_b(x): each rock's diameter or its class's upper sieve")
    g.add_argument("--energy-basis", choices=("total", "normal"), default="total",
                   help="collision energy: normal damping + tangential dissipation (default, §3.3), or the "
                        "normal damping work of Eq. (3.4) alone (docs/rate.md)")
    g.add_argument("--wall-share", type=float, default=None,
                   help="fraction of a rock-wall contact's dissipation given to the rock, [0, 1] (default: "
                        "as extracted, energy.wall_share_rock = 1; 0 leaves wall contacts out)")


def material_from_args(a) -> Material:
    size = any(getattr(a, k) is not None for k in SIZE_STRENGTH_FLAGS)
    if size and a.Eb is not None:
        raise UserError("--Eb (constant strength) and --Einf/--x0f/--chi (Eq. 3.8) exclude each other")
    kw = {name: getattr(a, flag[2:]) for flag, name, _ in MATERIAL_FLAGS if getattr(a, flag[2:]) is not None}
    return Material(strength="size" if size else "constant", gamma_D=None if a.no_weakening else a.gammaD, **kw)


def cmd_rate(a) -> int:
    if a.block_s is not None and not math.isfinite(a.block_s):
        raise UserError(f"--block-s = {a.block_s}; allowed a finite length in s (0, T/3]")
    safe_subdir(a.run_dir.parent if a.run_dir.is_file() else a.run_dir, "analysis", create=False)
    res = api.rate(a.run_dir, material_from_args(a), None if a.size_class is None else [a.size_class],
                   a.block_s, size_basis=a.size_basis, energy_basis=a.energy_basis, wall_share=a.wall_share)
    if res.warning:
        print(f"warning: {a.run_dir}: {res.warning}", file=sys.stderr)
    path = res.save(analysis_dir(a.run_dir))
    if res.replaced_tag is not None and res.replaced_tag != res.tag:
        print(f"note: {path} held another analysis (kept as rate-{res.replaced_tag}.json); it now holds "
              f"this one (rate-{res.tag}.json)", file=sys.stderr)
    if a.json:
        print(json.dumps({k: v for k, v in res.to_dict().items() if k != "curves"}, indent=2))
    else:
        print(res.report())
        print(f"wrote {path.with_name(f'rate-{res.tag}.json')} and, as the latest analysis, {path}, "
              + ", ".join(res.figures))
    return 0


def cmd_replay(a) -> int:
    with as_flags(n_times="--n-times", seed="--seed"):
        rep = api.replay(a.run_dir, material_from_args(a), a.seed, a.size_class, a.n_times,
                         energy_basis=a.energy_basis, wall_share=a.wall_share, size_basis=a.size_basis)
    js, png = rep.save(analysis_dir(a.run_dir))
    if a.json:
        print(json.dumps({**rep.to_dict(), "figure": str(png)}, indent=2))
    else:
        print(rep.report())
        print(f"wrote {js}, {png}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("rate", help="specific rate of breakage S per size class from energy.h5")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    add_material_args(p)
    p.add_argument("--class", dest="size_class", type=int, default=None, help="only this size class")
    p.add_argument("--block-s", type=float, default=None,
                   help="time-block length of the headline's interval, s (default: one drum revolution, "
                        "at least 4 blocks; at most T/3)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_rate)
    q = subparsers.add_parser("replay", help="seeded stochastic breakage replay of the energy histories")
    q.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    q.add_argument("--seed", type=int, required=True)
    q.add_argument("--class", dest="size_class", type=int, default=0, help="size class to replay (0 = top)")
    q.add_argument("--n-times", type=int, default=201, help="points of the time grid")
    add_material_args(q)
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_replay)
