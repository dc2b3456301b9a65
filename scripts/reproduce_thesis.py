"""Every number Lee (2022) states that pygrind can recompute: thesis value, pygrind value, ratio.

    .venv/bin/python scripts/reproduce_thesis.py [--out runs/reproduce_thesis] [--run RUN_DIR]
                                                 [--no-sensitivity]

Prints a markdown table and writes it to OUT/table.md and OUT/table.json.  Chapter 4 rows come
from the example specs (examples/kinetics_*.toml, examples/liberate_*.toml: Tables 4.1-4.5 and
the conventions documented in docs/chapter4.md); Chapter 3 rows from pygrind's breakage
probability and Austin scale-up functions and, for S of the base case, from a DEM run folder:
``--run RUN_DIR`` reads RUN_DIR/analysis/rate.json as written by ``pygrind rate RUN_DIR``.
Without it those rows say "needs a DEM run".  No DEM is started; about half a minute.

Each row has a kind:

* prediction  - a model result the thesis reports, computed from the thesis's inputs;
* round trip  - a thesis input recovered by the thesis's estimation method from data the
                model generated (the thesis's measurements are not tabulated): it tests the
                method and the conventions, not the thesis's data;
* check       - arithmetic on stated inputs (grid sizes, stoichiometry, mill volume);
* DEM run     - needs a run folder (``--run``).

``assumed`` names the inputs the thesis does not state that a row depends on.  No parameter is
fitted to a thesis result; the round-trip rows say what they fit to.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.optimize

from pygrind.breakage.probability import breakage_probability, threshold_energy
from pygrind.kinetics.fit import fit_breakage_function
from pygrind.kinetics.model import (bii_estimate, breakage_matrix, cumulative_breakage, passing_size, solve_batch,
                                    specific_rates, sqrt2_sieves)
from pygrind.kinetics.spec import load_kinetics_spec
from pygrind.liberation import batch as liberation_batch
from pygrind.liberation.model import (GradeObservation, degree_of_liberation, fit_texture, grade_distribution_by_size,
                                      time_to_liberation)
from pygrind.liberation.spec import load_liberate_spec
from pygrind.quantities import mill_volume_m3, rock_mass_kg
from pygrind.scaleup.austin import Condition, relative_curve, speed_optimum

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
SAMPLES = ("feed", "concentrate", "middling", "tailing")
MLA_CLASSES = (0, 2, 4, 6)          # -0.59+0.42, -0.29+0.21, -0.15+0.10, -0.073+0.052 mm (§4.2)
FE_IN_MAGNETITE = 3 * 55.845 / (3 * 55.845 + 4 * 15.999)   # mass fraction of Fe in Fe3O4

#: inputs the thesis does not state, by the key the rows cite
ASSUMPTIONS = {
    "C": "conventions of the examples: rate reference x0 = the top class, every class represented "
         "by its upper sieve (rates, d_p and d_p'); docs/chapter4.md",
    "F": "feed grade distribution (measured, Fig. 4.7a, not tabulated): the model's own progeny of "
         "unbroken ore of the sample grade broken from the 9.5 mm hammer-mill screen size into the "
         "top class, one feed per D_lib",
    "S": "the sample(s) of Fig. 4.10 are not stated: read as the range over feed, concentrate and "
         "middling",
    "P": "bed porosities 0.4 for the ball and the powder bed (pygrind.quantities, Austin's definition "
         "of J and U)",
}
CONVENTIONS = ("C",)
FEED_ASSUMED = ("F", "C")


class ReproduceError(RuntimeError):
    """Bad command-line input (printed as one line)."""


@dataclass
class Row:
    """One thesis number beside pygrind's.  ``thesis`` is the stated value (a range's midpoint);
    ``thesis_text`` how the thesis states it."""
    chapter: int
    source: str
    quantity: str
    unit: str
    thesis: float
    thesis_text: str
    pygrind: float | None
    kind: str
    assumed: tuple[str, ...] = ()
    note: str = ""
    tolerance_rel: float | None = None
    interval: tuple[float, float] | None = None

    @property
    def computable(self) -> bool:
        return self.kind != "DEM run" or self.pygrind is not None

    @property
    def ratio(self) -> float | None:
        if self.pygrind is None or not math.isfinite(self.pygrind) or not self.thesis:
            return None
        return self.pygrind / self.thesis

    @property
    def within_tolerance(self) -> bool | None:
        if self.tolerance_rel is None or self.ratio is None:
            return None
        return abs(self.ratio - 1.0) <= self.tolerance_rel

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.update(ratio=self.ratio, within_tolerance=self.within_tolerance, computable=self.computable,
                 assumed=[ASSUMPTIONS[k] for k in self.assumed])
        return d


# --------------------------------------------------------------------------
# Chapter 4
# --------------------------------------------------------------------------

def _liberate_spec(name: str, **changes):
    spec = load_liberate_spec(EX / f"liberate_{name}.toml")
    return dataclasses.replace(spec, **changes) if changes else spec


def _target(spec, at_min: float = 38.0) -> dict:
    """Time to the spec's target liberation and P80 then; P80 and liberation at ``at_min``."""
    model, w0, _ = liberation_batch.build_liberation(spec)
    r = time_to_liberation(model, w0, spec.target_liberation, spec.t_max_min, fraction=spec.passing)
    w = model.solve(w0, [at_min])[0]
    return {"time_min": r.time_min, "p80_mm": r.p80_mm, "L_at": float(degree_of_liberation(w)),
            "p80_at_mm": float(passing_size(spec.sieves_mm, w.sum(-1), spec.passing))}


