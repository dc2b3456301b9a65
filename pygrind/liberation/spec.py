"""The TOML spec of the ``liberate`` command (units mm and min, as in thesis Chapter 4).

liberate spec::

    [sizes]     top_mm = 0.59, n = 13          # or sieves_mm = [...]   (as the kinetics spec)
    [[breakage.samples]]  name, grade, A_per_min, alpha, Phi, gamma, beta   # Tables 4.3-4.4
    [breakage]  mu_mm, Lambda (optional); reference, class_size as the kinetics spec's [rate] (Eq. 4.1)
    [liberation] delta0, eta, D_lib_um = [...] (or D_lib_mm), weights (opt.)
                 or grain_size_um = [...], grain_passing = [...]  (Table 4.5 method)
                 class_size = "upper" | "geometric" | "lower"  (d_p, d_p' of Eqs. 2.13-2.22;
                 default "upper")
    [feed]      size_fractions, grade, grade_model = "crushed" | "narrow" | "explicit",
                parent_size_mm (crushed), grade_fractions (explicit)
    [time]      t_end_min, dt_min               # or times_min
    [target]    liberation = 0.8, t_max_min = 256, passing = 0.8
    [fit]       grade_csv = "file.csv"          # optional: fit delta0, eta

An informational ``[mill]`` table (e.g. Table 4.2) and ``title`` / ``note`` strings are accepted;
the conventions in use are written to summary.json under ``conventions`` (docs/chapter4.md).
"""
from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SpecError, UserError
from ..fileio import read_text
from ..kinetics.model import DEFAULT_RATE_SIZE, DEFAULT_REFERENCE
from ..kinetics.spec import (MAX_DATA_BYTES, check_top, floats, need, number, parse_size_feed, parse_sizes, parse_times,
                             read_toml, section, text_field)
from ..validation import check, clip, interval
from .model import DEFAULT_GRADE_SIZE, GradeLaw, GradeObservation, GradeSample, Texture
from .texture import liberation_sizes

#: most liberation sizes (D_lib values or grain sizes) of a spec: each adds a texture term per class
MAX_LIBERATION_SIZES = 64


@dataclass
class LiberateSpec:
    """A liberate spec: sieves (mm), the grade-dependent rate and breakage law of the samples
    (Eq. 4.1, Tables 4.3-4.4), the texture (Andrews-Mika / King, Eqs. 2.13-2.22), the feed in size and
    grade, the times (min), the liberation target and, optionally, measured grade data to fit."""
    sieves_mm: np.ndarray
    law: GradeLaw
    texture: Texture
    size_feed: np.ndarray
    feed_grade: float
    grade_model: str
    parent_size_mm: float | None
    grade_fractions: Any
    times_min: np.ndarray
    target_liberation: float
    t_max_min: float
    passing: float
    grade_csv: Path | None
    samples: list
    grain_table: tuple | None = None
    mill: dict | None = None


