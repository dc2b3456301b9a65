"""Validation of the headline specific rate of breakage S on a long base-case record (and, when given,
against in-DEM grinds): every estimator against window length, the energy basis, and the
sensitivities that explain the gap to the thesis.

    .venv/bin/python scripts/validate_rate.py RUN_DIR [--grind GRIND_DIR ...] [--out DIR]

RUN_DIR is a `pygrind run` folder with a long recording window (scripts/long_base_case.sh makes one:
5 s of stabilisation as in the thesis, 12 s recorded).  Writes DIR/validate_rate.json,
DIR/validate_rate.md (the tables quoted in docs/validation.md) and figures; default DIR is
RUN_DIR/analysis/validation.  Pure analysis of energy.h5: no DEM run, a few minutes for 12 s.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np

from pygrind.breakage.headline import (ConvergenceWarning, S_dem, effective_loads, headline_rate, survival_real,
                                       window_study)
from pygrind.breakage.histories import histories_from_energy
from pygrind.breakage.params import Material
from pygrind.config import changed_fields
from pygrind.energy.analysis import EFFECTIVE_THRESHOLD_J_PER_KG, KIND_NAMES, effective_energy_rate
from pygrind.energy.store import KIND_BALL, KIND_ROCK, KIND_WALL, EnergyData, load_energy
from pygrind.figures import render

THESIS_S = {"Eq. 3.20": 2.05, "first-order slope of the in-DEM grind": 2.07}
#: §3.4.6 (Fig. 3.50a): sum of (E - 0.3 J/kg)^+ per rock and second at 0.7 of critical speed, 8 mm lifters
THESIS_EFF_RATE_J_PER_KG_S = 0.350


def with_energy(data: EnergyData, e_per_kg: np.ndarray, keep: np.ndarray | None = None) -> EnergyData:
    """A copy of data whose stabilised events carry e_per_kg (and only those with keep)."""
    ev = data.events.copy()
    ev["energy_J_per_kg"] = e_per_kg
    if keep is not None:
        ev = ev[keep]
    return EnergyData(data.particles, ev, data.attrs, data.path)


def top(h):
    return h.of_class(0)


def headline_row(h, mat, label: str) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        r = headline_rate(h, mat)
    lo, hi = r.ci95_per_min
    return {"case": label, "S_per_min": r.S_per_min, "ci95_per_min": [lo, hi], "S_first_half_per_min":
            r.S_first_half_per_min, "drift": r.drift, "converged": r.converged, "n_blocks": r.n_blocks,
            "block_s": r.block_s, "T_s": r.T_rec_s, "S_halves": r.S_halves_per_min, "S_quarters": r.S_quarters_per_min}


def dispersion(h, mat, window_s: float) -> float:
    """Coefficient of variation between rocks of the effective load rate (E - E_0)^+ / E_b per s,
    over windows of window_s, averaged over the windows."""
    k = int(math.floor(h.T_rec_s / window_s + 1e-9))
    cv = []
    for j in range(k):
        hw = h.window(j * window_s, (j + 1) * window_s)
        lam = np.bincount(hw.ev_rock, weights=effective_loads(hw, mat), minlength=hw.n_rocks)
        cv.append(float(lam.std() / lam.mean()) if lam.mean() > 0 else float("nan"))
    return float(np.mean(cv))


def grind_rows(grind_dirs: list[Path]) -> list[dict]:
    rows = []
    for g in grind_dirs:
        s = json.loads((g / "summary.json").read_text())
        fo = s.get("first_order", {})
        if "S_grind_per_min" not in fo:
            continue
        cyc = s["cycles"]
        w_end = cyc[-1]["w_top"]
        t_end = cyc[-1]["t_end_s"] / 60
        n_eff = fo["n_eff_top"]
        # binomial scatter of ln w at the last cycle end, as a standard error of the slope
        se = math.sqrt((1 - w_end) / (n_eff * w_end)) / t_end if 0 < w_end < 1 else float("nan")
        rows.append({"grind": str(g), "cycles": s["cycles_done"], "w_top": s["w_top"], "t_grind_s": s["t_grind_s"],
                     "S_grind_per_min": fo["S_grind_per_min"], "se_per_min": se,
                     "p_straight": fo.get("straightness", {}).get("p_value"),
                     "n_rocks_end": cyc[-1]["n_rocks_after"], "basic": s.get("basic_energy_data"),
                     "settings": s["settings"]})
    return rows


def changes(base_cfg: dict, cfg: dict) -> str:
    """The condition fields a sensitivity run changes (the run and sim sections aside)."""
    return ", ".join(f"{name} = {v!r}" for name, _, v in changed_fields(base_cfg, cfg, skip=("run", "sim"))) or "none"


def run_rows(base_attrs: dict, runs: list[Path], mat) -> list[dict]:
    """Headline S (both bases) of each run, with the condition fields it changes against the base
    record's (the conditions stored in the energy.h5 files)."""
    base_cfg = tomllib.loads(base_attrs["config_toml"])
    rows = []
    for r in runs:
        data = load_energy(r, require_complete=True)
        row = {"run": str(r), "changed": changes(base_cfg, tomllib.loads(data.attrs["config_toml"])),
               "T_rec_s": None}
        for basis in ("total", "normal"):
            h = top(histories_from_energy(data, basis))
            row["T_rec_s"] = h.T_rec_s
            row[basis] = headline_row(h, mat, basis)
        rows.append(row)
    return rows


