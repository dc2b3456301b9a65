"""The specific rate of breakage S of one run, as ``pygrind rate`` reports it.

:func:`analyse_rate` computes it from a run's energy data (or from collision histories);
:class:`RateResult` holds it and gives ``.table`` (one row per size class), ``.to_dict()`` /
``.save()`` (rate.json), ``.plot()`` (first_order.png, survival.png) and ``.report()`` (text).

* Headline (:mod:`pygrind.breakage.headline`): S_dem per size class on the real record with its
  time-block jackknife 95 % interval and its drift between T/2 and T, without weakening and, if the
  material has gamma_D, with Tavares-King weakening; the same headline on the other energy basis for
  the top class (only when energy data, not bare histories, are given).
* Secondary estimators (:mod:`pygrind.breakage.cyclic`): Eqs. (3.20), (3.21), (3.23) and the
  first-order slopes (Eq. 2.2) on the window repeated cyclically, with and without weakening.
"""
from __future__ import annotations

import json
import math
import numbers
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..energy.store import ENERGY_FILE, RATE_EVENT_COLUMNS, EnergyData
from ..errors import UserError
from ..fileio import atomic_write_bytes, atomic_write_text
from ..validation import check, check_type, choice, integer, optional
from .cyclic import ClassRate, class_rates
from .histories import Histories, histories_from_energy, load_run_energy
from .params import Material

RATE_FILE = "rate.json"
UNITS = {"S": "1/min", "size_mm": "mm", "t_s": "s"}
HEADLINE_KEYS = ("no_weakening", "weakening")


def analysis_dir(run_dir) -> Path:
    """RUN_DIR/analysis, created (RUN_DIR may also be given as its energy.h5 file); a UserError if
    it is a symbolic link or a file (pygrind.runfolder.safe_subdir)."""
    from ..runfolder import safe_subdir
    run_dir = Path(run_dir)
    return safe_subdir(run_dir.parent if run_dir.is_file() else run_dir, "analysis")


#: most time blocks of the headline's interval (each is a delete-one-block S): --block-s >= T / MAX_BLOCKS
MAX_BLOCKS = 1000


def headline_rates(h: Histories, mat: Material, classes, size_basis: str, block_s: float | None) -> list[dict]:
    """Headline S (pygrind.breakage.headline) per class, without and (if set) with weakening."""
    from .headline import ConvergenceWarning, headline_rate
    if block_s is not None and not (MAX_BLOCKS * block_s >= h.T_rec_s and 3 * block_s <= h.T_rec_s):
        raise UserError(f"--block-s = {block_s}; allowed [T/{MAX_BLOCKS}, T/3] = [{h.T_rec_s / MAX_BLOCKS:.4g}, "
                        f"{h.T_rec_s / 3:.4g}] s for this {h.T_rec_s:.4g} s record")
    rows = []
    for c in classes:
        hc = h.of_class(int(c))
        row = {"size_class": int(c), "size_mm": float(hc.class_size_mm(c))}
        for key, m in zip(HEADLINE_KEYS, (mat.replace(gamma_D=None), mat if mat.weakening else None)):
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


