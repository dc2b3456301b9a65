"""CLI sub-commands ``kinetics`` and ``liberate`` (register in pygrind.cli.COMMAND_MODULES).

    pygrind kinetics SPEC.toml [--out DIR]
    pygrind liberate SPEC.toml [--out DIR] [--target-liberation 0.8]

Units at the interface: mm and min (thesis Chapter 4).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError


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


def _outdir(spec, out, suffix) -> Path:
    d = Path(out) if out else Path(spec).with_name(Path(spec).stem + suffix)
    d.mkdir(parents=True, exist_ok=True)
    return d


def _json(path: Path, obj) -> None:
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(json.dumps(obj, indent=2, default=float))
    tmp.replace(path)


# --------------------------------------------------------------------------
# kinetics
# --------------------------------------------------------------------------

def run_kinetics(spec_path, out=None, figures: bool = True) -> dict:
    from . import plots
    from .fit import fit_batch, fit_breakage_function
    from .model import (bii_estimate, breakage_matrix, cumulative_breakage, cumulative_passing,
                        passing_size, rate_reference_mm, representative_sizes_mm, solve_batch,
                        specific_rates)
    from .spec import load_kinetics_spec, load_size_data

    spec = load_kinetics_spec(spec_path)
    d = _outdir(spec_path, out, "_kinetics")
    x = spec.sieves_mm
    S = specific_rates(x, spec.rate)
    B = cumulative_breakage(x, spec.breakage)
    b = breakage_matrix(B)
    w = solve_batch(S, b, spec.feed, spec.times_min)
    P = cumulative_passing(w)
    n = x.size
    rows = pd.DataFrame({"time_min": np.repeat(spec.times_min, n),
                         "size_class": np.tile(np.arange(1, n + 1), spec.times_min.size),
                         "upper_sieve_mm": np.tile(x, spec.times_min.size),
                         "mass_fraction": w.ravel(), "cum_passing": P.ravel()})
    rows.to_csv(d / "size_distribution.csv", index=False)
    p80 = passing_size(x, w, 0.8)
    summary = {"units": "mm, min", "sieves_mm": x.tolist(), "S_per_min": S.tolist(),
               "conventions": {"rate_reference": spec.rate.reference,
                               "rate_reference_mm": rate_reference_mm(x, spec.rate),
                               "rate_class_size": spec.rate.class_size,
                               "rate_sizes_mm": representative_sizes_mm(x, spec.rate.class_size).tolist()},
               "B_col1": B[:, 0].tolist(), "times_min": spec.times_min.tolist(),
               "P80_mm": [None if not np.isfinite(v) else float(v) for v in p80],
               "mass_balance_max_error": float(np.abs(w.sum(1) - spec.feed.sum()).max())}
    measured = None
    if spec.data_csv is not None:
        tm, wm = load_size_data(spec.data_csv, n)
        measured = (tm, wm)
        pos = np.nonzero(tm > 0)[0]
        if pos.size == 0:
            raise UserError(f"{spec.data_csv}: needs at least one time > 0")
        k0 = int(np.nonzero(tm == 0)[0][0]) if np.any(tm == 0) else None
        w0 = wm[k0] if k0 is not None else spec.feed
        fitinfo: dict = {}
        if w0[0] > 0.999:  # single top-size feed: BII on the shortest time, Eq. (2.7)
            k1 = int(pos[np.argmin(tm[pos])])
            Bi1 = bii_estimate(w0, wm[k1])
            rel = x[1:] / x[1]
            brk0, se0 = fit_breakage_function(rel[1:], Bi1[1:])
            fitinfo["bii"] = {"time_min": float(tm[k1]), "B_i1": Bi1.tolist(), "rel_size": rel.tolist(),
                              "Eq2.8_fit": {"Phi": brk0.Phi, "gamma": brk0.gamma, "beta": brk0.beta},
                              "Eq2.8_stderr": se0.tolist()}
            if figures:
                Bf = brk0.Phi * rel ** brk0.gamma + (1 - brk0.Phi) * rel ** brk0.beta
                plots.fig_bii(rel, Bi1, Bf, d / "bii.png")
            guess_b = brk0
        else:
            guess_b = spec.breakage
        res = fit_batch(x, w0, tm, wm, spec.rate, guess_b, fit_mu=spec.fit_mu)
        fitinfo["least_squares"] = res.as_dict()
        _json(d / "fit.json", fitinfo)
        summary["fit"] = fitinfo["least_squares"]["parameters"]
    _json(d / "summary.json", summary)
    if figures:
        plots.fig_size_distributions(x, spec.times_min, w, d / "size_distributions.png", measured)
    return {"out": d, "summary": summary, "w": w}


def _conventions_line(c: dict) -> str:
    ref = (f"the top class ({c['rate_reference_mm']:.4g} mm)" if c["rate_reference"] == "top"
           else f"{c['rate_reference_mm']:g} mm")
    line = f"rate law: x0 = {ref}, x_i = {c['rate_class_size']} sieve of each class"
    if "liberation_class_size" in c:
        line += f"; d_p, d_p' = {c['liberation_class_size']} sieve"
    return line + " (docs/chapter4.md)"


def cmd_kinetics(args) -> int:
    r = run_kinetics(args.spec, args.out)
    s = r["summary"]
    print(_conventions_line(s["conventions"]))
    for t, p in zip(s["times_min"], s["P80_mm"]):
        print(f"t = {t:8.3f} min   P80 = {p if p is None else f'{p:.4f}'} mm")
    if "fit" in s:
        print("fit:", ", ".join(f"{k} = {v:.5g}" for k, v in s["fit"].items()))
    print(f"outputs in {r['out']}")
    return 0


# --------------------------------------------------------------------------
# liberate
# --------------------------------------------------------------------------

def build_feed(spec, texture=None):
    """Feed w0 ([j, k] or [m, j, k]) and its grade-class fractions from a LiberateSpec, for
    ``texture`` (default the spec's).  A "crushed" feed is broken to the representative size
    (``texture.class_size``) of the coarsest fed class."""
    from ..liberation.model import feed_grade_distribution, feed_state
    from .model import representative_sizes_mm
    tex = spec.texture if texture is None else texture
    top = int(np.argmax(spec.size_feed > 0))
    d_feed = float(representative_sizes_mm(spec.sieves_mm, tex.class_size)[top])
    fg = feed_grade_distribution(spec.grade_model, spec.feed_grade, d_feed, spec.parent_size_mm,
                                 tex, spec.grade_fractions)
    return feed_state(spec.size_feed, fg), fg


def build_liberation(spec):
    """Model and feed w0 ([j, k] or [m, j, k]) from a LiberateSpec."""
    from ..liberation.model import SizeGradeModel
    model = SizeGradeModel(spec.sieves_mm, spec.law, spec.texture)
    w0, fg = build_feed(spec)
    return model, w0, fg


def run_liberate(spec_path, out=None, target=None, figures: bool = True) -> dict:
    from ..liberation.grades import GRADE_REP
    from ..liberation.model import (degree_of_liberation, fit_texture, grade_distribution_by_size,
                                    mineral_mass, time_to_liberation)
    from . import plots
    from .model import passing_size, rate_reference_mm, representative_sizes_mm
    from .spec import load_grade_data, load_liberate_spec

    spec = load_liberate_spec(spec_path)
    if target is not None:
        spec.target_liberation = float(target)
    d = _outdir(spec_path, out, "_liberate")
    model, w0, fg = build_liberation(spec)
    t = spec.times_min
    w = model.solve(w0, t)                              # [t, j, k]
    n = model.n_sizes
    x = spec.sieves_mm
    L = degree_of_liberation(w)
    mass = w.sum((1, 2))
    mineral = mineral_mass(w)
    p80 = passing_size(x, w.sum(-1), spec.passing)
    nt, K = t.size, GRADE_REP.size
    pd.DataFrame({"time_min": np.repeat(t, n * K),
                  "size_class": np.tile(np.repeat(np.arange(1, n + 1), K), nt),
                  "upper_sieve_mm": np.tile(np.repeat(x, K), nt),
                  "grade_class": np.tile(np.arange(K), n * nt),
                  "grade": np.tile(GRADE_REP, n * nt),
                  "mass_fraction": w.ravel()}).to_csv(d / "size_grade.csv", index=False)
    pd.DataFrame({"time_min": t, "degree_of_liberation": L, "P_passing_mm": p80,
                  "total_mass": mass, "mineral_mass": mineral}).to_csv(d / "liberation.csv", index=False)
    res = time_to_liberation(model, w0, spec.target_liberation, spec.t_max_min,
                             fraction=spec.passing)
    summary = {
        "units": "mm, min",
        "sieves_mm": x.tolist(),
        "D_lib_mm": list(spec.texture.D_lib_mm), "D_lib_weights": spec.texture.w.tolist(),
        "delta0": spec.texture.delta0, "eta": spec.texture.eta,
        "grade_law": {"A_per_min": spec.law.A_per_min, "alpha": spec.law.alpha, "Phi": spec.law.Phi,
                      "gamma": spec.law.gamma, "beta": spec.law.beta},
        "conventions": {
            "rate_reference": spec.law.reference,
            "rate_reference_mm": rate_reference_mm(x, spec.law),
            "rate_class_size": spec.law.class_size,
            "rate_sizes_mm": representative_sizes_mm(x, spec.law.class_size).tolist(),
            "liberation_class_size": spec.texture.class_size,
            "liberation_sizes_mm": representative_sizes_mm(x, spec.texture.class_size).tolist(),
        },
        "feed": {"grade": spec.feed_grade, "grade_model": spec.grade_model,
                 "parent_size_mm": spec.parent_size_mm,
                 "grade_fractions": np.asarray(fg).tolist()},
        "target": {"liberation": res.target_liberation, "time_min": res.time_min,
                   "passing": spec.passing, "passing_size_mm": res.p80_mm},
        "conservation": {"mass_max_error": float(np.abs(mass - mass[0]).max()),
                         "mineral_max_error": float(np.abs(mineral - mineral[0]).max())},
    }
    if spec.grade_csv is not None:
        obs = load_grade_data(spec.grade_csv)

        def feed_for(tex):
            return build_feed(spec, tex)[0]

        lf = fit_texture(x, spec.law, spec.texture.D_lib_mm, spec.texture.weights, feed_for, obs,
                         guess=(spec.texture.delta0, spec.texture.eta),
                         class_size=spec.texture.class_size)
        summary["fit"] = {"delta0": lf.delta0, "eta": lf.eta, "stderr": list(lf.stderr),
                          "rss": lf.rss, "n_obs": lf.n_obs, "success": lf.success}
    if spec.mill:
        summary["mill"] = spec.mill
    _json(d / "summary.json", summary)
    if figures:
        wt = model.solve(w0, [res.time_min])[0]
        plots.fig_size_distributions(x, t[:: max(1, nt // 8)], w.sum(-1)[:: max(1, nt // 8)],
                                     d / "size_distributions.png")
        gd = grade_distribution_by_size(wt)
        idx = [j for j in range(0, n - 1, max(1, (n - 1) // 4))][:4]
        plots.fig_grade_by_size(x, gd, idx, d / "grade_by_size.png", res.time_min)
        mid = representative_sizes_mm(x, spec.texture.class_size)
        plots.fig_andrews_mika(spec.feed_grade, float(mid[0]), spec.texture.D_lib_mm,
                               spec.texture.delta0, d / "andrews_mika.png", float(mid[-1]))
        plots.fig_liberation(t, L, x, wt.sum(-1), res, d / "liberation.png")
    return {"out": d, "summary": summary, "w": w, "L": L, "target": res}


def cmd_liberate(args) -> int:
    r = run_liberate(args.spec, args.out, args.target_liberation, figures=not args.no_figures)
    tg = r["target"]
    print(_conventions_line(r["summary"]["conventions"]))
    print(f"time to {tg.target_liberation:.0%} liberation: {tg.time_min:.2f} min; "
          f"P{round(r['summary']['target']['passing'] * 100)} then: {tg.p80_mm:.4f} mm")
    if "fit" in r["summary"]:
        f = r["summary"]["fit"]
        print(f"fit: delta0 = {f['delta0']:.4g} +- {f['stderr'][0]:.2g}, "
              f"eta = {f['eta']:.4g} +- {f['stderr'][1]:.2g}")
    print(f"outputs in {r['out']}")
    return 0