def rows_liberation_target() -> tuple[list[Row], dict]:
    """§4.3.3, Fig. 4.15: the concentrate's time to 80 % liberation and the P80 then."""
    spec = _liberate_spec("concentrate")
    r = _target(spec)
    assumed = FEED_ASSUMED
    rows = [
        Row(4, "§4.3.3, Fig. 4.15(a)", "concentrate: grinding time to 80 % liberation", "min",
            38.0, "≈ 38", r["time_min"], "prediction", assumed, tolerance_rel=0.10),
        Row(4, "§4.3.3, Fig. 4.15(b)", "concentrate: P80 at that time", "mm",
            0.060, "≈ 0.060", r["p80_mm"], "prediction", assumed, tolerance_rel=0.10),
        Row(4, "§4.3.3, Fig. 4.15(b)", "concentrate: P80 at the thesis's 38 min (grinding side alone)",
            "mm", 0.060, "≈ 0.060 at ≈ 38 min", r["p80_at_mm"], "prediction", CONVENTIONS,
            "P80 depends on the size-only kinetics only (Tables 4.3-4.4)"),
        Row(4, "§4.3.3, Fig. 4.15(a)", "concentrate: degree of liberation at the thesis's 38 min "
            "(liberation side alone)", "-", 0.80, "0.8 at ≈ 38 min", r["L_at"], "prediction", assumed),
    ]
    return rows, {"concentrate": r, "spec": str(EX / "liberate_concentrate.toml"),
                  "conventions": {"rate_reference": spec.law.reference,
                                  "rate_class_size": spec.law.class_size,
                                  "liberation_class_size": spec.texture.class_size,
                                  "grade_model": spec.grade_model,
                                  "parent_size_mm": spec.parent_size_mm,
                                  "n_classes": int(spec.sieves_mm.size)}}


def _kinetics(name: str, n: int | None = None):
    s = load_kinetics_spec(EX / f"kinetics_{name}.toml")
    x = s.sieves_mm if n is None else sqrt2_sieves(float(s.sieves_mm[0]), n)
    S = specific_rates(x, s.rate)
    b = breakage_matrix(cumulative_breakage(x, s.breakage))
    return s, x, S, b