@dataclass
class RateResult:
    """What ``pygrind rate`` computes for one run (S in 1/min, sizes in mm, times in s)."""
    material: Material
    size_basis: str                  # x in E_0 = xE0/x and E_b(x): 'particle' or 'class'
    energy_basis: str | None         # 'total' or 'normal'; None: histories of unknown basis
    wall_share: float | None         # rock share of rock-wall contacts used, None: as extracted
    T_rec_s: float                   # length of the record
    top_size_mm: float               # upper sieve of class 0
    energy_complete: bool | None     # energy.h5's complete flag; None: bare histories given
    run_dir: str | None
    headline: list[dict]             # per class: size_class, size_mm, no_weakening, [weakening], *_curve
    classes: list[ClassRate]         # secondary estimators per class
    rival: dict | None = None        # top-class headline on the other energy basis, no weakening
    figures: list[str] = field(default_factory=list)   # written by save()
    block_s: float | None = None     # the headline's time-block length asked for (None: default)
    replaced_tag: str | None = None  # set by save(): the tag of the analysis rate.json held before

    @property
    def tag(self) -> str:
        """8 hex digits naming the parameters of this analysis (material, bases, wall share, classes,
        block length): save() writes rate-<tag>.json, so analyses with other parameters never
        replace each other."""
        import hashlib
        key = {"material": self.material.to_dict(), "size_basis": self.size_basis,
               "energy_basis": self.energy_basis, "wall_share": self.wall_share, "block_s": self.block_s,
               "classes": [r["size_class"] for r in self.headline]}
        return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:8]

    # ------------------------------------------------------------------ access
    def S(self, size_class: int | None = None, weakening: bool = False) -> float:
        """Headline S (1/min) of a size class (default: the first analysed, the top one)."""
        row = self._headline_row(size_class)
        key = HEADLINE_KEYS[1] if weakening else HEADLINE_KEYS[0]
        if key not in row:
            raise UserError("no S with weakening: the material has gamma_D = None")
        return float(row[key]["S_per_min"])

    def _headline_row(self, size_class: int | None) -> dict:
        if size_class is None:
            return self.headline[0]
        for r in self.headline:
            if r["size_class"] == int(size_class):
                return r
        raise UserError(f"size class {size_class} was not analysed; classes: "
                        f"{[r['size_class'] for r in self.headline]}")

    @property
    def warning(self) -> str | None:
        """Why these S may not be trusted as a whole, or None."""
        if self.energy_complete is False:
            return ("energy.h5 is from an interrupted run or extraction (complete = False); "
                    "S covers only the recorded part")
        return None

    @property
    def table(self) -> pd.DataFrame:
        """One row per size class: the headline S with its interval, drift and convergence (without
        and, if the material has gamma_D, with weakening), then the secondary estimators."""
        sec = {r.size_class: r for r in self.classes}
        rows = []
        for hd in self.headline:
            r = sec[hd["size_class"]]
            row = {"size_class": hd["size_class"], "size_mm": hd["size_mm"], "n_rocks": r.n_rocks}
            for key, pre in zip(HEADLINE_KEYS, ("S", "S_weak")):
                if key in hd:
                    v = hd[key]
                    row.update({f"{pre}_per_min": v["S_per_min"], f"{pre}_ci95_low_per_min": v["ci95_per_min"][0],
                                f"{pre}_ci95_high_per_min": v["ci95_per_min"][1],
                                f"{pre}_first_half_per_min": v["S_first_half_per_min"],
                                f"{pre}_drift": v["drift"], f"{pre}_converged": v["converged"]})
            nan = math.nan
            row.update({"S_eq320_per_min": r.S_eq320, "S_eq321_per_min": r.S_eq321, "S_eq323_per_min": r.S_eq323,
                        "S_slope_per_min": r.S_slope,
                        "S_slope_weak_per_min": nan if r.S_slope_weak is None else r.S_slope_weak,
                        "S_slope_weak_cum_per_min": nan if r.S_slope_weak_cum is None else r.S_slope_weak_cum})
            rows.append(row)
        return pd.DataFrame(rows).set_index("size_class")

    # ------------------------------------------------------------------ rate.json
    def to_dict(self) -> dict:
        """The content of rate.json."""
        return {"run_dir": self.run_dir, "tag": self.tag, "material": self.material.to_dict(),
                "size_basis": self.size_basis, "block_s": self.block_s,
                "energy_basis": self.energy_basis, "wall_share": self.wall_share, "T_rec_s": self.T_rec_s,
                "energy_complete": self.energy_complete, "units": dict(UNITS),
                "headline": [{k: v for k, v in r.items() if not k.endswith("_curve")} for r in self.headline],
                "headline_rival_basis": None if self.rival is None else
                {"energy_basis": self.rival["energy_basis"], "size_class": self.rival["size_class"],
                 **self.rival["no_weakening"]},
                "headline_curves": [{"size_class": r["size_class"],
                                     **{k: v for k, v in r.items() if k.endswith("_curve")}} for r in self.headline],
                "classes": [r.summary() for r in self.classes], "figures": list(self.figures),
                "curves": [{"size_class": r.size_class, "t_min": (r.t_s / 60).tolist(), "E_S": r.E_S.tolist(),
                            "E_S_weak": None if r.E_S_weak is None else r.E_S_weak.tolist(),
                            "E_S_weak_cum": None if r.E_S_weak_cum is None else r.E_S_weak_cum.tolist()}
                           for r in self.classes]}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def save(self, folder=None, figures: bool = True) -> Path:
        """Write rate-<tag>.json (and, with figures, first_order-<tag>.png, survival-<tag>.png) into
        ``folder`` (default RUN_DIR/analysis), and the same as rate.json, first_order.png and
        survival.png: the latest analysis, which scripts read.  An analysis with other parameters
        keeps its own rate-<tag>.json.  Returns the path of rate.json; ``replaced_tag`` is
        then the tag of the analysis rate.json held before (None: none, or one without a tag)."""
        if folder is None:
            if self.run_dir is None:
                raise UserError("RateResult.save: give a folder (these S were computed from bare histories)")
            folder = analysis_dir(self.run_dir)
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.replaced_tag = _tag_of(folder / RATE_FILE)
        tag = self.tag
        latest = []
        if figures:
            tagged = self.plot_files(folder, tag)
            for f in tagged:
                q = Path(f)
                plain = q.with_name(q.name.replace(f"-{tag}", ""))
                atomic_write_bytes(plain, q.read_bytes())
                latest.append(str(plain))
            self.figures = tagged
        atomic_write_text(folder / f"rate-{tag}.json", self.to_json())
        self.figures = latest if figures else self.figures
        path = folder / RATE_FILE
        atomic_write_text(path, self.to_json())
        return path

    def plot_files(self, folder, suffix: str = "") -> list[str]:
        """The two figures as PNGs in folder (first_order[-suffix].png, survival[-suffix].png)."""
        from ..figures import render
        sfx = f"-{suffix}" if suffix else ""
        return render(folder, [(f"first_order{sfx}.png", (5.5, 4), 1, lambda ax: draw_first_order(ax, self)),
                               (f"survival{sfx}.png", (5.5, 4), 1, lambda ax: draw_survival(ax, self))])

    # ------------------------------------------------------------------ figures and text
    def plot(self, target=None):
        """First-order plot (Eq. 2.2) and expected survival E_S(t): into a folder (first_order.png,
        survival.png; returns their paths), into one Axes (the first-order plot) or two, or as new
        Figures (target None)."""
        from ..figures import render
        return render(target, [("first_order.png", (5.5, 4), 1, lambda ax: draw_first_order(ax, self)),
                               ("survival.png", (5.5, 4), 1, lambda ax: draw_survival(ax, self))])

    def report(self) -> str:
        """The text ``pygrind rate`` prints: headline per class, the other basis, the secondary table."""
        return "\n".join(_report_lines(self))