def load_liberate_spec(path) -> LiberateSpec:
    d = read_toml(path)
    check_top(d, {"sizes", "breakage", "liberation", "feed", "time", "target", "fit", "title",
                   "note", "mill"})
    x = parse_sizes(d)
    b = section(d, "breakage", {"samples", "mu_mm", "Lambda", "reference", "class_size"})
    raw = need(b, "breakage", "samples")
    if not isinstance(raw, list) or not raw:
        raise UserError("spec: [[breakage.samples]] must list at least one sample")
    keys = {"name", "grade", "A_per_min", "alpha", "Phi", "gamma", "beta"}
    samples = []
    for i, s in enumerate(raw):
        if not isinstance(s, dict):
            raise SpecError(f"spec: breakage.samples[{i}] = {s!r} must be a table of {sorted(keys)}")
        unknown = set(s) - keys
        missing = keys - set(s) - {"name"}
        if unknown or missing:
            raise UserError(f"spec: breakage.samples[{i}]: unknown {sorted(unknown)}, "
                            f"missing {sorted(missing)}")
        samples.append(GradeSample(str(s.get("name", f"sample{i + 1}")), s["grade"], s["A_per_min"],
                                   s["alpha"], s["Phi"], s["gamma"], s["beta"]))
    law = GradeLaw.from_samples(samples, b.get("mu_mm"), b.get("Lambda", 0.0),
                                b.get("reference", DEFAULT_REFERENCE),
                                b.get("class_size", DEFAULT_RATE_SIZE))

    lib = section(d, "liberation", {"delta0", "eta", "D_lib_um", "D_lib_mm", "weights",
                                     "grain_size_um", "grain_size_mm", "grain_passing",
                                     "class_size"})
    grain_table = None
    if "D_lib_um" in lib or "D_lib_mm" in lib:
        if "grain_passing" in lib:
            raise UserError("spec: [liberation] give either D_lib or a grain size distribution")
        D = (floats("liberation.D_lib_um", lib["D_lib_um"], MAX_LIBERATION_SIZES) / 1000.0 if "D_lib_um" in lib
             else floats("liberation.D_lib_mm", lib["D_lib_mm"], MAX_LIBERATION_SIZES))
        w = lib.get("weights")
    elif "grain_passing" in lib:
        gs = (floats("liberation.grain_size_um", lib["grain_size_um"], MAX_LIBERATION_SIZES) / 1000.0
              if "grain_size_um" in lib else floats("liberation.grain_size_mm", need(lib, "liberation", "grain_size_mm"),
                                                    MAX_LIBERATION_SIZES))
        passing = floats("liberation.grain_passing", lib["grain_passing"], MAX_LIBERATION_SIZES)
        D, w = liberation_sizes(gs, passing)
        grain_table = (gs, passing)
    else:
        raise UserError("spec: [liberation] needs D_lib_um (or D_lib_mm) or grain_size_um + grain_passing")
    D = np.asarray(D, float).ravel()
    if D.size > MAX_LIBERATION_SIZES:
        raise SpecError(f"spec: [liberation] gives {D.size} liberation sizes; allowed at most {MAX_LIBERATION_SIZES}")
    tex = Texture(tuple(float(v) for v in D), number(lib, "liberation", "delta0", 1.3),
                  number(lib, "liberation", "eta", 1.6),
                  None if w is None else tuple(float(v) for v in w),
                  lib.get("class_size", DEFAULT_GRADE_SIZE))

    f = section(d, "feed", {"size_fractions", "grade", "grade_model", "parent_size_mm",
                             "grade_fractions"})
    size_feed = parse_size_feed(f, x.size)
    g = float(check("feed.grade", need(f, "feed", "grade"), interval("[0, 1]"), SpecError))
    model = str(f.get("grade_model", "explicit" if "grade_fractions" in f else "narrow"))
    t = parse_times(d, 64.0)
    tg = section(d, "target", {"liberation", "t_max_min", "passing"}, required=False)
    fit = section(d, "fit", {"grade_csv"}, required=False)
    parent = f.get("parent_size_mm")
    if parent is not None:
        check("feed.parent_size_mm", parent, interval("(0, 10000] mm"), SpecError)
    return LiberateSpec(x, law, tex, size_feed, g, model, parent,
                        f.get("grade_fractions"), t, number(tg, "target", "liberation", 0.8),
                        number(tg, "target", "t_max_min", 256.0), number(tg, "target", "passing", 0.8),
                        (Path(path).parent / text_field(fit, "fit", "grade_csv")) if "grade_csv" in fit else None,
                        samples, grain_table, d.get("mill"))


def load_grade_data(csv_path):
    """Measured grade distributions by size: CSV with header time_min, size_class (1-based),
    then 12 grade-class fractions ({0}, (0,0.1], ..., (0.9,1), {1})."""
    p = Path(csv_path)
    text = read_text(p, "fit.grade_csv:", MAX_DATA_BYTES, SpecError)
    try:
        a = np.atleast_2d(np.genfromtxt(io.StringIO(text), delimiter=",", skip_header=1))
    except ValueError as e:
        raise SpecError(f"{p}: not a CSV of numbers ({clip(str(e))})") from None
    if a.shape[1] != 14:
        raise UserError(f"{p}: expected 14 columns (time_min, size_class, 12 grade fractions), "
                        f"got {a.shape[1]}")
    return [GradeObservation(float(r[0]), int(r[1]) - 1, r[2:]) for r in a]
