"""Scale-up analysis of a sweep folder (Lee 2022, §3.4.5-3.4.6, Figs. 3.22-3.51).

For every complete point with collision energies the top-size class's histories are read
(:func:`pygrind.breakage.histories.load_histories`) and S is computed for every material of the
grid xE0 x E_b: the headline S on the real record with its time-block jackknife interval and drift
(:func:`pygrind.breakage.headline.headline_rate`; columns S_per_min, S_ci95_lo_per_min,
S_ci95_hi_per_min, S_se_per_min, S_drift), the material in columns xE0_Jmm_per_kg and Eb_J_per_kg,
Eq. (3.20) as a secondary column (S_eq320_per_min), and optionally the first-order slope with
Tavares-King weakening (Eqs. 3.9-3.12).  The same DEM energies serve every
material (§3.4.5: machine- and material-dependent factors apart).

Relative S: S(point) / S(reference point with the same lifter height), next to Austin's
Eqs. (3.26)-(3.28) normalised to the same reference (:mod:`pygrind.scaleup.austin`); its 95 %
interval (rel_S_lo/hi) combines the two points' standard errors as independent (first order).  Across lifters,
``rel_S_global`` divides by the reference point of ``reference_lifter_mm`` (12 mm, the base case).

:func:`scaleup` returns a :class:`ScaleupResult`; its ``save()`` writes (SWEEP_DIR/scaleup/): scaleup.csv (one row per point and material), energy_distribution.csv,
scaleup.json, and figures: energy distributions per condition (Figs. 3.23/3.25/3.29/3.31/3.35 and,
per lifter, 3.38/3.41/3.44/3.47/3.50), first-order plots (Figs. 3.26a...) and relative S against the
empirical curve (Figs. 3.26b/3.27b/3.32b/3.33b/3.36b, 3.39/3.42/3.45/3.48/3.51), drawn on
matplotlib Figures through :mod:`pygrind.figures` (no pyplot: a notebook's backend is left alone).
"""
from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib import colormaps

from ..breakage.cyclic import S_eq320_many, class_rates, survival_no_weakening, time_grid_s
from ..breakage.headline import ConvergenceWarning, headline_rate
from ..breakage.histories import Histories, load_histories
from ..breakage.params import Material
from ..config import load_config
from ..errors import UserError
from ..figures import render
from ..fileio import ATOMIC_PARTS, atomic_write_json, atomic_write_text, claim_output_dir, read_json_object
from ..quantities import G_ACC, mill_quantities
from ..runfolder import wall_time_s
from ..validation import check_array, check_type, interval
from .austin import Condition, austin_factor, wet_dry_coefficient
from .spec import LIFTER_KEY
from .status import refresh_status

AUSTIN_VAR = {"balls.filling_J": ("J", 1.0), "rock.filling_U": ("U", 1.0), "mill.diameter_mm": ("D_m", 1e-3),
              "balls.diameter_mm": ("d_mm", 1.0), "mill.speed_fraction": ("phi", 1.0)}
AXIS_LABEL = {"balls.filling_J": "formal ball filling J (-)", "rock.filling_U": "formal powder filling U (-)",
              "mill.diameter_mm": "mill diameter D (m)", "balls.diameter_mm": "ball diameter d (mm)",
              "mill.speed_fraction": "fraction of critical speed phi (-)",
              "mill.lifter_height_mm": "lifter height (mm)"}
AUSTIN_EQ = {"balls.filling_J": "Eq. 3.26", "rock.filling_U": "Eq. 3.26", "mill.diameter_mm": "Eq. 3.27",
             "balls.diameter_mm": "Eq. 3.27", "mill.speed_fraction": "Eq. 3.28"}
#: most materials (xE0 x E_b pairs) of one scale-up: each is a headline S per point
MAX_MATERIALS = 400
#: what `scaleup` writes into its folder (ScaleupResult.save)
SCALEUP_OUTPUTS = ("scaleup.csv", "energy_distribution.csv", "scaleup.json", "energy_*.png", "first_order_*.png",
                   "relative_S_*.png", ATOMIC_PARTS)
ENERGY_BINS_J_PER_KG = np.logspace(-4, 2, 61)     # 10 bins per decade, 1e-4 .. 100 J/kg
XE0, EB = "xE0_Jmm_per_kg", "Eb_J_per_kg"          # the material columns of the table
UNITS = {"S_*_per_min": "1/min", "xE0_Jmm_per_kg": "J*mm/kg", "Eb_J_per_kg": "J/kg", "rel_S*": "-",
         "austin_rel*": "-", "x": "the varied value in Austin's units (J, U, phi -; D_m m; d_mm mm)",
         "*_s": "s", "*_mm": "mm", "D_m": "m", "eff_energy_rate_J_per_kg_s": "J/kg/s"}


