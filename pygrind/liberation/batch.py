"""Batch grinding of a liberate spec in size and grade, as a result object (units mm and min).

:func:`build_feed` and :func:`build_liberation` turn a :class:`~pygrind.liberation.spec.LiberateSpec`
into the feed state and the :class:`~pygrind.liberation.model.SizeGradeModel` of Eq. (2.12);
:func:`solve_liberation` solves it over the spec's times, finds the time to the target degree of
liberation (Fig. 4.15) and, when the spec names measured grade distributions, fits delta0 and eta;
:class:`LiberationResult` holds the solution with ``.table``, ``.size_grade``, ``.save()``,
``.plot()`` and ``.report()``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..figures import render
from ..fileio import ATOMIC_PARTS, atomic_write_json, atomic_write_text
from ..kinetics.batch import as_spec, conventions_line, output_dir
from ..kinetics.model import passing_size, rate_reference_mm, representative_sizes_mm
from ..validation import check, interval
from .grades import GRADE_REP
from .model import (SizeGradeModel, TargetResult, degree_of_liberation, feed_grade_distribution, feed_state,
                    fit_texture, mineral_mass, time_to_liberation)
from .plots import liberation_panels
from .spec import LiberateSpec, load_grade_data, load_liberate_spec


def build_feed(spec: LiberateSpec, texture=None):
    """Feed w0 ([j, k] or [m, j, k]) and its grade-class fractions from a LiberateSpec, for
    ``texture`` (default the spec's).  A "crushed" feed is broken to the representative size
    (``texture.class_size``) of the coarsest fed class."""
    tex = spec.texture if texture is None else texture
    top = int(np.argmax(spec.size_feed > 0))
    d_feed = float(representative_sizes_mm(spec.sieves_mm, tex.class_size)[top])
    fg = feed_grade_distribution(spec.grade_model, spec.feed_grade, d_feed, spec.parent_size_mm,
                                 tex, spec.grade_fractions)
    return feed_state(spec.size_feed, fg), fg


def build_liberation(spec: LiberateSpec):
    """Model, feed w0 ([j, k] or [m, j, k]) and the feed's grade fractions from a LiberateSpec."""
    model = SizeGradeModel(spec.sieves_mm, spec.law, spec.texture)
    w0, fg = build_feed(spec)
    return model, w0, fg


#: the files a liberation result writes into its folder (LiberationResult.save)
LIBERATE_OUTPUTS = ("size_grade.csv", "liberation.csv", "summary.json", "size_distributions.png",
                    "grade_by_size.png", "andrews_mika.png", "liberation.png", ATOMIC_PARTS)


@dataclass
class LiberationResult:
    """Size-grade batch grinding of one liberate spec: w[t, j, k] at spec.times_min (min)."""
    spec: LiberateSpec
    model: SizeGradeModel
    w0: np.ndarray                 # feed state
    w: np.ndarray                  # [time, size class, grade class] mass fractions
    L: np.ndarray                  # degree of liberation at each time
    target: TargetResult           # time to the target liberation and the passing size then
    summary: dict                  # the content of summary.json
    source: Path | None = None     # the spec's TOML file, if read from one

    @property
    def table(self) -> pd.DataFrame:
        """One row per time: degree of liberation, passing size (mm), total and mineral mass."""
        return pd.DataFrame({"time_min": self.spec.times_min, "degree_of_liberation": self.L,
                             "P_passing_mm": passing_size(self.spec.sieves_mm, self.w.sum(-1), self.spec.passing),
                             "total_mass": self.w.sum((1, 2)), "mineral_mass": mineral_mass(self.w)})

    @property
    def size_grade(self) -> pd.DataFrame:
        """Long table, one row per (time, size class, grade class): sieve, grade, mass fraction."""
        t, x = self.spec.times_min, self.spec.sieves_mm
        nt, n, K = t.size, x.size, GRADE_REP.size
        return pd.DataFrame({"time_min": np.repeat(t, n * K),
                             "size_class": np.tile(np.repeat(np.arange(1, n + 1), K), nt),
                             "upper_sieve_mm": np.tile(np.repeat(x, K), nt),
                             "grade_class": np.tile(np.arange(K), n * nt),
                             "grade": np.tile(GRADE_REP, n * nt),
                             "mass_fraction": self.w.ravel()})

    def save(self, folder=None, figures: bool = True) -> Path:
        """size_grade.csv, liberation.csv, summary.json and the figures into ``folder`` (default
        ``<spec stem>_liberate/`` beside the spec file); returns the folder."""
        d = output_dir(folder, self.source, "_liberate", LIBERATE_OUTPUTS)
        atomic_write_text(d / "size_grade.csv", self.size_grade.to_csv(index=False))
        atomic_write_text(d / "liberation.csv", self.table.to_csv(index=False))
        atomic_write_json(d / "summary.json", self.summary, default=float)
        if figures:
            self.plot(d)
        return d

    def plot(self, target=None):
        """Size distributions, grade by size, Andrews-Mika diagram, liberation curve: into a folder,
        into Axes, or as new Figures (target None); see pygrind.figures.render."""
        return render(target, liberation_panels(self))

    def report(self) -> str:
        tg, s = self.target, self.summary
        lines = [conventions_line(s["conventions"]),
                 f"time to {tg.target_liberation:.0%} liberation: {tg.time_min:.2f} min; "
                 f"P{round(s['target']['passing'] * 100)} then: {tg.p80_mm:.4f} mm"]
        if "fit" in s:
            f = s["fit"]
            lines.append(f"fit: delta0 = {f['delta0']:.4g} +- {f['stderr'][0]:.2g}, "
                         f"eta = {f['eta']:.4g} +- {f['stderr'][1]:.2g}")
        return "\n".join(lines)


def solve_liberation(spec, target: float | None = None) -> LiberationResult:
    """Solve a liberate spec (a LiberateSpec or the path of its TOML file) over its times; ``target``
    overrides its target degree of liberation (the spec object is not changed)."""
    spec, source = as_spec(spec, load_liberate_spec, LiberateSpec)
    if target is not None:
        spec = dataclasses.replace(spec, target_liberation=float(check("target_liberation", target, interval("(0, 1)"))))
    model, w0, fg = build_liberation(spec)
    w = model.solve(w0, spec.times_min)                 # [t, j, k]
    tg = time_to_liberation(model, w0, spec.target_liberation, spec.t_max_min, fraction=spec.passing)
    res = LiberationResult(spec, model, w0, w, degree_of_liberation(w), tg, {}, source)
    res.summary = _summary(res, fg)
    if spec.grade_csv is not None:
        res.summary["fit"] = _fit_texture(spec)
    if spec.mill:
        res.summary["mill"] = spec.mill
    return res


def _summary(res: LiberationResult, feed_grades) -> dict:
    spec, x, tg = res.spec, res.spec.sieves_mm, res.target
    tab = res.table
    mass, mineral = tab["total_mass"].to_numpy(), tab["mineral_mass"].to_numpy()
    return {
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
                 "grade_fractions": np.asarray(feed_grades).tolist()},
        "target": {"liberation": tg.target_liberation, "time_min": tg.time_min,
                   "passing": spec.passing, "passing_size_mm": tg.p80_mm},
        "conservation": {"mass_max_error": float(np.abs(mass - mass[0]).max()),
                         "mineral_max_error": float(np.abs(mineral - mineral[0]).max())},
    }


def _fit_texture(spec: LiberateSpec) -> dict:
    """delta0 and eta fitted to the spec's measured grade distributions (fit.grade_csv)."""
    lf = fit_texture(spec.sieves_mm, spec.law, spec.texture.D_lib_mm, spec.texture.weights,
                     lambda tex: build_feed(spec, tex)[0], load_grade_data(spec.grade_csv),
                     guess=(spec.texture.delta0, spec.texture.eta), class_size=spec.texture.class_size)
    return {"delta0": lf.delta0, "eta": lf.eta, "stderr": list(lf.stderr),
            "rss": lf.rss, "n_obs": lf.n_obs, "success": lf.success}
