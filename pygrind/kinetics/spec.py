"""The TOML spec of the ``kinetics`` command, and the spec-file helpers the ``liberate`` spec
(pygrind.liberation.spec) shares.

Interface units are the thesis's Chapter-4 units: sizes in mm (``*_mm``) or micrometres
(``*_um``, converted to mm), times in min, rates in 1/min.  See ``examples/kinetics*.toml``.

kinetics spec::

    [sizes]     top_mm = 0.59, n = 13          # sqrt(2) classes incl. the sink; or sieves_mm = [...]
    [rate]      A_per_min, alpha, mu_mm (opt.), Lambda (opt.)          # Eq. (2.3)
                reference = "top" | size in mm  (x0; default "top": S_1 = A)
                class_size = "upper" | "geometric" | "lower"  (x_i; default "upper")
    [breakage]  Phi, gamma, beta                                        # Eq. (2.8)
    [feed]      size_fractions = [...]          # default: everything in class 1
    [time]      times_min = [...]               # or t_end_min + dt_min
    [fit]       data_csv = "file.csv", fit_mu = false   # optional: BII + least squares

Both accept an informational ``[mill]`` table (e.g. Table 4.2), copied to the outputs, and
``title`` / ``note`` strings.  The conventions in use (reference, class sizes) are written to
the outputs' ``summary.json`` under ``conventions``; docs/chapter4.md explains the defaults.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import read_toml as read_toml_file
from ..errors import SpecError, UserError
from ..fileio import read_text
from ..validation import Bound, check, choice, clip, interval, is_number, require, shown
from .model import (DEFAULT_RATE_SIZE, DEFAULT_REFERENCE, BreakageParams, RateParams, check_fractions, check_sieves,
                    sqrt2_sieves)


def read_toml(path) -> dict:
    """A spec file's TOML (bounded read: pygrind.config.read_config_text), SpecError if unreadable."""
    return read_toml_file(path, "spec file", SpecError)


def section(d: dict, name: str, allowed: set[str], required: bool = True) -> dict:
    if name not in d:
        if required:
            raise UserError(f"spec: section [{name}] is missing")
        return {}
    sec = d[name]
    if not isinstance(sec, dict):
        raise UserError(f"spec: [{name}] must be a table")
    unknown = set(sec) - allowed
    if unknown:
        raise UserError(f"spec: unknown key(s) {sorted(unknown)} in [{name}]; allowed: {sorted(allowed)}")
    return sec


def need(sec: dict, sec_name: str, key: str) -> Any:
    return require(sec, key, f"spec: [{sec_name}]", SpecError)


def number(sec: dict, sec_name: str, key: str, default: float) -> float:
    """sec[key] (default if absent) as a float; a SpecError if it is not a finite number (the
    models check its range)."""
    return float(check(f"{sec_name}.{key}", sec.get(key, default), interval("(-inf, inf)"), SpecError))


#: longest informational string of a spec (title, note, a [mill] text)
INFO_TEXT_LIMIT = 1000
#: largest measured-data CSV read (bytes)
MAX_DATA_BYTES = 16 << 20
#: most points of a spec's time grid: every point is a row per size (and grade) class of the outputs
MAX_TIMES = 20_000


def floats(where: str, v, max_len: int = MAX_TIMES) -> np.ndarray:
    """v as a 1-D float array of at most max_len numbers, a SpecError naming where if it is not a
    list of numbers or longer."""
    if isinstance(v, list) and len(v) > max_len:
        raise SpecError(f"spec: {where} has {len(v)} values; allowed at most {max_len}")
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError, RecursionError):
        a = None
    if a is None or a.ndim != 1:
        raise SpecError(f"spec: {where} = {shown(v)} must be a list of numbers")
    return a


def text_field(sec: dict, sec_name: str, key: str) -> str:
    """sec[key] as a non-empty string of at most 4096 characters (a file name), a SpecError otherwise."""
    v = sec[key]
    if not isinstance(v, str) or not v or len(v) > 4096 or "\0" in v:
        raise SpecError(f"spec: {sec_name}.{key} = {shown(v)} must be a file name (a string)")
    return v