@dataclass(frozen=True)
class MaterialSet:
    """One material of the grid: threshold xE0 (J*mm/kg) and constant strength E_b (J/kg)."""
    xE0_Jmm_per_kg: float
    Eb_J_per_kg: float

    def material(self, gamma_D: float | None = None) -> Material:
        return Material(xE0_Jmm_per_kg=self.xE0_Jmm_per_kg, strength="constant", Eb_J_per_kg=self.Eb_J_per_kg,
                        gamma_D=gamma_D)

    @property
    def label(self) -> str:
        return f"xE0 {self.xE0_Jmm_per_kg:g}, Eb {self.Eb_J_per_kg:g}"


def material_grid(xE0, Eb) -> list[MaterialSet]:
    """Every (xE0, E_b) pair; each validated by :class:`pygrind.breakage.params.Material`."""
    xs, es = (check_array(name, check_type(name, v, (list, tuple, np.ndarray), "a list of numbers"),
                          interval("(-inf, inf)")) for name, v in (("xE0", xE0), ("Eb", Eb)))
    if xs.size * es.size > MAX_MATERIALS:
        raise UserError(f"xE0 x Eb = {xs.size} x {es.size} materials; allowed at most {MAX_MATERIALS}")
    out = [MaterialSet(float(x), float(e)) for x in xs for e in es]
    for m in out:
        m.material()
    return out