def p80_crossover_min(t_max_min: float = 64.0, dt_min: float = 0.25) -> tuple[float, dict]:
    """Time (min) after which the tailing's P80 stays below the concentrate's (size-only model,
    Tables 4.3-4.4, single top-class feed, 13 sqrt(2) classes so P80 stays on the grid).
    Differences below 1e-9 mm (both P80 set by the unbroken top class alone) count as equal."""
    sys_ = {k: _kinetics(k, 13) for k in ("concentrate", "tailing")}

    def p80(k, t):
        _, x, S, b = sys_[k]
        w0 = np.eye(x.size)[0]
        return passing_size(x, solve_batch(S, b, w0, np.atleast_1d(t)), 0.8)

    t = np.arange(dt_min, t_max_min + 0.5 * dt_min, dt_min)
    d = p80("concentrate", t) - p80("tailing", t)
    sign = np.where(np.abs(d) < 1e-9, 0, np.sign(d))
    pos = np.nonzero(sign < 0)[0]            # concentrate finer
    if pos.size == 0 or np.all(sign[pos[-1] + 1:] <= 0):
        return float("nan"), {}
    k = int(pos[-1])
    tc = scipy.optimize.brentq(lambda tq: float(p80("concentrate", tq)[0] - p80("tailing", tq)[0]),
                               t[k], t[k + 1], xtol=1e-9)
    at = {tt: {s: float(p80(s, tt)[0]) for s in ("concentrate", "tailing")} for tt in (8.0, 32.0, 64.0)}
    return float(tc), at


def rows_crossover() -> list[Row]:
    tc, at = p80_crossover_min()
    note = ("concentrate finer before, tailing finer after; P80 at 8 min: concentrate "
            f"{at[8.0]['concentrate']:.4f}, tailing {at[8.0]['tailing']:.4f} mm") if at else \
        "no crossover in 0-64 min"
    return [Row(4, "§4.3.1", "P80 crossover of concentrate and tailing (lower grade finer after it)",
                "min", 32.0, "after over 32", tc, "prediction", CONVENTIONS, note)]


def rows_bii() -> list[Row]:
    """Table 4.3 by the thesis's method: BII (Eq. 2.7) on the 1-min product (§4.3.1), then a fit of
    Eq. (2.8), applied to the model's own 1-min product from Tables 4.3-4.4."""
    rows = []
    for name in SAMPLES:
        s, x, S, b = _kinetics(name)
        w0 = np.eye(x.size)[0]
        w1 = solve_batch(S, b, w0, [1.0])[0]
        Bi1 = bii_estimate(w0, w1)
        rel = x[1:] / x[1]
        brk, _ = fit_breakage_function(rel[1:], Bi1[1:])
        for par, sym in (("Phi", "Φ"), ("gamma", "γ"), ("beta", "β")):
            stated = getattr(s.breakage, par)
            rows.append(Row(4, "Table 4.3", f"{name}: {sym} by BII at 1 min + Eq. (2.8) fit", "-",
                            stated, f"{stated:g}", getattr(brk, par), "round trip", CONVENTIONS,
                            "fitted to the model's own 1-min product (Tables 4.3-4.4 in); "
                            "the gap is the BII method's bias"))
    s, x, S, b = _kinetics("concentrate")
    broken = 1.0 - float(np.exp(-S[0] * 1.0))
    S_1mm = specific_rates(x, dataclasses.replace(s.rate, reference=1.0))[0]
    rows.append(Row(4, "§2.1.1.2 with §4.3.1", "concentrate: fraction of the top size broken at the "
                    "BII time (1 min; Eq. 2.1)", "-", 0.25, "20-30 %", broken, "check", CONVENTIONS,
                    f"BII wants 20-30 % broken (§2.1.1.2); with x0 = 1 mm it would be "
                    f"{1 - math.exp(-S_1mm):.3f}"))
    return rows


