"""CLI sub-command ``liberate`` (registered in pygrind.cli.COMMAND_MODULES).

    pygrind liberate SPEC.toml [--out DIR] [--target-liberation 0.8] [--no-figures]

A thin layer over :func:`pygrind.liberation.batch.solve_liberation`.  Units at the interface: mm and
min (thesis Chapter 4).
"""
from __future__ import annotations

from ..liberation.batch import solve_liberation


def register(subparsers) -> None:
    q = subparsers.add_parser("liberate", help="coupled size-grade (liberation) model (Eq. 2.12, "
                              "Ch. 4): size-grade distributions, degree of liberation, targets")
    q.add_argument("spec", help="liberate spec TOML (mm, min)")
    q.add_argument("--out", default=None, help="output directory (default: <spec stem>_liberate/)")
    q.add_argument("--target-liberation", type=float, default=None,
                   help="degree of liberation to reach (overrides [target] liberation; default 0.8)")
    q.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    q.set_defaults(func=cmd_liberate)


def cmd_liberate(args) -> int:
    r = solve_liberation(args.spec, args.target_liberation)
    d = r.save(args.out, figures=not args.no_figures)
    print(r.report())
    print(f"outputs in {d}")
    return 0