def _tag_of(rate_json: Path) -> str | None:
    """The tag of the analysis a rate.json holds (None: none, unreadable, or older without a tag)."""
    try:
        d = json.loads(rate_json.read_text())
        return d.get("tag") if isinstance(d, dict) else None
    except (OSError, ValueError):
        return None


def draw_first_order(ax, res: RateResult) -> None:
    """w1(t)/w1(0) on a log axis: the secondary curves per class and the headline in black."""
    for i, r in enumerate(res.classes):
        tm, lab, col = r.t_s / 60, _class_label(r), f"C{i}"
        ax.semilogy(tm, r.E_S, color=col, label=f"{lab}, window repeated, no weakening, S = {r.S_slope:.3g}/min")
        ax.semilogy(tm, np.exp(-r.S_eq320 * tm), lw=0.8, color=col, alpha=0.5,
                    label=f"exp(-S t), S = {r.S_eq320:.3g}/min (Eq. 3.20, window extrapolated)")
        if r.E_S_weak is not None:
            ax.semilogy(tm, r.E_S_weak, "--", color=col,
                        label=f"{lab}, window repeated, weakening, S = {r.S_slope_weak:.3g}/min")
    for r in res.headline:
        v, cv = r["no_weakening"], r["no_weakening_curve"]
        ax.semilogy(np.asarray(cv["t_s"]) / 60, cv["E_S"], "k", lw=2.0,
                    label=f"class {r['size_class']}: real record (headline), S = {v['S_per_min']:.3g} "
                          f"[{v['ci95_per_min'][0]:.3g}, {v['ci95_per_min'][1]:.3g}]/min")
        if "weakening_curve" in r:
            ax.semilogy(np.asarray(r["weakening_curve"]["t_s"]) / 60, r["weakening_curve"]["E_S"], "k--", lw=2.0,
                        label=f"real record with weakening, S = {r['weakening']['S_per_min']:.3g}/min")
    ax.set_xlabel("grinding time (min)")
    ax.set_ylabel("w1(t) / w1(0)")
    ax.set_title("First-order plot (Eq. 2.2)")
    ax.legend(fontsize=7)