def energy_distribution(h: Histories, bins=ENERGY_BINS_J_PER_KG) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collision frequency per rock and second in each energy bin (Fig. 3.7 style) and at or above E.

    Returns (bin centres J/kg (geometric), frequency per bin 1/(rock s), cumulative >= lower edge)."""
    counts, _ = np.histogram(h.ev_E, bins=bins)
    norm = h.n_rocks * h.T_rec_s
    freq = counts / norm
    cum = np.cumsum(counts[::-1])[::-1] / norm
    return np.sqrt(bins[:-1] * bins[1:]), freq, cum


def effective_energy_rate(h: Histories, E0_J_per_kg: float) -> float:
    """Sum over collisions of (E - E_0)^+ per rock and second (J/kg/s): the quantity Eq. (3.21) scales
    with; the thesis quotes it to explain Fig. 3.51 (0.352, 0.350, 0.325 J/kg/s)."""
    return float(np.maximum(h.ev_E - E0_J_per_kg, 0.0).sum() / (h.n_rocks * h.T_rec_s))


def plausible_energy_bound_J_per_kg(cfg) -> float:
    """A generous upper bound of the energy one rock can receive in one collision (J/kg).

    The fastest body in the mill moves at most at the shell speed omega R plus free fall over D,
    v = omega R + sqrt(2 g D); a ball of mass m_b hitting a rock of mass m_r can give it at most
    (1/2) m_b v^2 / m_r, a rock-rock or rock-wall contact (1/2) v^2 per kg.  Ten times the larger
    of the two: an event above it means broken energy data, not a hard collision."""
    d = mill_quantities(cfg)
    R = d.D / 2.0
    v = d.omega * R + math.sqrt(2 * G_ACC * d.D)
    m_rock = float(np.min(d.rock_masses))
    return 10.0 * 0.5 * v * v * (1.0 + d.ball_mass / m_rock)


def check_energies(h: Histories, bound_J_per_kg: float) -> str | None:
    """None if every recorded energy is finite and below the bound, else what is wrong."""
    E = h.ev_E
    bad = ~np.isfinite(E) | (E > bound_J_per_kg)
    if bad.any():
        return (f"{int(bad.sum())} of {len(E)} recorded energies are not finite or above the plausible "
                f"bound {bound_J_per_kg:.3g} J/kg (max {np.nanmax(np.where(np.isfinite(E), E, np.nan)):.3g}, "
                f"{int((~np.isfinite(E)).sum())} not finite): broken energy data in {h.source}")
    return None


@dataclass
class PointData:
    name: str
    lifter_mm: float
    reference: str
    overrides: dict[str, Any]
    condition: Condition
    hist: Histories
    run_code: str | None = None          # summary.json "code" -> "run_code" (pygrind.provenance)
    git: str | None = None
    wall_s: float = math.nan             # wall time of the point's run (settle + rotate, s)
    durations_s: dict = field(default_factory=dict)   # settle, stabilization, record (summary.json)


@dataclass
class ScaleupResult:
    """What `pygrind scaleup` computes for a sweep folder (S in 1/min, energies in J/kg, xE0 in J*mm/kg).

    ``table``: one row per (point, material); ``energy``: the collision-energy distribution per
    point; ``survival``: w1(t)/w1(0) of the main material per point (the first-order plots);
    ``save(folder)``: scaleup.csv, energy_distribution.csv, scaleup.json and the figures (what the
    command writes); ``plot(target)``: the figures into a folder, Axes, or new Figures;
    ``to_dict()``: scaleup.json; ``report()``: the text the command prints."""
    sweep_dir: Path
    vary_keys: list[str]
    materials: list[MaterialSet]
    table: pd.DataFrame                 # one row per (point, material)
    energy: pd.DataFrame                # energy distribution per point
    survival: pd.DataFrame              # first-order curves of the main material per point
    skipped: dict[str, str]             # point -> reason
    c: float = 1.2
    reference_lifter_mm: float | None = None
    out_dir: Path | None = None         # set by save()
    figures: list[str] = field(default_factory=list)   # written by save()

    @property
    def key(self) -> str | None:
        """The varied key on the figures' x axis (the sweep's first varied key)."""
        return self.vary_keys[0] if self.vary_keys else None

    @property
    def main_material(self) -> "MaterialSet":
        return _main_material(self.materials)

    def to_dict(self) -> dict:
        """The content of scaleup.json."""
        return {"sweep_dir": str(self.sweep_dir), "out_dir": str(self.out_dir) if self.out_dir else None,
                "vary_keys": self.vary_keys,
                "materials": [dataclasses.asdict(m) for m in self.materials], "c": self.c,
                "reference_lifter_mm": self.reference_lifter_mm, "skipped": self.skipped,
                "figures": self.figures, "units": dict(UNITS),
                "rows": json.loads(self.table.to_json(orient="records"))}

    def save(self, folder: str | Path | None = None, figures: bool = True) -> Path:
        """Write scaleup.csv, energy_distribution.csv, scaleup.json and (with figures) the figures
        into folder (default SWEEP_DIR/scaleup); returns the path of scaleup.json."""
        out = claim_output_dir(folder if folder is not None else self.sweep_dir / "scaleup", SCALEUP_OUTPUTS)
        self.out_dir = out
        atomic_write_text(out / "scaleup.csv", self.table.to_csv(index=False))
        atomic_write_text(out / "energy_distribution.csv", self.energy.to_csv(index=False))
        self.figures = list(self.plot(out)) if figures else []
        return atomic_write_json(out / "scaleup.json", self.to_dict(), default=float)

    def _panels(self) -> list[tuple]:
        tag = (self.key or "point").split(".")[-1]
        nl = max(1, len(self.lifters))
        panels = [(f"energy_{tag}.png", (5 * nl, 4), nl, lambda axs: draw_energy(axs, self)),
                  (f"first_order_{tag}.png", (5 * nl, 4), nl, lambda axs: draw_first_order(axs, self)),
                  (f"relative_S_{tag}.png", (5 * nl, 4), nl, lambda axs: draw_relative(axs, self))]
        if nl > 1:
            panels.append((f"lifters_{tag}.png", (5.5, 4), 1, lambda ax: draw_lifters(ax, self)))
        return panels

    @property
    def lifters(self) -> list[float]:
        return sorted(set(float(x) for x in self.table["lifter_mm"])) if len(self.table) else []

    def plot(self, target=None):
        """The figures: energy distributions per condition (Figs. 3.23/3.25/3.29/3.31/3.35; per
        lifter 3.38...3.50), first-order plots (Figs. 3.26a...), relative S against Austin's curve
        (Figs. 3.26b...3.36b, 3.39...3.51) and, with several lifters, the lifters side by side: into a
        folder (PNGs, their paths returned), into Axes (one per lifter for each figure, in order),
        or as new Figures (target None).  See pygrind.figures.render."""
        return render(target, self._panels())

    def report(self, materials: list[MaterialSet] | None = None) -> str:
        """Relative-S tables per lifter height, Austin's relation side by side."""
        mats = materials or self.materials
        key = self.key
        lines = []
        for lift, g in self.table.groupby("lifter_mm"):
            lines.append(f"lifter {lift:g} mm" + (f" - relative S vs {key} (reference {g['reference'].iloc[0]})"
                                                   if key else ""))
            head = f"{'point':>22} {'Austin':>7} " + " ".join(f"{m.label:>17}" for m in mats)
            lines.append(head)
            ref_rows = g[g["point"] == g["reference"]].set_index([XE0, EB])
            lines.append(f"{'S_ref (1/min)':>22} {'':>7} " + " ".join(
                f"{ref_rows.loc[(m.xE0_Jmm_per_kg, m.Eb_J_per_kg), 'S_per_min']:17.4g}"
                if (m.xE0_Jmm_per_kg, m.Eb_J_per_kg) in ref_rows.index else f"{'-':>17}" for m in mats))
            for name, gp in g.groupby("point", sort=False):
                row = gp.set_index([XE0, EB])
                cells = [_rel_cell(row.loc[(m.xE0_Jmm_per_kg, m.Eb_J_per_kg)])
                         if (m.xE0_Jmm_per_kg, m.Eb_J_per_kg) in row.index else f"{'-':>17}" for m in mats]
                lines.append(f"{name:>22} {gp['austin_rel'].iloc[0]:7.3f} " + " ".join(cells)
                             + _point_note(gp, _main_material(mats)))
            lines.append("")
        if self.skipped:
            lines.append("skipped: " + "; ".join(f"{k}: {v}" for k, v in self.skipped.items()))
        if self.out_dir is not None:
            lines.append(f"wrote {self.out_dir / 'scaleup.csv'}, {self.out_dir / 'scaleup.json'}, "
                         f"{len(self.figures)} figure(s) in {self.out_dir}")
        return "\n".join(lines)