def rows_texture_fit() -> list[Row]:
    """delta0, eta (§4.3.3: 1.3, 1.6) recovered by least squares from grade distributions the model
    generated for the middling at Fig. 4.13's times and the four MLA size classes."""
    n = 8                                       # down to 0.052 mm: the finest MLA class (§4.2)
    base = _liberate_spec("middling")
    spec = dataclasses.replace(base, sieves_mm=sqrt2_sieves(0.59, n), size_feed=np.eye(n)[0])
    model, w0, _ = liberation_batch.build_liberation(spec)
    times = [1.0, 2.0, 4.0, 8.0]
    gd = grade_distribution_by_size(model.solve(w0, times))
    obs = [GradeObservation(t, j, gd[i, j]) for i, t in enumerate(times) for j in MLA_CLASSES]
    tex = spec.texture
    fit = fit_texture(spec.sieves_mm, spec.law, tex.D_lib_mm, tex.weights,
                      lambda tx: liberation_batch.build_feed(spec, tx)[0], obs, guess=(1.0, 1.0), grid=3,
                      class_size=tex.class_size, xatol=1e-4, fatol=1e-14)
    note = ("fitted to model-generated middling grade distributions (1, 2, 4, 8 min; four MLA "
            "classes) from start (1, 1); the thesis's MLA data are not tabulated")
    return [Row(4, "§4.3.3", "δ0 by least squares (Fig. 4.12 back-calculation)", "-", 1.3, "1.3",
                fit.delta0, "round trip", FEED_ASSUMED, note),
            Row(4, "§4.3.3", "η by least squares (Fig. 4.12 back-calculation)", "-", 1.6, "1.6",
                fit.eta, "round trip", FEED_ASSUMED, note)]


def rows_fig410() -> list[Row]:
    """Fig. 4.10: degree of liberation of the MLA-measured classes (Eq. 4.2 over the four classes),
    15 % to 40 % over 1-16 min.  The thesis does not say for which sample(s); read as the range
    over the three analysed samples."""
    L = {}
    for name in ("feed", "concentrate", "middling"):
        model, w0, _ = liberation_batch.build_liberation(_liberate_spec(name))
        w = model.solve(w0, [1.0, 16.0])[:, list(MLA_CLASSES), :]
        L[name] = degree_of_liberation(w)
    lo_name = min(L, key=lambda k: L[k][0])
    hi_name = max(L, key=lambda k: L[k][1])
    assumed = ("F", "S", "C")
    return [Row(4, "§4.3.2, Fig. 4.10", "degree of liberation of the four MLA classes, low end "
                "(lowest sample at 1 min)", "-", 0.15, "15 %", float(L[lo_name][0]), "prediction",
                assumed, f"{lo_name}; set mostly by the feed's own liberation, which the assumed "
                "feed puts near 0 for feed and middling (MLA found liberated particles, §4.3.2)"),
            Row(4, "§4.3.2, Fig. 4.10", "degree of liberation of the four MLA classes, high end "
                "(highest sample at 16 min)", "-", 0.40, "40 %", float(L[hi_name][1]), "prediction",
                assumed, hi_name)]


