"""CLI sub-commands ``kinetics`` and ``liberate`` (register in pygrind.cli.COMMAND_MODULES).

    pygrind kinetics SPEC.toml [--out DIR]
    pygrind liberate SPEC.toml [--out DIR] [--target-liberation 0.8]

Thin layers over :func:`pygrind.kinetics.batch.solve_kinetics` and
:func:`pygrind.liberation.batch.solve_liberation`.  Units at the interface: mm and min (thesis
Chapter 4).
"""
from __future__ import annotations

from ..liberation.batch import solve_liberation
from ..kinetics.batch import solve_kinetics


def register(subparsers) -> None:
    p = subparsers.add_parser("kinetics", help="size-only batch grinding (Eqs. 2.3-2.11): solve, "
                              "optionally fit BII + least squares to measured data")
    p.add_argument("spec", help="kinetics spec TOML (mm, min)")
    p.add_argument("--out", default=None, help="output directory (default: <spec stem>_kinetics/)")
    p.set_defaults(func=cmd_kinetics)

    q = subparsers.add_parser("liberate", help="coupled size-grade (liberation) model (Eq. 2.12, "
                              "Ch. 4): size-grade distributions, degree of liberation, targets")
    q.add_argument("spec", help="liberate spec TOML (mm, min)")
    q.add_argument("--out", default=None, help="output directory (default: <spec stem>_liberate/)")
    q.add_argument("--target-liberation", type=float, default=None,
                   help="degree of liberation to reach (overrides [target] liberation; default 0.8)")
    q.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    q.set_defaults(func=cmd_liberate)


def run_kinetics(spec, out=None, figures: bool = True) -> dict:
    """solve_kinetics(spec) saved into ``out``; returns {"out", "summary", "w", "result"}."""
    r = solve_kinetics(spec)
    return {"out": r.save(out, figures), "summary": r.summary, "w": r.w, "result": r}


def run_liberate(spec, out=None, target=None, figures: bool = True) -> dict:
    """solve_liberation(spec, target) saved into ``out``; returns {"out", "summary", "w", "L",
    "target", "result"}."""
    r = solve_liberation(spec, target)
    return {"out": r.save(out, figures), "summary": r.summary, "w": r.w, "L": r.L, "target": r.target,
            "result": r}


def cmd_kinetics(args) -> int:
    r = solve_kinetics(args.spec)
    d = r.save(args.out)
    print(r.report())
    print(f"outputs in {d}")
    return 0


def cmd_liberate(args) -> int:
    r = solve_liberation(args.spec, args.target_liberation)
    d = r.save(args.out, figures=not args.no_figures)
    print(r.report())
    print(f"outputs in {d}")
    return 0