def _point_note(gp: pd.DataFrame, m: "MaterialSet") -> str:
    """'  S 11.4 1/min +-7.6 %, 14 min' of one point: the main material's headline S, its 95 %
    half-width and the point's wall time."""
    row = gp[(gp[XE0] == m.xE0_Jmm_per_kg) & (gp[EB] == m.Eb_J_per_kg)]
    if row.empty or not {"S_ci95_lo_per_min", "S_ci95_hi_per_min"} <= set(row):
        return ""
    r = row.iloc[0]
    hw = ((r["S_ci95_hi_per_min"] - r["S_ci95_lo_per_min"]) / 2 / r["S_per_min"] if r["S_per_min"] > 0
          else math.nan)
    wall = r.get("wall_time_s", math.nan)
    return (f"  S {r['S_per_min']:.3g} 1/min +-{hw:.1%}" + (f", {wall / 60:.0f} min" if wall == wall and wall > 0
                                                              else ""))


def _rel_cell(r) -> str:
    """'rel [lo-hi]' of one table row, 17 characters."""
    if "rel_S_lo" in r and np.isfinite(r["rel_S_lo"]) and r["point"] != r["reference"]:
        return f"{r['rel_S']:.3f} [{r['rel_S_lo']:.2f}-{r['rel_S_hi']:.2f}]".rjust(17)
    return f"{r['rel_S']:17.3f}"


def top_class(h: Histories) -> Histories:
    """The rocks of the top sqrt(2) size class, (top / sqrt 2, top] by diameter (§3.1: the feed's
    sizes top * 2^(-0.1 k) all lie in it).  Chosen by diameter, not by the stored size_class label,
    so S means the same whatever labelling the energy extraction used."""
    top = float(h.top_size_mm)
    idx = np.flatnonzero((h.diameter_mm > top / math.sqrt(2.0) * (1 + 1e-9)) & (h.diameter_mm <= top * (1 + 1e-9)))
    if len(idx) == 0:
        raise UserError(f"{h.source}: no rock in the top size class ({top / math.sqrt(2):.4g}, {top:.4g}] mm")
    return h.select(idx)


def _load_points(sweep_dir: Path, doc: dict) -> tuple[list[PointData], dict[str, str]]:
    pts, skipped = [], {}
    for p in doc["points"]:
        if p["status"] != "complete":
            skipped[p["name"]] = f"status {p['status']}"
            continue
        pdir = sweep_dir / p["dir"]
        cfg = load_config(sweep_dir / p["condition"])
        if cfg.energy.mode == "off":
            skipped[p["name"]] = "energy.mode = off (no energy.h5)"
            continue
        try:
            h = load_histories(pdir)
        except UserError as e:
            skipped[p["name"]] = str(e)
            continue
        why = check_energies(h, plausible_energy_bound_J_per_kg(cfg))
        if why:
            skipped[p["name"]] = why
            continue
        summ = read_json_object(pdir / "summary.json", "run summary")
        code = summ.get("code") or {}
        pts.append(PointData(p["name"], float(p["lifter_mm"]), p["reference"], p["overrides"],
                             Condition.from_config(cfg), top_class(h), code.get("run_code"), code.get("git"),
                             wall_time_s(summ), summ.get("durations_s") or {}))
    return pts, skipped