def rows_checks() -> list[Row]:
    spec = _liberate_spec("concentrate")
    k9 = _kinetics("concentrate")[1]
    rows = [
        Row(4, "§4.3.3", "minimum simulated particle size (13th sqrt(2) sieve from 0.59 mm)", "mm",
            0.0092, "about 0.0092", float(spec.sieves_mm[-1]), "check",
            note="the liberation examples' sink is below this sieve"),
        Row(4, "§4.2", "finest of the nine sqrt(2) sieves from 0.59 mm", "mm", 0.038, "0.038",
            float(k9[-1]), "check", note="0.59 / 2^4; 0.038 mm is the nominal 400-mesh sieve"),
        Row(4, "§4.3.1 with Table 4.1", "tailing magnetite grade if all its 6 % Fe is magnetite",
            "-", 0.08, "approximately 0.08", 0.06 / FE_IN_MAGNETITE, "check",
            note=f"Fe mass fraction of Fe3O4 = {FE_IN_MAGNETITE:.4f}"),
        Row(4, "Table 4.2", "mill volume (200 mm x 160 mm)", "cm3", 5024.0, "5024",
            mill_volume_m3(0.2, 0.16) * 1e6, "check", note="the thesis rounds pi to 3.14"),
    ]
    masses = {"feed": (2.20, 0.440), "concentrate": (2.33, 0.466), "middling": (2.06, 0.412),
              "tailing": (1.80, 0.360)}
    for name, (sg, m) in masses.items():
        rows.append(Row(4, "Table 4.2, §4.2", f"mass of injected {name} (U = 0.5, J = 0.2, SG {sg})",
                        "kg", m, f"{m:.3f}", rock_mass_kg(0.5, 0.2, 0.2, 0.16, sg * 1000.0), "check",
                        ("P",), "the thesis's masses are about U J 0.4 V SG: its SG acts as the "
                        "powder bed's bulk density (ratio 0.6 = 1 - powder-bed porosity)"))
    return rows


def sensitivity() -> list[dict]:
    """The concentrate's target under the other readings of the unstated conventions."""
    base = _liberate_spec("concentrate")
    out = []

    def add(label, spec, what):
        r = _target(spec)
        out.append({"reading": label, "varies": what, "time_min": r["time_min"], "p80_mm": r["p80_mm"],
                    "p80_at_38_mm": r["p80_at_mm"], "L_at_38": r["L_at"]})

    for ref in ("top", 1.0):
        for cs in ("upper", "geometric", "lower"):
            spec = dataclasses.replace(base, law=dataclasses.replace(base.law, reference=ref),
                                       texture=dataclasses.replace(base.texture, class_size=cs))
            lab = f"x0 = {'top class' if ref == 'top' else f'{ref:g} mm'}, d_p = {cs} sieve" \
                if cs != "geometric" else f"x0 = {'top class' if ref == 'top' else f'{ref:g} mm'}, " \
                                          "d_p = geometric mean"
            add(lab, spec, "rate reference, liberation class size")
    add("narrow feed (unliberated, two grade classes)", dataclasses.replace(base, grade_model="narrow"),
        "feed grade distribution")
    for parent in (2.0, 19.0):
        add(f"crushed feed from {parent:g} mm instead of 9.5 mm",
            dataclasses.replace(base, parent_size_mm=parent), "feed grade distribution")
    _, fg = liberation_batch.build_feed(base)
    common = np.asarray(fg).mean(0)
    add("one common feed for every D_lib (average of the crushed feeds)",
        dataclasses.replace(base, grade_model="explicit", grade_fractions=common.tolist()),
        "how D_lib enters the feed")
    for n in (12, 14):
        add(f"{n} classes (sink below {0.59 / math.sqrt(2) ** (n - 1):.4f} mm)",
            dataclasses.replace(base, sieves_mm=sqrt2_sieves(0.59, n), size_feed=np.eye(n)[0]),
            "finest simulated size")
    return out


# --------------------------------------------------------------------------
# Chapter 3
# --------------------------------------------------------------------------

BASE_SIZE_MM = 6.675      # §3.4.4 base case: top size, xE0 = 2 J mm/kg, E_b = 8.1 J/kg