def check_top(d: dict, allowed: set[str]):
    """SpecError for a top-level entry not in allowed; the informational entries (title, note:
    strings; [mill]: a table of short keys holding finite numbers, booleans or short strings)
    checked for their kind."""
    unknown = set(d) - allowed
    if unknown:
        raise UserError(f"spec: unknown section(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    for k in ("title", "note"):
        if k in d and (not isinstance(d[k], str) or len(d[k]) > INFO_TEXT_LIMIT):
            raise SpecError(f"spec: {k} = {shown(d[k])} must be a string of at most {INFO_TEXT_LIMIT} characters")
    info = d.get("mill", {})
    if not isinstance(info, dict):
        raise SpecError("spec: [mill] must be a table")
    for k, v in info.items():
        if len(k) > 64 or not (isinstance(v, str) and len(v) <= INFO_TEXT_LIMIT or isinstance(v, bool)
                               or is_number(v) and math.isfinite(v)):
            raise SpecError(f"spec: mill.{clip(k)} = {shown(v)}: the informational [mill] table takes keys of at "
                            f"most 64 characters holding finite numbers, booleans or short strings")


def parse_sizes(d: dict) -> np.ndarray:
    sec = section(d, "sizes", {"top_mm", "n", "sieves_mm"})
    if "sieves_mm" in sec:
        if "top_mm" in sec or "n" in sec:
            raise UserError("spec: [sizes] give either sieves_mm or top_mm + n, not both")
        return check_sieves(sec["sieves_mm"], "sizes.sieves_mm")
    return sqrt2_sieves(need(sec, "sizes", "top_mm"), need(sec, "sizes", "n"))


def parse_times(d: dict, default_end: float = 64.0) -> np.ndarray:
    sec = section(d, "time", {"times_min", "t_end_min", "dt_min"}, required=False)
    if "times_min" in sec:
        t = floats("time.times_min", sec["times_min"])
        if t.size > MAX_TIMES:
            raise SpecError(f"spec: time.times_min has {t.size} times; the time grid allows at most {MAX_TIMES}")
        if t.ndim != 1 or t.size == 0 or np.any(~np.isfinite(t)) or np.any(t < 0):
            raise UserError(f"spec: time.times_min = {sec['times_min']!r} must be times >= 0 (min)")
        if np.any(np.diff(t) <= 0):
            raise UserError("spec: time.times_min must be strictly increasing")
        return t
    end = float(check("time.t_end_min", sec.get("t_end_min", default_end), interval("(0, inf) min"), SpecError))
    dt = float(check("time.dt_min", sec.get("dt_min", 1.0), Bound(0, end, lo_open=True, unit="min"), SpecError))
    if end / dt + 1 > MAX_TIMES:
        raise SpecError(f"spec: time.t_end_min / time.dt_min = {end:g} / {dt:g} gives {end / dt + 1:.3g} times; the "
                        f"time grid allows at most {MAX_TIMES} (raise dt_min or give times_min)")
    return np.arange(0.0, end + 0.5 * dt, dt)


def parse_size_feed(sec: dict, n: int) -> np.ndarray:
    if "size_fractions" in sec:
        return check_fractions(sec["size_fractions"], n, "feed.size_fractions")
    w = np.zeros(n)
    w[0] = 1.0
    return w


@dataclass
class KineticsSpec:
    """A kinetics spec: sieves (mm, the sink last), the rate law of Eq. (2.3), the breakage function of
    Eq. (2.8), the feed's mass fractions, the times (min) and, optionally, measured data to fit."""
    sieves_mm: np.ndarray
    rate: RateParams
    breakage: BreakageParams
    feed: np.ndarray
    times_min: np.ndarray
    data_csv: Path | None = None
    fit_mu: bool = False


def load_kinetics_spec(path) -> KineticsSpec:
    d = read_toml(path)
    check_top(d, {"sizes", "rate", "breakage", "feed", "time", "fit", "title", "note", "mill"})
    x = parse_sizes(d)
    r = section(d, "rate", {"A_per_min", "alpha", "mu_mm", "Lambda", "reference", "class_size"})
    rate = RateParams(need(r, "rate", "A_per_min"), need(r, "rate", "alpha"),
                      r.get("mu_mm"), r.get("Lambda", 0.0), r.get("reference", DEFAULT_REFERENCE),
                      r.get("class_size", DEFAULT_RATE_SIZE))
    b = section(d, "breakage", {"Phi", "gamma", "beta"})
    brk = BreakageParams(need(b, "breakage", "Phi"), need(b, "breakage", "gamma"),
                         need(b, "breakage", "beta"))
    feed = parse_size_feed(section(d, "feed", {"size_fractions"}, required=False), x.size)
    t = parse_times(d, 16.0)
    f = section(d, "fit", {"data_csv", "fit_mu"}, required=False)
    csv = (Path(path).parent / text_field(f, "fit", "data_csv")) if "data_csv" in f else None
    return KineticsSpec(x, rate, brk, feed, t, csv, check("fit.fit_mu", f.get("fit_mu", False), choice(True, False),
                                                          SpecError))


def load_size_data(csv_path, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Measured batch data: CSV with a header, column time_min then one mass fraction per class
    (n columns, class 1 first).  Returns times and w[t, i]."""
    p = Path(csv_path)
    text = read_text(p, "fit.data_csv:", MAX_DATA_BYTES, SpecError)
    try:
        arr = np.genfromtxt(io.StringIO(text), delimiter=",", names=True)
    except ValueError as e:
        raise SpecError(f"{p}: not a CSV of numbers ({clip(str(e))})") from None
    cols = arr.dtype.names
    if cols is None or cols[0] != "time_min" or len(cols) != n + 1:
        raise UserError(f"{p}: expected columns time_min + {n} mass fractions, got {cols}")
    a = np.array([arr[c] for c in cols]).T.reshape(-1, n + 1)
    for row in a:
        check_fractions(row[1:], n, f"{p.name} at t = {row[0]:g} min")
    return a[:, 0], a[:, 1:]