def check_same_code(points: list[PointData]) -> str:
    """The one run-code fingerprint of all points (pygrind.provenance); UserError naming the points
    of each fingerprint when they differ, or when a point's summary.json records none."""
    groups: dict[str, list[str]] = {}
    for p in points:
        groups.setdefault(p.run_code or "none recorded", []).append(p.name)
    if len(groups) == 1 and "none recorded" not in groups:
        return next(iter(groups))
    desc = "; ".join(f"{k}: {', '.join(v[:6])}{' ...' if len(v) > 6 else ''}" for k, v in groups.items())
    raise UserError(f"the points were run by different versions of pygrind's run code ({desc}); a "
                    f"table compares only points of one version: rerun the others (move their folders "
                    f"aside and `pygrind sweep` again)")


def point_rates(points: list[PointData], materials: list[MaterialSet], gamma_D: float | None = None) -> pd.DataFrame:
    """S (1/min) of every point's top class for every material: Eq. (3.20), and optionally the
    first-order slope with weakening (Eqs. 3.9-3.12 per collision, `class_rates`)."""
    rows = []
    for p in points:
        mats = [m.material() for m in materials]
        S320 = S_eq320_many(p.hist, mats)
        for m, mat, s in zip(materials, mats, S320):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                hr = headline_rate(p.hist, mat)
            r = {"point": p.name, "lifter_mm": p.lifter_mm, "reference": p.reference, **p.overrides,
                 **dataclasses.asdict(p.condition), XE0: m.xE0_Jmm_per_kg, EB: m.Eb_J_per_kg,
                 "S_per_min": hr.S_per_min, "S_ci95_lo_per_min": hr.ci95_per_min[0],
                 "S_ci95_hi_per_min": hr.ci95_per_min[1], "S_se_per_min": hr.se_per_min, "S_drift": hr.drift,
                 "S_converged": hr.converged,
                 "S_eq320_per_min": float(s), "top_class_mm": float(p.hist.class_size_mm(0)), "n_rocks": p.hist.n_rocks, "n_events": p.hist.n_events,
                 "T_rec_s": p.hist.T_rec_s, "stabilization_s": p.durations_s.get("stabilization", np.nan),
                 "wall_time_s": p.wall_s, "run_code": p.run_code, "git": p.git,
                 "eff_energy_rate_J_per_kg_s": effective_energy_rate(p.hist, m.xE0_Jmm_per_kg /
                                                                     float(p.hist.class_size_mm(0)))}
            if gamma_D is not None:
                hist = dataclasses.replace(p.hist, size_class=np.zeros(p.hist.n_rocks, int))
                cr = class_rates(hist, m.material(gamma_D), classes=[0], weakening_methods=("collision",))[0]
                r["S_weak_per_min"] = cr.S_slope_weak
            rows.append(r)
    return pd.DataFrame(rows)


def global_references(points: list[PointData], reference_lifter_mm: float | None) -> dict[str, str]:
    """Point -> the reference point of the reference lifter height with the same other overrides."""
    if reference_lifter_mm is None:
        return {}
    by_over = {json.dumps({k: v for k, v in q.overrides.items() if k != LIFTER_KEY}, sort_keys=True): q.name
               for q in points if q.lifter_mm == reference_lifter_mm}
    refs = {q.name: q for q in points}
    out = {}
    for p in points:
        r = refs.get(p.reference)
        if r is not None:
            key = json.dumps({k: v for k, v in r.overrides.items() if k != LIFTER_KEY}, sort_keys=True)
            if key in by_over:
                out[p.name] = by_over[key]
    return out