def fmt(v, nd=3):
    return "-" if v is None else f"{v:.{nd}g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--grind", type=Path, nargs="*", default=[], help="grind folders to compare with")
    ap.add_argument("--runs", type=Path, nargs="*", default=[],
                    help="other run folders of the base condition with one contact parameter changed "
                         "(scripts/sensitivity_runs.sh): their headline S beside the record's")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--xE0", type=float, default=2.0)
    ap.add_argument("--Eb", type=float, default=8.1)
    ap.add_argument("--Eb-fast", type=float, default=2.0, help="E_b of the accelerated material (J/kg)")
    a = ap.parse_args(argv)
    t_wall = time.perf_counter()
    out = a.out or a.run_dir / "analysis" / "validation"
    out.mkdir(parents=True, exist_ok=True)
    mat = Material(xE0_Jmm_per_kg=a.xE0, Eb_J_per_kg=a.Eb)
    fast = mat.replace(Eb_J_per_kg=a.Eb_fast)
    weak = mat.replace(gamma_D=2.0)
    data = load_energy(a.run_dir, require_complete=True)
    ev = data.events
    e_tot = ev["energy_J_per_kg"].to_numpy(float)
    en, et = ev["e_normal_J"].to_numpy(float), ev["e_tangential_J"].to_numpy(float)
    frac_n = np.where(en + et > 0, en / np.where(en + et > 0, en + et, 1.0), 0.0)
    dur = ev["t_end_s"].to_numpy(float) - ev["t_start_s"].to_numpy(float)
    kind = ev["partner_kind"].to_numpy(int)
    stab = ev["stabilized"].to_numpy(bool)
    hist = {"total": top(histories_from_energy(data, "total")), "normal": top(histories_from_energy(data, "normal"))}
    T = hist["total"].T_rec_s
    print(f"{a.run_dir}: {T:.3g} s recorded, {hist['total'].n_rocks} top-size rocks, "
          f"{int(stab.sum())} stabilised events", file=sys.stderr)
    res: dict = {"run_dir": str(a.run_dir), "T_rec_s": T, "material": mat.to_dict(), "thesis": THESIS_S}

    # 1. every estimator against window length, both bases
    windows = [w for w in (0.25, 0.5, 1.0, 2.0, 4.0, 8.0) if w < T] + [T]
    res["window_study"] = {b: window_study(h, mat, windows) for b, h in hist.items()}
    res["window_study_fast"] = window_study(hist["total"], fast, windows)

    # 2. headline S with interval and convergence: bases, weakening, the accelerated material
    res["headline"] = [headline_row(hist["total"], mat, "total basis"),
                       headline_row(hist["normal"], mat, "normal basis"),
                       headline_row(hist["total"], weak, "total basis, weakening gamma_D = 2"),
                       headline_row(hist["normal"], weak, "normal basis, weakening gamma_D = 2"),
                       headline_row(hist["total"], fast, f"total basis, E_b = {a.Eb_fast:g} J/kg"),
                       headline_row(hist["normal"], fast, f"normal basis, E_b = {a.Eb_fast:g} J/kg")]

    # 3. what long sliding contacts do: effective-energy shares, S without their tangential work
    E0 = a.xE0 / (hist["total"].diameter_mm.mean())
    rec = stab & (kind >= 0)
    eff = np.where(rec, np.maximum(e_tot - E0, 0.0), 0.0)
    long_c = dur > 2e-3
    res["long_contacts"] = {
        "effective_energy_share_longer_than_2ms": float(eff[long_c].sum() / eff.sum()),
        "tangential_share_of_effective_energy": float((eff * (1 - frac_n)).sum() / eff.sum()),
        "median_duration_ms": float(np.median(dur[rec]) * 1e3),
        "top15_events": [{"E_J_per_kg": float(e_tot[i]), "tangential_share": float(1 - frac_n[i]),
                          "duration_ms": float(dur[i] * 1e3), "partner": KIND_NAMES.get(int(kind[i]), "?"),
                          "v_impact_m_s": float(ev["v_impact_m_s"].iat[i])}
                         for i in np.argsort(np.where(rec, e_tot, -1))[::-1][:15]],
    }
    no_long_t = np.where(long_c, e_tot * frac_n, e_tot)          # long contacts count their normal work only
    h_nlt = top(histories_from_energy(with_energy(data, no_long_t), "total"))
    res["sensitivity"] = [
        {"case": "total basis (stored)", "S_dem": S_dem(hist["total"], mat)},
        {"case": "normal basis (Eq. 3.4 damping work only)", "S_dem": S_dem(hist["normal"], mat)},
        {"case": "total, contacts > 2 ms count normal work only", "S_dem": S_dem(h_nlt, mat)},
    ]
    # 4. allocation and floor choices the thesis leaves open (analysis only)
    for share in (0.5, 0.0):
        e = np.where(kind == KIND_WALL, e_tot * share, e_tot)
        res["sensitivity"].append({"case": f"rock-wall energy x {share:g} (default x 1)",
                                   "S_dem": S_dem(top(histories_from_energy(with_energy(data, e), "total")), mat)})
    for basis in ("total", "normal"):      # wall contacts left out (the thesis's allocation names none)
        res["sensitivity"].append({"case": f"{basis} basis, rock-wall contacts left out",
                                   "S_dem": S_dem(top(histories_from_energy(data, basis, wall_share=0.0)), mat)})
    for emin in (0.0, 0.5):
        res["sensitivity"].append({"case": f"e_min = {emin:g} J/kg (default 0.1)",
                                   "S_dem": S_dem(hist["total"], mat.replace(e_min_J_per_kg=emin))})
    for part, k in (("ball", KIND_BALL), ("rock", KIND_ROCK), ("wall", KIND_WALL)):
        res["sensitivity"].append({"case": f"only {part} partners", "S_dem": S_dem(
            top(histories_from_energy(with_energy(data, np.where(kind == k, e_tot, 0.0)), "total")), mat)})
    # the effective energy rate above 0.3 J/kg (the thesis quotes it, §3.4.6), by basis, partner and duration
    h0 = hist["total"]
    is_top = np.isin(ev["particle_id"].to_numpy(np.int64), h0.particle_id)
    t0, t1 = float(data.attrs["t_record_start_s"]), float(data.attrs["t_record_end_s"])
    tin = (ev["t_start_s"].to_numpy(float) >= t0) & (ev["t_start_s"].to_numpy(float) < t1)
    sel = stab & is_top & tin
    norm = h0.n_rocks * h0.T_rec_s

    def rate_of(e, mask):
        return float(np.maximum(e[sel & mask] - EFFECTIVE_THRESHOLD_J_PER_KG, 0.0).sum() / norm)
    eff_rate = effective_energy_rate(data, size_class=int(h0.size_class.min()))
    res["effective_energy_rate_J_per_kg_s"] = {
        "thesis_8mm_lifters_phi0.7": THESIS_EFF_RATE_J_PER_KG_S,
        "total": eff_rate["total"], "normal": eff_rate["normal"],
        **{f"{b}, {n} partners": eff_rate[f"{b}_{n}"] for b in ("total", "normal") for n in KIND_NAMES.values()},
        "total, contacts <= 2 ms": rate_of(e_tot, ~long_c), "total, contacts > 2 ms": rate_of(e_tot, long_c)}
    res["dispersion_cv"] = {b: {f"{w:g} s": dispersion(h, mat, w) for w in windows if T / w >= 1}
                            for b, h in hist.items()}

    # 5. DEM sensitivity runs (one parameter changed), against 2 s windows of the long record
    res["runs"] = run_rows(data.attrs, a.runs, mat)
    # 6. grinds
    res["grinds"] = grind_rows(a.grind)
    res["wall_s"] = time.perf_counter() - t_wall
    (out / "validate_rate.json").write_text(json.dumps(res, indent=1))
    figures(res, hist, mat, ev, e_tot, frac_n, kind, stab, out)
    md = report(res)
    (out / "validate_rate.md").write_text(md)
    print(md)
    print(f"wrote {out}/validate_rate.json, validate_rate.md and figures ({res['wall_s']:.0f} s)", file=sys.stderr)
    return 0


