"""CLI sub-command ``kinetics`` (registered in pygrind.cli.COMMAND_MODULES).

    pygrind kinetics SPEC.toml [--out DIR] [--no-figures]

A thin layer over :func:`pygrind.kinetics.batch.solve_kinetics`.  Units at the interface: mm and min
(thesis Chapter 4).
"""
from __future__ import annotations

from ..kinetics.batch import solve_kinetics


def register(subparsers) -> None:
    p = subparsers.add_parser("kinetics", help="size-only batch grinding (Eqs. 2.3-2.11): solve, "
                              "optionally fit BII + least squares to measured data")
    p.add_argument("spec", help="kinetics spec TOML (mm, min)")
    p.add_argument("--out", default=None, help="output directory (default: <spec stem>_kinetics/)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=cmd_kinetics)


def cmd_kinetics(args) -> int:
    r = solve_kinetics(args.spec)
    d = r.save(args.out, figures=not args.no_figures)
    print(r.report())
    print(f"outputs in {d}")
    return 0