def relative_table(rates: pd.DataFrame, conditions: dict[str, Condition], c: float,
                   global_refs: dict[str, str] | None = None) -> pd.DataFrame:
    """Add S_ref, rel_S (per lifter), austin_rel (Eqs. 3.26-3.28 / reference) and the global columns."""
    t = rates.copy()
    idx = ["point", XE0, EB]
    key = t.set_index(idx)["S_per_min"]
    ref_S = np.array([key.get((r, x, e), np.nan) for r, x, e in zip(t["reference"], t[XE0], t[EB])])
    t["S_ref_per_min"] = ref_S
    with np.errstate(divide="ignore", invalid="ignore"):
        t["rel_S"] = np.where(ref_S > 0, t["S_per_min"] / ref_S, np.nan)
    if "S_se_per_min" in t:      # 95 % interval of the ratio, the two points' errors taken as independent
        se = t.set_index(idx)["S_se_per_min"]
        ref_se = np.array([se.get((r, x, e), np.nan) for r, x, e in zip(t["reference"], t[XE0], t[EB])])
        with np.errstate(divide="ignore", invalid="ignore"):
            rel_se = t["rel_S"] * np.sqrt((t["S_se_per_min"] / t["S_per_min"]) ** 2 + (ref_se / ref_S) ** 2)
        t["rel_S_lo"] = t["rel_S"] - 1.96 * rel_se
        t["rel_S_hi"] = t["rel_S"] + 1.96 * rel_se
    fac = {n: austin_factor(cnd, c) for n, cnd in conditions.items()}
    t["austin_rel"] = [fac[p] / fac[r] if r in fac else np.nan for p, r in zip(t["point"], t["reference"])]
    # across lifters: the reference point of the reference lifter with the same other values
    gref = global_refs or {}
    g_S = np.array([key.get((gref.get(p), x, e), np.nan) for p, x, e in zip(t["point"], t[XE0], t[EB])])
    with np.errstate(divide="ignore", invalid="ignore"):
        t["rel_S_global"] = np.where(g_S > 0, t["S_per_min"] / g_S, np.nan)
    t["austin_rel_global"] = [fac[p] / fac[gref[p]] if gref.get(p) in fac else np.nan for p in t["point"]]
    if "S_weak_per_min" in t:
        kw = t.set_index(idx)["S_weak_per_min"]
        rw = np.array([kw.get((r, x, e), np.nan) for r, x, e in zip(t["reference"], t[XE0], t[EB])], float)
        with np.errstate(divide="ignore", invalid="ignore"):
            t["rel_S_weak"] = np.where(rw > 0, t["S_weak_per_min"].astype(float) / rw, np.nan)
    return t


def _x_of(over: dict, cond: Condition, key: str | None) -> float:
    if key is None:
        return 0.0
    if key in AUSTIN_VAR:
        name, _ = AUSTIN_VAR[key]
        return getattr(cond, name)
    return float(over.get(key, np.nan))