def read_run_rate(run_dir) -> dict:
    """Headline S of the base-case class from RUN_DIR/analysis/rate.json (``pygrind rate``)."""
    p = Path(run_dir) / "analysis" / "rate.json"
    if not p.is_file():
        raise ReproduceError(f"--run {run_dir}: {p} not found; run `pygrind rate {run_dir}` first")
    try:
        d = json.loads(p.read_text())
        heads = d["headline"]
        best = min(heads, key=lambda h: abs(float(h["size_mm"]) / BASE_SIZE_MM - 1.0))
        nw = best["no_weakening"]
        S = float(nw["S_per_min"])
        ci = tuple(float(v) for v in nw["ci95_per_min"])
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as e:
        raise ReproduceError(f"--run {run_dir}: {p} has no headline -> [class] -> no_weakening -> "
                             f"S_per_min / ci95_per_min ({type(e).__name__}: {e})") from None
    notes = [f"class {best.get('size_class')} ({float(best['size_mm']):.4g} mm), 95 % interval "
             f"[{ci[0]:.3g}, {ci[1]:.3g}] /min"]
    if abs(float(best["size_mm"]) / BASE_SIZE_MM - 1.0) > 0.05:
        notes.append(f"no class near {BASE_SIZE_MM} mm in the run")
    mat = d.get("material") or {}
    if mat and not (mat.get("xE0_Jmm_per_kg") == 2.0 and mat.get("strength") == "constant"
                    and mat.get("Eb_J_per_kg") == 8.1):
        notes.append("the run's material is not the base case (xE0 = 2 J mm/kg, E_b = 8.1 J/kg)")
    cls = next((c for c in d.get("classes", []) if c.get("size_class") == best.get("size_class")), {})
    return {"S_per_min": S, "ci95_per_min": ci, "note": "; ".join(notes), "path": str(p),
            "S_eq320": cls.get("S_eq320"), "T_rec_s": d.get("T_rec_s")}


def rows_chapter3(run_dir=None) -> list[Row]:
    run = read_run_rate(run_dir) if run_dir is not None else None
    rows = []
    for src, label, val in (("§3.4.4, Eq. (3.20)", "S of the base case by Eq. (3.20)", 2.05),
                            ("§3.4.4, Fig. 3.13", "S of the base case, first-order slope", 2.07)):
        if run is None:
            rows.append(Row(3, src, label + " (6.675 mm, xE0 = 2 J mm/kg, E_b = 8.1 J/kg)", "1/min",
                            val, f"{val:g}", None, "DEM run", note="needs a DEM run: --run RUN_DIR "
                            "after `pygrind rate RUN_DIR`"))
        elif "3.20" in src and run.get("S_eq320") is not None:
            # Eq. (3.20) depends on the window it extrapolates (docs/rate.md): labelled with it
            rows.append(Row(3, src, label + f" on the run's {run['T_rec_s']:.3g} s window (6.675 mm, "
                            "xE0 = 2 J mm/kg, E_b = 8.1 J/kg)", "1/min", val, f"{val:g}", float(run["S_eq320"]),
                            "DEM run", (), f"Eq. (3.20) of {run['path']}; the thesis's window is not stated"))
        else:
            rows.append(Row(3, src, label + " (6.675 mm, xE0 = 2 J mm/kg, E_b = 8.1 J/kg)", "1/min",
                            val, f"{val:g}", run["S_per_min"], "DEM run",
                            (), f"headline S of {run['path']}: {run['note']}",
                            interval=run["ci95_per_min"]))
    rows += [
        Row(3, "§3.4.5.1-3.4.5.2", "threshold energy E_0 = xE0 / x at 6.675 mm, xE0 = 2 J mm/kg",
            "J/kg", 0.3, "about 0.3", float(threshold_energy(2.0, BASE_SIZE_MM)), "check"),
        Row(3, "§3.3.1, Eq. (3.5)", "breakage probability when E - E_0 = E_b", "-", 0.63,
            "approximately 63 %", float(breakage_probability(8.1 + 0.3, 0.3, 8.1)), "check"),
        Row(3, "§3.4.5.3, Eq. (3.28)", "speed of largest S by Austin's relation", "fraction of "
            "critical", 0.8, "about 0.8", speed_optimum(), "check"),
    ]
    return rows


