"""Size-only batch grinding of a kinetics spec as a result object (units mm and min).

:func:`solve_kinetics` solves the batch equation (2.9) for a :class:`~pygrind.kinetics.spec.KineticsSpec`
(or its TOML file) and, when the spec names measured data, estimates B_i1 by BII (Eq. 2.7, single
top-size feed) and fits the parameters by least squares; :class:`KineticsResult` holds the solution
with ``.table``, ``.p80``, ``.save()``, ``.plot()`` and ``.report()``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from ..figures import render
from ..fileio import ATOMIC_PARTS, atomic_write_json, atomic_write_text, claim_output_dir
from .fit import fit_batch, fit_breakage_function
from .model import (bii_estimate, breakage_matrix, cumulative_breakage, cumulative_passing, passing_size,
                    rate_reference_mm, representative_sizes_mm, solve_batch, specific_rates)
from .plots import kinetics_panels
from .spec import KineticsSpec, load_kinetics_spec, load_size_data


def as_spec(spec, loader, kind: type):
    """(spec object, its TOML path or None): ``spec`` itself, or the spec ``loader`` reads from it."""
    if isinstance(spec, kind):
        return spec, None
    if isinstance(spec, (str, Path)):
        return loader(spec), Path(spec)
    raise UserError(f"spec: a {kind.__name__} or the path of its TOML file, not {type(spec).__name__}")


#: the files a kinetics result writes into its folder (KineticsResult.save; ATOMIC_PARTS: the
#: atomic writer's temporary files)
KINETICS_OUTPUTS = ("size_distribution.csv", "summary.json", "fit.json", "size_distributions.png", "bii.png",
                    ATOMIC_PARTS)


def output_dir(folder, source: Path | None, suffix: str, own: tuple[str, ...]) -> Path:
    """``folder``, or ``<spec stem><suffix>`` beside the spec file, claimed as the output folder of
    a result that writes the files `own` (:func:`pygrind.fileio.claim_output_dir`: no link, nothing
    foreign in it)."""
    if folder is None:
        if source is None:
            raise UserError("save: give a folder (the spec was not read from a file)")
        folder = source.with_name(source.stem + suffix)
    if not isinstance(folder, (str, Path)):
        raise UserError(f"save: folder is a path, not {type(folder).__name__}")
    return claim_output_dir(folder, own)


def conventions_line(c: dict) -> str:
    """One line naming the size conventions of a result's ``summary["conventions"]``."""
    ref = (f"the top class ({c['rate_reference_mm']:.4g} mm)" if c["rate_reference"] == "top"
           else f"{c['rate_reference_mm']:g} mm")
    line = f"rate law: x0 = {ref}, x_i = {c['rate_class_size']} sieve of each class"
    if "liberation_class_size" in c:
        line += f"; d_p, d_p' = {c['liberation_class_size']} sieve"
    return line + " (docs/chapter4.md)"


@dataclass
class KineticsResult:
    """Batch grinding of one kinetics spec: mass fractions w[t, i] at spec.times_min (min)."""
    spec: KineticsSpec
    S_per_min: np.ndarray          # S_i, Eq. (2.3)
    B: np.ndarray                  # cumulative breakage B_ij, Eq. (2.8)
    w: np.ndarray                  # [time, size class] mass fractions
    summary: dict                  # the content of summary.json
    fit: dict | None = None        # the content of fit.json: 'bii' (if estimated), 'least_squares'
    measured: tuple | None = None  # (times_min, w) of the measured data
    bii_curve: tuple | None = None  # (relative size, BII estimate, Eq. 2.8 fit) for bii.png
    source: Path | None = None     # the spec's TOML file, if read from one

    @property
    def table(self) -> pd.DataFrame:
        """Long table, one row per (time, size class): upper sieve, mass fraction, cumulative passing."""
        x, t, n = self.spec.sieves_mm, self.spec.times_min, self.spec.sieves_mm.size
        return pd.DataFrame({"time_min": np.repeat(t, n), "size_class": np.tile(np.arange(1, n + 1), t.size),
                             "upper_sieve_mm": np.tile(x, t.size), "mass_fraction": self.w.ravel(),
                             "cum_passing": cumulative_passing(self.w).ravel()})

    @property
    def p80(self) -> pd.DataFrame:
        """P80 (mm) at each time; NaN once 80 % passes the finest sieve."""
        return pd.DataFrame({"time_min": self.spec.times_min,
                             "P80_mm": [np.nan if v is None else v for v in self.summary["P80_mm"]]})

    def save(self, folder=None, figures: bool = True) -> Path:
        """size_distribution.csv, summary.json, fit.json (if fitted) and the figures into ``folder``
        (default ``<spec stem>_kinetics/`` beside the spec file); returns the folder."""
        d = output_dir(folder, self.source, "_kinetics", KINETICS_OUTPUTS)
        atomic_write_text(d / "size_distribution.csv", self.table.to_csv(index=False))
        if self.fit is not None:
            atomic_write_json(d / "fit.json", self.fit, default=float)
        atomic_write_json(d / "summary.json", self.summary, default=float)
        if figures:
            self.plot(d)
        return d

    def plot(self, target=None):
        """Size distributions over time (and bii.png for a BII fit): into a folder, into Axes, or as
        new Figures (target None); see pygrind.figures.render."""
        return render(target, kinetics_panels(self))

    def report(self) -> str:
        s = self.summary
        lines = [conventions_line(s["conventions"])]
        lines += [f"t = {t:8.3f} min   P80 = {p if p is None else f'{p:.4f}'} mm"
                  for t, p in zip(s["times_min"], s["P80_mm"])]
        if "fit" in s:
            lines.append("fit: " + ", ".join(f"{k} = {v:.5g}" for k, v in s["fit"].items()))
        return "\n".join(lines)