def scaleup(sweep_dir: str | Path, xE0=None, Eb=None, c=None, gamma_D: float | None = None,
            reference_lifter_mm: float | None = None) -> ScaleupResult:
    """S per point of a sweep folder and material, relative S against Austin's Eqs. (3.26)-(3.28)
    with its 95 % interval, the energy distributions and first-order curves (`pygrind scaleup`;
    ``.save()`` writes what the command writes).  The points' status is read from their run folders
    now (sweep.json may lag behind a point that just finished).  xE0, Eb, c, reference_lifter_mm:
    None takes the sweep's [analysis]."""
    sd = Path(check_type("sweep_dir", sweep_dir, (str, Path), "the path of a sweep folder"))
    doc = refresh_status(sd)
    an = doc.get("analysis", {})
    mats = material_grid(xE0 if xE0 is not None else an.get("xE0", [0.0, 2.0, 6.0]),
                         Eb if Eb is not None else an.get("Eb", [8.1, 16.2]))
    cin = c if c is not None else an.get("c", "dry")
    if isinstance(cin, str) and cin not in ("dry", "wet"):
        try:
            cin = float(cin)
        except ValueError:
            pass
    cval = wet_dry_coefficient(cin)
    ref_lift = reference_lifter_mm if reference_lifter_mm is not None else an.get("reference_lifter_mm", 12.0)
    points, skipped = _load_points(sd, doc)
    if not points:
        raise UserError(f"{sd}: no complete point with collision energies to analyse"
                        + (f" ({'; '.join(f'{k}: {v}' for k, v in skipped.items())})" if skipped else ""))
    names = {p.name for p in points}
    for p in [q for q in points if q.reference not in names]:
        skipped[p.name] = (f"reference point {p.reference} of {p.name} cannot be analysed "
                           f"({skipped.get(p.reference, 'not in the sweep')}); finish it (`pygrind sweep` "
                           f"resumes) or choose another [reference]")
    points = [q for q in points if q.reference in names]
    if not points:
        raise UserError(f"{sd}: no point with an analysable reference point: "
                        + "; ".join(f"{k}: {v}" for k, v in skipped.items()))
    check_same_code(points)
    lifts = {p.lifter_mm for p in points}
    ref_lift = ref_lift if ref_lift in lifts else (sorted(lifts)[len(lifts) // 2] if lifts else None)
    rates = point_rates(points, mats, gamma_D)
    conds = {p.name: p.condition for p in points}
    table = relative_table(rates, conds, cval, global_references(points, ref_lift))
    vary_keys = list(doc.get("vary_keys") or [])
    key = vary_keys[0] if vary_keys else None
    over = {q.name: q.overrides for q in points}
    table["x"] = [_x_of(over[n], conds[n], key) for n in table["point"]]
    table = table.sort_values(["lifter_mm", "x", XE0, EB], kind="stable").reset_index(drop=True)
    erows = []
    for p in points:
        ec, fr, cum = energy_distribution(p.hist)
        for e, f, cu in zip(ec, fr, cum):
            erows.append({"point": p.name, "lifter_mm": p.lifter_mm, "x": _x_of(p.overrides, p.condition, key),
                          "E_J_per_kg": e, "freq_per_rock_s": f, "cum_freq_per_rock_s": cu})
    return ScaleupResult(sd, vary_keys, mats, table, pd.DataFrame(erows),
                         survival_curves(points, _main_material(mats), key), skipped, cval, ref_lift)


def survival_curves(points: list[PointData], main: MaterialSet, key: str | None, n: int = 61) -> pd.DataFrame:
    """w1(t)/w1(0) without weakening of every point for the main material (Eq. 2.2's first-order
    plot), on one time grid per lifter height: to where the slowest point has fallen to 0.1."""
    mat = main.material()
    rows = []
    for lift in sorted({p.lifter_mm for p in points}):
        sel = [q for q in points if q.lifter_mm == lift]
        t_end = min(float(time_grid_s(q.hist, mat, w_end=0.1)[-1]) for q in sel)
        t = np.linspace(0.0, t_end, n)
        for p in sel:
            w = survival_no_weakening(p.hist, mat, t)
            x = _x_of(p.overrides, p.condition, key)
            rows += [{"point": p.name, "lifter_mm": lift, "x": x, "t_min": tt / 60, "w1_rel": ww}
                     for tt, ww in zip(t, w)]
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- figures
def _main_material(mats: list[MaterialSet]) -> MaterialSet:
    for m in mats:
        if m.xE0_Jmm_per_kg == 2.0 and m.Eb_J_per_kg == 8.1:
            return m
    return mats[0]


def _austin_line(key: str, xs: np.ndarray, ref: Condition, c: float) -> np.ndarray:
    name = AUSTIN_VAR[key][0]
    f0 = austin_factor(ref, c)
    return np.array([austin_factor(dataclasses.replace(ref, **{name: float(x)}), c) / f0 for x in xs])


def _condition_of(res: ScaleupResult, point: str) -> Condition:
    r = res.table[res.table["point"] == point].iloc[0]
    return Condition(J=float(r["J"]), U=float(r["U"]), D_m=float(r["D_m"]), d_mm=float(r["d_mm"]),
                     phi=float(r["phi"]))


def _axes(axs) -> list:
    return list(np.atleast_1d(np.asarray(axs, dtype=object)).ravel())


def draw_energy(axs, res: ScaleupResult) -> None:
    """Collision frequency per rock and second per energy bin, one curve per point, one Axes per
    lifter height (Figs. 3.23, 3.25, 3.29, 3.31, 3.35; 3.38, 3.41, 3.44, 3.47, 3.50)."""
    main = res.main_material
    e = res.energy
    axes = _axes(axs)
    for ax, lift in zip(axes, res.lifters):
        g = e[e["lifter_mm"] == lift]
        for name in g.sort_values("x", kind="stable")["point"].unique():
            gp = g[g["point"] == name]
            m = gp["freq_per_rock_s"] > 0
            ax.loglog(gp["E_J_per_kg"][m], gp["freq_per_rock_s"][m], marker=".", lw=1, label=name)
        top = _top_size_mm(res)
        if main.xE0_Jmm_per_kg > 0 and top:
            ax.axvline(main.xE0_Jmm_per_kg / top, color="0.5", ls=":", lw=0.8,
                       label=f"E_0 at xE0 = {main.xE0_Jmm_per_kg:g}")
        ax.set_xlabel("collision energy E (J/kg)")
        ax.set_title(f"lifter {lift:g} mm", fontsize=9)
        ax.legend(fontsize=7)
    if axes:
        axes[0].set_ylabel("collisions per rock per second in the bin (1/s)")
        axes[0].figure.suptitle("Energy distribution of the top-size class per condition", fontsize=10)


def _top_size_mm(res: ScaleupResult) -> float | None:
    v = res.table.get("top_class_mm")
    return float(v.iloc[0]) if v is not None and len(v) else None


def draw_first_order(axs, res: ScaleupResult) -> None:
    """w1(t)/w1(0) of the main material per point, one Axes per lifter (Figs. 3.26a, 3.27a, ...)."""
    main = res.main_material
    sv = res.survival
    for ax, lift in zip(_axes(axs), res.lifters):
        g = sv[sv["lifter_mm"] == lift]
        for name in g.sort_values("x", kind="stable")["point"].unique():
            gp = g[g["point"] == name]
            ax.semilogy(gp["t_min"], gp["w1_rel"], label=name)
        ax.set_xlabel("grinding time (min)")
        ax.set_ylabel("w1(t) / w1(0)")
        ax.set_title(f"lifter {lift:g} mm, {main.label}", fontsize=9)
        ax.legend(fontsize=7)


def draw_relative(axs, res: ScaleupResult) -> None:
    """Relative S of every material against the point's value, with 95 % intervals, and Austin's
    curve through the reference, one Axes per lifter (Figs. 3.26b ... 3.36b; 3.39 ... 3.51)."""
    key = res.key
    t = res.table
    markers = "osD^v<>"
    xe_vals = sorted({m.xE0_Jmm_per_kg for m in res.materials})
    eb_vals = sorted({m.Eb_J_per_kg for m in res.materials})
    cmap = colormaps["viridis"]
    axes = _axes(axs)
    for ax, lift in zip(axes, res.lifters):
        g = t[t["lifter_mm"] == lift]
        for m in res.materials:
            gm = g[(g[XE0] == m.xE0_Jmm_per_kg) & (g[EB] == m.Eb_J_per_kg)].sort_values("x")
            col = cmap(xe_vals.index(m.xE0_Jmm_per_kg) / max(1, len(xe_vals) - 1) * 0.85)
            err = None
            if "rel_S_lo" in gm:     # 95 % intervals of the relative S as error bars
                err = np.vstack([gm["rel_S"] - gm["rel_S_lo"], gm["rel_S_hi"] - gm["rel_S"]]).clip(min=0)
            ax.errorbar(gm["x"], gm["rel_S"], yerr=err, marker=markers[eb_vals.index(m.Eb_J_per_kg) % len(markers)],
                        color=col, ls="-" if m.Eb_J_per_kg == eb_vals[0] else "--", lw=0.8, capsize=2,
                        label=f"DEM, {m.label}")
        if key in AUSTIN_VAR and len(g):
            ref = _condition_of(res, g["reference"].iloc[0])
            xs = np.linspace(g["x"].min(), g["x"].max(), 200)
            ax.plot(xs, _austin_line(key, xs, ref, res.c), "k-", lw=1.5, label=f"Austin, {AUSTIN_EQ[key]}")
        ax.axhline(1.0, color="0.7", lw=0.6)
        ax.set_xlabel(AXIS_LABEL.get(key, key or "point"))
        ax.set_title(f"lifter {lift:g} mm (reference {g['reference'].iloc[0] if len(g) else '-'})", fontsize=9)
        ax.legend(fontsize=6)
    if axes:
        axes[0].set_ylabel("relative specific rate of breakage S / S_ref (-)")


def draw_lifters(ax, res: ScaleupResult) -> None:
    """Relative S of the main material, the lifter heights side by side (Figs. 3.39, 3.42, ...)."""
    key = res.key
    t = res.table
    main = res.main_material
    for lift in res.lifters:
        gm = t[(t["lifter_mm"] == lift) & (t[XE0] == main.xE0_Jmm_per_kg) & (t[EB] == main.Eb_J_per_kg)]
        gm = gm.sort_values("x")
        err = (np.vstack([gm["rel_S"] - gm["rel_S_lo"], gm["rel_S_hi"] - gm["rel_S"]]).clip(min=0)
               if "rel_S_lo" in gm else None)
        ax.errorbar(gm["x"], gm["rel_S"], yerr=err, marker="o", capsize=2, label=f"DEM, lifter {lift:g} mm")
    if key in AUSTIN_VAR and len(t):
        g = t[t["lifter_mm"] == res.lifters[0]]
        ref = _condition_of(res, g["reference"].iloc[0])
        xs = np.linspace(t["x"].min(), t["x"].max(), 200)
        ax.plot(xs, _austin_line(key, xs, ref, res.c), "k-", lw=1.5, label=f"Austin, {AUSTIN_EQ[key]}")
    ax.set_xlabel(AXIS_LABEL.get(key, key or "point"))
    ax.set_ylabel("S / S_ref (same lifter) (-)")
    ax.set_title(f"Lifter height effect, {main.label}", fontsize=9)
    ax.legend(fontsize=7)