def report(res: dict) -> str:
    L = [f"### Window study ({res['T_rec_s']:.3g} s record; mean over the sub-windows of each length, 1/min)", ""]
    for basis, rows in list(res["window_study"].items()) + [("total, accelerated material", res["window_study_fast"])]:
        L += [f"**{basis}**", "", "| window (s) | n | S_dem (headline) | Eq. 3.20 | S slope (cyclic) | Eq. 3.21 | mean P_B rate |",
              "|---|---|---|---|---|---|---|"]
        for r in rows:
            L.append(f"| {r['window_s']:.3g} | {r['n_windows']} | {fmt(r['S_dem'])} | {fmt(r['S_eq320'])} | "
                     f"{fmt(r['S_slope_cyclic'])} | {fmt(r['S_eq321'])} | {fmt(r['S_per_collision'])} |")
        L.append("")
    L += ["### Headline S (time-block jackknife 95 % interval; S(T/2) the same estimator on the first half)", "",
          "| case | S (1/min) | 95 % interval | S(T/2) | drift | blocks |", "|---|---|---|---|---|---|"]
    for r in res["headline"]:
        L.append(f"| {r['case']} | {r['S_per_min']:.3g} | {r['ci95_per_min'][0]:.3g}-{r['ci95_per_min'][1]:.3g} | "
                 f"{r['S_first_half_per_min']:.3g} | {r['drift']:.1%} | {r['n_blocks']} x {r['block_s']:.3g} s |")
    L += ["", "### Sensitivity of the headline S (no weakening, 1/min)", "", "| case | S_dem |", "|---|---|"]
    for r in res["sensitivity"]:
        L.append(f"| {r['case']} | {r['S_dem']:.3g} |")
    lc = res["long_contacts"]
    L += ["", f"Effective energy from contacts longer than 2 ms: {lc['effective_energy_share_longer_than_2ms']:.0%}; "
          f"tangential share of the effective energy: {lc['tangential_share_of_effective_energy']:.0%}; "
          f"median contact {lc['median_duration_ms']:.2g} ms.", ""]
    er = res["effective_energy_rate_J_per_kg_s"]
    L += ["Effective energy rate, sum of (E - 0.3 J/kg)^+ per top-size rock per s (J/kg/s; the thesis quotes "
          f"{er['thesis_8mm_lifters_phi0.7']} at 0.7 of critical speed with 8 mm lifters, §3.4.6):", "",
          "| part | J/kg/s | x thesis |", "|---|---|---|"]
    for k, v in er.items():
        if k != "thesis_8mm_lifters_phi0.7":
            L.append(f"| {k} | {v:.3g} | {v / er['thesis_8mm_lifters_phi0.7']:.2f} |")
    L.append("")
    L += ["Dispersion between rocks (CV of the effective load rate): " + "; ".join(
        f"{b}: " + ", ".join(f"{k} {v:.2f}" for k, v in d.items()) for b, d in res["dispersion_cv"].items()), ""]
    if res["runs"]:
        L += ["### DEM sensitivity runs (one contact parameter changed; headline S, 1/min)", "",
              "| run | changed | record (s) | S total [95 %] | S normal [95 %] |", "|---|---|---|---|---|"]
        for r in res["runs"]:
            cells = [f"{r[b]['S_per_min']:.3g} [{r[b]['ci95_per_min'][0]:.3g}-{r[b]['ci95_per_min'][1]:.3g}]"
                     for b in ("total", "normal")]
            L.append(f"| {Path(r['run']).name} | {r['changed']} | {r['T_rec_s']:.3g} | {cells[0]} | {cells[1]} |")
        L.append("")
    if res["grinds"]:
        L += ["### In-DEM grinds", "", "| grind | cycles | w_top | S grind (1/min) | se | p straight | rocks at end | S_dem cycle 1 |",
              "|---|---|---|---|---|---|---|---|"]
        for g in res["grinds"]:
            b = g["basic"] or {}
            L.append(f"| {Path(g['grind']).name} | {g['cycles']} | {g['w_top']:.3f} | {g['S_grind_per_min']:.3g} | "
                     f"{g['se_per_min']:.2g} | {fmt(g['p_straight'], 2)} | {g['n_rocks_end']} | {fmt(b.get('S_dem_per_min'))} |")
    return "\n".join(L) + "\n"