def austin_values() -> list[dict]:
    """Austin's relative S (Eqs. 3.26-3.28) at the conditions §3.4.5 simulated, against its
    references (J = 0.2, U = 0.5; D = 0.2 m, d = 19.05 mm; phi = 0.7).  The thesis plots these
    curves (Figs. 3.26-3.36) without tabulating them, so there is nothing to compare with."""
    ref_fill = Condition(J=0.2, U=0.5, D_m=0.2, d_mm=25.4, phi=0.7)
    ref_diam = Condition(J=0.2, U=0.5, D_m=0.2, d_mm=19.05, phi=0.7)
    out = []
    for var, vals, ref, eq in (("J", [0.2, 0.3, 0.4, 0.5, 0.6], ref_fill, "3.26"),
                               ("U", [0.5, 0.7, 0.9, 1.1, 1.3], ref_fill, "3.26"),
                               ("D_m", [0.2, 0.3, 0.4, 0.5], ref_diam, "3.27"),
                               ("d_mm", [19.05, 25.4, 31.75, 38.1, 44.45], ref_diam, "3.27"),
                               ("phi", [0.5, 0.6, 0.7, 0.8, 0.9], ref_fill, "3.28")):
        rel = relative_curve(var, vals, ref, "dry")
        out.append({"variable": var, "equation": f"Eq. ({eq})", "values": vals,
                    "relative_S": [float(v) for v in rel], "reference": dataclasses.asdict(ref)})
    return out


NOT_RECOMPUTABLE = [
    ("Table 4.5", "liberation sizes D_lib", "needs the per-particle grain-size distribution of "
     "Fig. 4.11 (not tabulated); used as inputs"),
    ("Fig. 4.14", "coefficient of determination 0.9004 of the degree of liberation",
     "needs the MLA measurements"),
    ("Table 4.4", "A = 0.295 for every grade, alpha", "needs the measured size distributions of "
     "Fig. 4.4; used as inputs (a least-squares fit of the model's own output returns them exactly)"),
    ("§3.4.4", "slopes -0.90 / -0.97 of S against E_inf, alpha against chi with slope 1",
     "need DEM runs over the material parameters (pygrind's sweep commands)"),
]


# --------------------------------------------------------------------------
# Assembly and output
# --------------------------------------------------------------------------

def build(run_dir=None, with_sensitivity: bool = True) -> dict:
    """All rows plus the conventions, the sensitivity table and Austin's values."""
    t0 = time.perf_counter()
    timings = {}
    rows: list[Row] = []

    def timed(name, f):
        t = time.perf_counter()
        r = f()
        timings[name] = time.perf_counter() - t
        return r

    target_rows, target_info = timed("liberation target", rows_liberation_target)
    rows += target_rows
    rows += timed("crossover", rows_crossover)
    rows += timed("Fig. 4.10", rows_fig410)
    rows += timed("delta0/eta fit", rows_texture_fit)
    rows += timed("BII", rows_bii)
    rows += timed("checks", rows_checks)
    rows += timed("chapter 3", lambda: rows_chapter3(run_dir))
    sens = timed("sensitivity", sensitivity) if with_sensitivity else []
    return {"command": "scripts/reproduce_thesis.py" + (f" --run {run_dir}" if run_dir else ""),
            "conventions": target_info["conventions"], "rows": rows, "sensitivity": sens,
            "austin": austin_values(), "not_recomputable": NOT_RECOMPUTABLE,
            "timings_s": timings, "elapsed_s": time.perf_counter() - t0}


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan"
    return f"{v:.{digits}g}"