def draw_survival(ax, res: RateResult) -> None:
    """Expected remaining top-size fraction E_S(t) per class, with and without weakening."""
    for i, r in enumerate(res.classes):
        tm, lab, col = r.t_s / 60, _class_label(r), f"C{i}"
        ax.plot(tm, r.E_S, color=col, label=f"{lab}, no weakening")
        if r.E_S_weak is not None:
            ax.plot(tm, r.E_S_weak, "--", color=col, label=f"{lab}, weakening (per collision)")
        if r.E_S_weak_cum is not None:
            ax.plot(tm, r.E_S_weak_cum, ":", color=col, label=f"{lab}, weakening (Eqs. 3.14-3.17)")
    ax.set_xlabel("grinding time (min)")
    ax.set_ylabel("expected remaining top-size fraction E_S(t)")
    ax.axhline(0.1, color="0.6", lw=0.8)
    ax.legend(fontsize=7)


def _class_label(r: ClassRate) -> str:
    return f"class {r.size_class} ({r.size_mm:.3g} mm)"


def _report_lines(res: RateResult) -> list[str]:
    mat = res.material
    basis = res.energy_basis or "unknown"
    out = [f"headline S: the DEM's own breakage on the real {res.T_rec_s:.3g} s record ({basis} energy basis), "
           f"95 % interval (time-block jackknife); S(T/2) is the same estimator on the first half"]
    labels = {"no_weakening": "no weakening",
              "weakening": f"weakening (gamma_D = {mat.gamma_D:g})" if mat.weakening else ""}
    for r in res.headline:
        for key in HEADLINE_KEYS:
            if key not in r:
                continue
            v = r[key]
            lo, hi = v["ci95_per_min"]
            out.append(f"  class {r['size_class']} ({r['size_mm']:.4g} mm), {labels[key]}: S = {v['S_per_min']:.4g} "
                       f"/min [{lo:.4g}, {hi:.4g}]; S(T/2) = {v['S_first_half_per_min']:.4g}, drift {v['drift']:.1%}: "
                       f"{'converged' if v['converged'] else 'NOT converged'}")
            if v["warning"]:
                out.append(f"  warning: {v['warning']}")
    if res.rival is not None:
        rb, rv = res.rival["energy_basis"], res.rival["no_weakening"]
        out.append(f"  class {res.rival['size_class']}, {rb} energy basis (--energy-basis {rb}), no weakening: "
                   f"S = {rv['S_per_min']:.4g} /min [{rv['ci95_per_min'][0]:.4g}, {rv['ci95_per_min'][1]:.4g}]")
    if (abs(res.top_size_mm - 6.675) < 1e-6 and mat.strength == "constant" and mat.xE0_Jmm_per_kg == 2.0
            and mat.Eb_J_per_kg == 8.1):
        out.append("  thesis, same size and material (§3.4.4): 2.05 /min by Eq. 3.20, 2.07 /min from its in-DEM "
                   "grind; the measured gap and its causes: docs/validation.md")
    out.append(f"secondary estimators (docs/rate.md), window T = {res.T_rec_s:.3g} s:")
    out.append(f"{'class':>5} {'x (mm)':>7} {'rocks':>6} {'S 3.20':>8} {'S 3.21':>8} {'S 3.23':>8} "
               f"{'S slope':>8} {'S weak':>8} {'S weak cum':>10}   (1/min; slopes on the window repeated cyclically)")
    f = lambda v: f"{v:8.4g}" if v is not None else f"{'-':>8}"  # noqa: E731
    for r in res.classes:
        out.append(f"{r.size_class:5d} {r.size_mm:7.3f} {r.n_rocks:6d} {f(r.S_eq320)} {f(r.S_eq321)} "
                   f"{f(r.S_eq323)} {f(r.S_slope)} {f(r.S_slope_weak)} {f(r.S_slope_weak_cum):>10}")
    return out