def solve_kinetics(spec) -> KineticsResult:
    """Solve a kinetics spec (a KineticsSpec or the path of its TOML file); fit it to the spec's
    measured data if it names any (BII for a single top-size feed, then least squares)."""
    spec, source = as_spec(spec, load_kinetics_spec, KineticsSpec)
    x = spec.sieves_mm
    S = specific_rates(x, spec.rate)
    B = cumulative_breakage(x, spec.breakage)
    w = solve_batch(S, breakage_matrix(B), spec.feed, spec.times_min)
    p80 = passing_size(x, w, 0.8)
    summary = {"units": "mm, min", "sieves_mm": x.tolist(), "S_per_min": S.tolist(),
               "conventions": {"rate_reference": spec.rate.reference,
                               "rate_reference_mm": rate_reference_mm(x, spec.rate),
                               "rate_class_size": spec.rate.class_size,
                               "rate_sizes_mm": representative_sizes_mm(x, spec.rate.class_size).tolist()},
               "B_col1": B[:, 0].tolist(), "times_min": spec.times_min.tolist(),
               "P80_mm": [None if not np.isfinite(v) else float(v) for v in p80],
               "mass_balance_max_error": float(np.abs(w.sum(1) - spec.feed.sum()).max())}
    res = KineticsResult(spec, S, B, w, summary, source=source)
    if spec.data_csv is not None:
        _fit(res)
    return res


def _fit(res: KineticsResult) -> None:
    """BII estimate (single top-size feed, Eq. 2.7) and least squares to the spec's measured data."""
    spec, x = res.spec, res.spec.sieves_mm
    tm, wm = load_size_data(spec.data_csv, x.size)
    res.measured = (tm, wm)
    pos = np.nonzero(tm > 0)[0]
    if pos.size == 0:
        raise UserError(f"{spec.data_csv}: needs at least one time > 0")
    k0 = int(np.nonzero(tm == 0)[0][0]) if np.any(tm == 0) else None
    w0 = wm[k0] if k0 is not None else spec.feed
    fit: dict = {}
    guess_b = spec.breakage
    if w0[0] > 0.999:  # single top-size feed: BII on the shortest time, Eq. (2.7)
        k1 = int(pos[np.argmin(tm[pos])])
        Bi1 = bii_estimate(w0, wm[k1])
        rel = x[1:] / x[1]
        guess_b, se0 = fit_breakage_function(rel[1:], Bi1[1:])
        fit["bii"] = {"time_min": float(tm[k1]), "B_i1": Bi1.tolist(), "rel_size": rel.tolist(),
                      "Eq2.8_fit": {"Phi": guess_b.Phi, "gamma": guess_b.gamma, "beta": guess_b.beta},
                      "Eq2.8_stderr": se0.tolist()}
        Bf = guess_b.Phi * rel ** guess_b.gamma + (1 - guess_b.Phi) * rel ** guess_b.beta
        res.bii_curve = (rel, Bi1, Bf)
    fit["least_squares"] = fit_batch(x, w0, tm, wm, spec.rate, guess_b, fit_mu=spec.fit_mu).as_dict()
    res.fit = fit
    res.summary["fit"] = fit["least_squares"]["parameters"]
