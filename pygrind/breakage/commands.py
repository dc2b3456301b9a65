"""CLI: `pygrind rate RUN_DIR ...` and `pygrind replay RUN_DIR --seed N`.

Both read RUN_DIR/energy.h5 (never modify it) and write into RUN_DIR/analysis/.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import UserError
from .histories import histories_from_energy, load_histories, load_run_energy
from .params import Material


def _add_material_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("material (defaults: thesis §3.4.1, xE0 = 2 J*mm/kg, E_b = 8.1 J/kg)")
    g.add_argument("--xE0", type=float, default=2.0, help="size x threshold energy, J*mm/kg (E_0 = xE0/x)")
    g.add_argument("--Eb", type=float, default=None, help="constant strength E_b, J/kg (default 8.1)")
    g.add_argument("--Einf", type=float, default=None, help="E_inf of Eq. (3.8), J/kg (selects Eq. 3.8)")
    g.add_argument("--x0f", type=float, default=None, help="x_0f of Eq. (3.8), mm (default 50)")
    g.add_argument("--chi", type=float, default=None, help="chi of Eq. (3.8) (default 0.6)")
    g.add_argument("--gammaD", type=float, default=2.0,
                   help="Tavares-King damage constant gamma_D (default 2, as Fig. 3.10); "
                        "0 or negative is rejected, use --no-weakening to switch it off")
    g.add_argument("--no-weakening", action="store_true", help="only the results without weakening")
    g.add_argument("--M", type=float, default=0.5, help="maximum t10 of Eq. (3.13), (0, 1]")
    g.add_argument("--emin", type=float, default=0.1, help="ignore events below this energy, J/kg (§3.4.4)")
    g.add_argument("--size-basis", choices=("particle", "class"), default="particle",
                   help="x in E_0 = xE0/x and E_b(x): each rock's diameter or its class's upper sieve")
    g.add_argument("--energy-basis", choices=("total", "normal"), default="total",
                   help="collision energy: normal damping + tangential dissipation (default, §3.3), or the "
                        "normal damping work of Eq. (3.4) alone (docs/rate.md)")
    g.add_argument("--wall-share", type=float, default=None,
                   help="fraction of a rock-wall contact's dissipation given to the rock, [0, 1] (default: "
                        "as extracted, energy.wall_share_rock = 1; 0 leaves wall contacts out)")


def material_from_args(a) -> Material:
    size = any(v is not None for v in (a.Einf, a.x0f, a.chi))
    if size and a.Eb is not None:
        raise UserError("--Eb (constant strength) and --Einf/--x0f/--chi (Eq. 3.8) exclude each other")
    kw = dict(xE0_Jmm_per_kg=a.xE0, M=a.M, e_min_J_per_kg=a.emin,
              gamma_D=None if a.no_weakening else a.gammaD)
    if size:
        kw.update(strength="size", Einf_J_per_kg=2.0 if a.Einf is None else a.Einf,
                  x0f_mm=50.0 if a.x0f is None else a.x0f, chi=0.6 if a.chi is None else a.chi)
    else:
        kw.update(strength="constant", Eb_J_per_kg=8.1 if a.Eb is None else a.Eb)
    return Material(**kw)


def _analysis_dir(run_dir: Path) -> Path:
    """RUN_DIR/analysis (RUN_DIR may also be given as its energy.h5 file)."""
    run_dir = Path(run_dir)
    d = (run_dir.parent if run_dir.is_file() else run_dir) / "analysis"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _plots(rates, out: Path, heads=None) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    fig, ax = plt.subplots(figsize=(5.5, 4))
    fig2, ax2 = plt.subplots(figsize=(5.5, 4))
    for r in rates:
        tm = r.t_s / 60
        lab = f"class {r.size_class} ({r.size_mm:.3g} mm)"
        l, = ax.semilogy(tm, r.E_S, label=f"{lab}, window repeated, no weakening, S = {r.S_slope:.3g}/min")
        ax.semilogy(tm, np.exp(-r.S_eq320 * tm), lw=0.8, color=l.get_color(), alpha=0.5,
                    label=f"exp(-S t), S = {r.S_eq320:.3g}/min (Eq. 3.20, window extrapolated)")
        ax2.plot(tm, r.E_S, color=l.get_color(), label=f"{lab}, no weakening")
        if r.E_S_weak is not None:
            ax.semilogy(tm, r.E_S_weak, "--", color=l.get_color(),
                        label=f"{lab}, window repeated, weakening, S = {r.S_slope_weak:.3g}/min")
            ax2.plot(tm, r.E_S_weak, "--", color=l.get_color(), label=f"{lab}, weakening (per collision)")
        if r.E_S_weak_cum is not None:
            ax2.plot(tm, r.E_S_weak_cum, ":", color=l.get_color(), label=f"{lab}, weakening (Eqs. 3.14-3.17)")
    for r in heads or []:
        v, cv = r["no_weakening"], r["no_weakening_curve"]
        tm = np.asarray(cv["t_s"]) / 60
        ax.semilogy(tm, cv["E_S"], "k", lw=2.0,
                    label=f"class {r['size_class']}: real record (headline), S = {v['S_per_min']:.3g} "
                          f"[{v['ci95_per_min'][0]:.3g}, {v['ci95_per_min'][1]:.3g}]/min")
        if "weakening_curve" in r:
            ax.semilogy(np.asarray(r["weakening_curve"]["t_s"]) / 60, r["weakening_curve"]["E_S"], "k--", lw=2.0,
                        label=f"real record with weakening, S = {r['weakening']['S_per_min']:.3g}/min")
    ax.set_xlabel("grinding time (min)")
    ax.set_ylabel("w1(t) / w1(0)")
    ax.set_title("First-order plot (Eq. 2.2)")
    ax.legend(fontsize=7)
    ax2.set_xlabel("grinding time (min)")
    ax2.set_ylabel("expected remaining top-size fraction E_S(t)")
    ax2.axhline(0.1, color="0.6", lw=0.8)
    ax2.legend(fontsize=7)
    for f, name in ((fig, "first_order.png"), (fig2, "survival.png")):
        f.tight_layout()
        f.savefig(out / name, dpi=120)
        plt.close(f)
        files.append(str(out / name))
    return files


def headline_rates(h, mat, classes, size_basis: str, block_s: float | None) -> list[dict]:
    """Headline S (pygrind.breakage.direct) per class, without and (if set) with weakening."""
    import warnings

    from .direct import ConvergenceWarning, headline_rate
    if block_s is not None and not (block_s > 0 and 3 * block_s <= h.T_rec_s):
        raise UserError(f"--block-s = {block_s}; allowed (0, T/3] = (0, {h.T_rec_s / 3:.4g}] s for this "
                        f"{h.T_rec_s:.4g} s record")
    rows = []
    for c in classes:
        hc = h.of_class(int(c))
        row = {"size_class": int(c), "size_mm": float(hc.class_size_mm(c))}
        for key, m in (("no_weakening", mat.replace(gamma_D=None)), ("weakening", mat if mat.weakening else None)):
            if m is None:
                continue
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ConvergenceWarning)
                hr = headline_rate(hc, m, block_s=block_s, size_basis=size_basis)
            row[key] = hr.summary()
            row[key]["warning"] = "; ".join(str(w.message) for w in caught) or None
            row[key + "_curve"] = {"t_s": hr.t_s.tolist(), "E_S": hr.E_S.tolist()}
        rows.append(row)
    return rows


def cmd_rate(a) -> int:
    from .rate import class_rates
    mat = material_from_args(a)
    data = load_run_energy(a.run_dir)          # read once: the headline's basis and the rival's
    h = histories_from_energy(data, a.energy_basis, a.wall_share)
    classes = h.classes().tolist() if a.size_class is None else [a.size_class]
    rates = class_rates(h, mat, classes=classes, size_basis=a.size_basis)
    complete = bool(data.attrs.get("complete", False))
    if not complete:
        print(f"warning: {a.run_dir}: energy.h5 is from an interrupted run or extraction (complete = False); "
              f"S covers only the recorded part", file=sys.stderr)
    heads = headline_rates(h, mat, classes, a.size_basis, a.block_s)
    # the rival energy basis, one flag away: its headline for the top class, without weakening
    rival_basis = "normal" if a.energy_basis == "total" else "total"
    rival = headline_rates(histories_from_energy(data, rival_basis, a.wall_share), mat.replace(gamma_D=None), [min(classes)],
                           a.size_basis, a.block_s)[0]
    out = _analysis_dir(a.run_dir)
    files = _plots(rates, out, heads)
    result = {"run_dir": str(a.run_dir), "material": mat.to_dict(), "size_basis": a.size_basis, "energy_basis": a.energy_basis,
              "wall_share": a.wall_share, "T_rec_s": h.T_rec_s, "energy_complete": complete, "units": {"S": "1/min", "size_mm": "mm", "t_s": "s"},
              "headline": [{k: v for k, v in r.items() if not k.endswith("_curve")} for r in heads],
              "headline_rival_basis": {"energy_basis": rival_basis, "size_class": rival["size_class"],
                                        **rival["no_weakening"]},
              "headline_curves": [{"size_class": r["size_class"], **{k: v for k, v in r.items() if k.endswith("_curve")}}
                                  for r in heads],
              "classes": [r.summary() for r in rates], "figures": files,
              "curves": [{"size_class": r.size_class, "t_min": (r.t_s / 60).tolist(), "E_S": r.E_S.tolist(),
                          "E_S_weak": None if r.E_S_weak is None else r.E_S_weak.tolist(),
                          "E_S_weak_cum": None if r.E_S_weak_cum is None else r.E_S_weak_cum.tolist()}
                         for r in rates]}
    (out / "rate.json").write_text(json.dumps(result, indent=2))
    if a.json:
        print(json.dumps({k: v for k, v in result.items() if k != "curves"}, indent=2))
    else:
        print(f"headline S: the DEM's own breakage on the real {h.T_rec_s:.3g} s record "
              f"({a.energy_basis} energy basis), 95 % interval (time-block jackknife); S(T/2) is the same "
              f"estimator on the first half")
        for r in heads:
            for key, lab in (("no_weakening", "no weakening"), ("weakening", f"weakening (gamma_D = {mat.gamma_D:g})"
                                                                           if mat.weakening else "")):
                if key not in r:
                    continue
                v = r[key]
                lo, hi = v["ci95_per_min"]
                print(f"  class {r['size_class']} ({r['size_mm']:.4g} mm), {lab}: S = {v['S_per_min']:.4g} /min "
                      f"[{lo:.4g}, {hi:.4g}]; S(T/2) = {v['S_first_half_per_min']:.4g}, drift {v['drift']:.1%}: "
                      f"{'converged' if v['converged'] else 'NOT converged'}")
                if v["warning"]:
                    print(f"  warning: {v['warning']}")
        rv = rival["no_weakening"]
        print(f"  class {rival['size_class']}, {rival_basis} energy basis (--energy-basis {rival_basis}), no weakening: "
              f"S = {rv['S_per_min']:.4g} /min [{rv['ci95_per_min'][0]:.4g}, {rv['ci95_per_min'][1]:.4g}]")
        if (abs(h.top_size_mm - 6.675) < 1e-6 and mat.strength == "constant" and mat.xE0_Jmm_per_kg == 2.0
                and mat.Eb_J_per_kg == 8.1):
            print("  thesis, same size and material (§3.4.4): 2.05 /min by Eq. 3.20, 2.07 /min from its in-DEM "
                  "grind; the measured gap and its causes: docs/validation.md")
        print(f"secondary estimators (docs/rate.md), window T = {h.T_rec_s:.3g} s:")
        print(f"{'class':>5} {'x (mm)':>7} {'rocks':>6} {'S 3.20':>8} {'S 3.21':>8} {'S 3.23':>8} "
              f"{'S slope':>8} {'S weak':>8} {'S weak cum':>10}   (1/min; slopes on the window repeated cyclically)")
        for r in rates:
            f = lambda v: f"{v:8.4g}" if v is not None else f"{'-':>8}"  # noqa: E731
            print(f"{r.size_class:5d} {r.size_mm:7.3f} {r.n_rocks:6d} {f(r.S_eq320)} {f(r.S_eq321)} "
                  f"{f(r.S_eq323)} {f(r.S_slope)} {f(r.S_slope_weak)} {f(r.S_slope_weak_cum):>10}")
        print(f"wrote {out / 'rate.json'}, " + ", ".join(files))
    return 0


def cmd_replay(a) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from .rate import time_grid_s
    from .replay import replay, weakening_measure
    mat = material_from_args(a)
    h = load_histories(a.run_dir, a.energy_basis, a.wall_share).of_class(a.size_class)
    t = time_grid_s(h, mat.replace(gamma_D=None), w_end=0.02, n=a.n_times, size_basis=a.size_basis)
    res = replay(h, mat, t, a.seed, a.size_basis)
    from .rate import survival_collision
    w_noweak = survival_collision(h, mat.replace(gamma_D=None), t, a.size_basis) if mat.weakening else None
    out = _analysis_dir(a.run_dir)
    meas = None
    if mat.weakening:
        try:
            aw, an, ratio = weakening_measure(t, res.w_expected, w_noweak)
            meas = {"area_weakening_min": aw, "area_no_weakening_min": an, "ratio": ratio}
        except ValueError as e:
            meas = {"error": str(e)}
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(t / 60, res.w_simulated, label=f"simulated (seed {a.seed})")
    ax.plot(t / 60, res.w_expected, "--", label="expected")
    if mat.weakening:
        ax.plot(t / 60, w_noweak, ":", label="expected, no weakening")
    ax.set_xlabel("grinding time (min)")
    ax.set_ylabel("weight fraction remaining in the class")
    ax.legend()
    fig.tight_layout()
    png = out / f"replay_seed{a.seed}.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    n_broken = int(np.isfinite(res.break_time_s).sum())
    result = {"run_dir": str(a.run_dir), "seed": a.seed, "size_class": a.size_class, "material": mat.to_dict(),
              "n_rocks": h.n_rocks, "n_broken": n_broken,
              "max_abs_diff_simulated_expected": float(np.max(np.abs(res.w_simulated - res.w_expected))),
              "weakening_measure": meas, "progeny": res.progeny,
              "t_min": (t / 60).tolist(), "w_simulated": res.w_simulated.tolist(),
              "w_expected": res.w_expected.tolist(), "figure": str(png)}
    js = out / f"replay_seed{a.seed}.json"
    js.write_text(json.dumps(result, indent=2))
    if a.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"replay seed {a.seed}: {n_broken}/{h.n_rocks} rocks of class {a.size_class} broken by "
              f"{t[-1] / 60:.3g} min; max |simulated - expected| = {result['max_abs_diff_simulated_expected']:.3g}")
        if meas and "ratio" in meas:
            print(f"weakening measure (area to w = 0.1, with / without): {meas['ratio']:.3f}")
        print(f"wrote {js}, {png}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("rate", help="specific rate of breakage S per size class from energy.h5")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    _add_material_args(p)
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
    _add_material_args(q)
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_replay)