# ---------------------------------------------------------------------- computing
def _resolve(source, energy_basis: str | None, wall_share: float | None):
    """(energy data or None, histories, run folder string or None) of what analyse_rate was given."""
    if isinstance(source, Histories):
        if wall_share is not None:
            raise UserError("wall_share re-allocates energies when histories are drawn from energy data: pass the "
                            "run (or its energy data), or draw the histories with it")
        src = Path(source.source) if source.source else None
        return None, source, (str(src.parent) if src is not None and src.name == ENERGY_FILE else None)
    if isinstance(source, EnergyData):
        data, run_dir = source, str(Path(source.path).parent)
    elif hasattr(source, "energy") and hasattr(source, "path"):       # a RunFolder
        data, run_dir = load_run_energy(source.path, RATE_EVENT_COLUMNS, recorded_only=True), str(source.path)
    else:
        data = load_run_energy(source, RATE_EVENT_COLUMNS, recorded_only=True)
        run_dir = str(Path(source).parent if Path(source).is_file() else Path(source))
    return data, histories_from_energy(data, energy_basis or "total", wall_share), run_dir


def analyse_rate(source, material: Material | None = None, classes=None, block_s: float | None = None, *,
                 size_basis: str = "particle", energy_basis: str | None = None,
                 wall_share: float | None = None) -> RateResult:
    """S of a run per size class, headline and secondary estimators (module docstring).

    source: a run folder (RunFolder, or its path, or its energy.h5 path), its EnergyData, or
    Histories (then the other-basis headline and the complete flag are not available).
    material: default ``Material()`` (thesis §3.4.1 constants, no weakening).  classes: size
    classes to analyse (default all present).  block_s: time-block length of the headline's
    interval (default one drum revolution, at least 4 blocks; at most T/3).  energy_basis 'total'
    (default) or 'normal', wall_share in [0, 1]: how histories are drawn from energy data (for
    Histories, energy_basis only labels them)."""
    mat = Material() if material is None else check_type("material", material, Material, "a pygrind.Material")
    for name, v in (("block_s", block_s), ("wall_share", wall_share)):
        if v is not None:
            check_type(name, v, numbers.Real, "a number")
    check("size_basis", size_basis, choice("particle", "class"))
    optional("energy_basis", energy_basis, choice("total", "normal"))
    if classes is not None:
        check_type("classes", classes, (numbers.Integral, list, tuple, np.ndarray), "a size class or a list of them")
        classes = [check("classes", c, integer(0, 1 << 16)) for c in np.atleast_1d(classes).tolist()]
    data, h, run_dir = _resolve(source, energy_basis, wall_share)
    if data is not None and energy_basis is None:
        energy_basis = "total"
    classes = h.classes().tolist() if classes is None else [int(c) for c in classes]
    rates = class_rates(h, mat, classes=classes, size_basis=size_basis)
    heads = headline_rates(h, mat, classes, size_basis, block_s)
    rival = None
    if data is not None:     # the other energy basis, one flag away: its headline for the top class
        rb = "normal" if energy_basis == "total" else "total"
        rival = {"energy_basis": rb, **headline_rates(histories_from_energy(data, rb, wall_share),
                                                      mat.replace(gamma_D=None), [min(classes)], size_basis,
                                                      block_s)[0]}
    return RateResult(mat, size_basis, energy_basis, wall_share, h.T_rec_s, h.top_size_mm,
                      None if data is None else bool(data.attrs.get("complete", False)), run_dir, heads, rates, rival,
                      block_s=block_s)