def figures(res, hist, mat, ev, e_tot, frac_n, kind, stab, out: Path) -> list[str]:
    """The study's figures into out (pygrind.figures.render): window study, survival of the real
    record, in-DEM grinds against the headline S, the tangential and normal spectra per partner."""
    def window_study(axes):
        for ax, (basis, rows) in zip(axes, res["window_study"].items()):
            w = [r["window_s"] for r in rows]
            for key, lab, st in (("S_dem", "S_dem: real record (headline)", "ko-"), ("S_eq320", "Eq. 3.20", "s--"),
                                 ("S_slope_cyclic", "slope, window repeated", "^--"), ("S_eq321", "Eq. 3.21", "v:"),
                                 ("S_per_collision", "mean P_B per time", "d:")):
                y = np.array([r[key] for r in rows])
                sd = np.array([r[key + "_sd"] or 0.0 for r in rows])
                ax.errorbar(w, y, yerr=sd, fmt=st, ms=4, capsize=2, label=lab)
            for name, v in THESIS_S.items():
                ax.axhline(v, color="0.6", lw=0.8)
            ax.set_xscale("log")
            ax.set_xlabel("window length (s)")
            ax.set_title(f"{basis} energy basis")
        axes[1].sharey(axes[0])
        axes[0].set_ylabel("S of the top size (1/min), mean +- sd over sub-windows")
        axes[0].legend(fontsize=7)

    def survival(ax):
        for basis, h in hist.items():
            t = np.linspace(0, h.T_rec_s, 200)
            ax.semilogy(t / 60, survival_real(h, mat, t), label=f"{basis} basis, real record")
        ax.set_xlabel("grinding time (min)")
        ax.set_ylabel("E_S(t): expected top-size fraction left")
        ax.legend(fontsize=8)

    def grind_agreement(ax):
        # each grind's top-size curve against the record's headline S and its interval
        hb = next(r for r in res["headline"] if r["case"] == "total basis")
        tmax = max(g["t_grind_s"] for g in res["grinds"]) / 60 * 1.1
        tt = np.linspace(0, tmax, 50)
        ax.fill_between(tt, np.exp(-hb["ci95_per_min"][1] * tt), np.exp(-hb["ci95_per_min"][0] * tt), color="0.8",
                        label=f"record's headline S = {hb['S_per_min']:.3g} /min, 95 %")
        for g in res["grinds"]:
            st = json.loads((Path(g["grind"]) / "state.json").read_text())
            t = np.asarray(st["curve"]["t_s"]) / 60
            w = np.asarray(st["curve"]["top_kg"]) / st["top0_kg"]
            ax.step(t, w, where="post", label=f"{Path(g['grind']).name}: grind, slope {g['S_grind_per_min']:.3g} /min")
            ax.plot([0] + [c["t_end_s"] / 60 for c in st["cycles"]], [1] + [c["w_top"] for c in st["cycles"]], "ko", ms=3)
        ax.set_yscale("log")
        ax.set_xlabel("grinding time (min)")
        ax.set_ylabel("top-size mass fraction left")
        ax.set_title("In-DEM grind against the headline S (dots: regenerations)", fontsize=9)
        ax.legend(fontsize=7)

    def spectrum(ax):
        # tangential (shear, abrasion) work as its own spectrum per partner kind (Fig. 3.7 style)
        bins = np.logspace(-3, 2, 51)
        T = hist["total"].T_rec_s
        n_rocks = len(hist["total"].particle_id)
        for k, name in KIND_NAMES.items():
            sel = stab & (kind == k)
            for part, e, st in (("tangential", e_tot * (1 - frac_n), "-"), ("normal", e_tot * frac_n, ":")):
                c, _ = np.histogram(e[sel], bins=bins)
                ax.loglog(np.sqrt(bins[1:] * bins[:-1]), np.maximum(c, 0.1) / (T * n_rocks), st, label=f"{name}, {part}")
        ax.set_xlabel("energy received per event (J/kg)")
        ax.set_ylabel("events per rock per s, per bin")
        ax.set_ylim(bottom=1e-5)
        ax.legend(fontsize=7)

    panels = [("window_study.png", (11, 4.2), 2, window_study), ("survival_real.png", (5.5, 4), 1, survival)]
    if res["grinds"]:
        panels.append(("grind_agreement.png", (5.5, 4), 1, grind_agreement))
    panels.append(("spectrum_by_partner.png", (5.5, 4), 1, spectrum))
    return render(out, panels)

if __name__ == "__main__":
    sys.exit(main())