def markdown(res: dict) -> str:
    c = res["conventions"]
    ref = "top class (S_1 = A)" if c["rate_reference"] == "top" else f"{c['rate_reference']} mm"
    lines = [
        "# Lee (2022): thesis numbers beside pygrind",
        "",
        f"Generated by `{res['command']}`. Conventions of the examples (docs/chapter4.md): rate "
        f"reference x0 = {ref}, x_i = {c['rate_class_size']} sieve; d_p, d_p' of Eqs. (2.13)-(2.22) = "
        f"{c['liberation_class_size']} sieve; feed grade distribution `{c['grade_model']}` from "
        f"{c['parent_size_mm']} mm; {c['n_classes']} sqrt(2) classes.",
        "",
        "| # | ch. | source | quantity | unit | thesis | pygrind | ratio | kind | assumed | note |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(res["rows"], 1):
        tol = "" if r.within_tolerance is None else (" (within ±%d %%)" % round(r.tolerance_rel * 100)
                                                    if r.within_tolerance else " (OUTSIDE ±%d %%)"
                                                    % round(r.tolerance_rel * 100))
        lines.append(f"| {i} | {r.chapter} | {r.source} | {r.quantity} | {r.unit} | {r.thesis_text} | "
                     f"{_fmt(r.pygrind)} | {_fmt(r.ratio, 3)}{tol} | {r.kind} | {', '.join(r.assumed)} | "
                     f"{r.note} |")
    lines += ["", "Assumed inputs (the thesis does not state them):", ""]
    lines += [f"- {k}: {v}." for k, v in ASSUMPTIONS.items()]
    lines += ["", "Kinds: prediction = a result the thesis reports, computed from its inputs; round trip "
              "= a thesis input recovered by the thesis's method from data the model generated (tests "
              "the method and conventions, not the thesis's data); check = arithmetic on stated inputs; "
              "DEM run = read from `--run RUN_DIR`."]
    if res["sensitivity"]:
        lines += ["", "## Concentrate target under other readings of the unstated conventions", "",
                  "Thesis: ≈ 38 min, ≈ 0.060 mm. Everything else as in the examples.", "",
                  "| reading | varies | time to 80 % (min) | P80 then (mm) | P80 at 38 min (mm) | "
                  "liberation at 38 min |", "|---|---|---|---|---|---|"]
        for s in res["sensitivity"]:
            lines.append(f"| {s['reading']} | {s['varies']} | {s['time_min']:.2f} | {s['p80_mm']:.4f} | "
                         f"{s['p80_at_38_mm']:.4f} | {s['L_at_38']:.3f} |")
    lines += ["", "## Austin's relations at the conditions of §3.4.5 (relative S; no thesis values to "
              "compare: Figs. 3.26-3.36 plot them)", "", "| variable | equation | values | relative S |",
              "|---|---|---|---|"]
    for a in res["austin"]:
        lines.append(f"| {a['variable']} | {a['equation']} | {', '.join(f'{v:g}' for v in a['values'])} | "
                     f"{', '.join(f'{v:.3f}' for v in a['relative_S'])} |")
    lines += ["", "## Stated but not recomputable here", ""]
    lines += [f"- {src}: {what}: {why}." for src, what, why in res["not_recomputable"]]
    lines += ["", f"Elapsed {res['elapsed_s']:.1f} s."]
    return "\n".join(lines) + "\n"


def to_json(res: dict) -> dict:
    d = dict(res)
    d["rows"] = [r.as_dict() for r in res["rows"]]
    d["not_recomputable"] = [dict(zip(("source", "quantity", "why"), t)) for t in res["not_recomputable"]]
    return d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "runs" / "reproduce_thesis"),
                    help="output folder for table.md and table.json (default runs/reproduce_thesis/)")
    ap.add_argument("--run", default=None, metavar="RUN_DIR",
                    help="DEM run folder with analysis/rate.json (from `pygrind rate RUN_DIR`)")
    ap.add_argument("--no-sensitivity", action="store_true",
                    help="skip the table of other convention readings")
    a = ap.parse_args(argv)
    try:
        if a.run is not None:
            read_run_rate(a.run)               # fail early, before the computations
        res = build(a.run, with_sensitivity=not a.no_sensitivity)
    except ReproduceError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    md = markdown(res)
    (out / "table.md").write_text(md)
    (out / "table.json").write_text(json.dumps(to_json(res), indent=2, default=float))
    print(md)
    print(f"wrote {out / 'table.md'} and {out / 'table.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
