"""Stochastic replay of the recorded collision histories (Lee 2022, §3.3, Fig. 3.12) and the
weakening measure of §3.4.2.

Each effective collision of an unbroken rock breaks it when a seeded uniform random number is
below P_B (Eq. 3.5); unbroken rocks are weakened after each effective collision (Eqs. 3.9-3.12) if
gamma_D is set; broken rocks get t10 from Eq. (3.13) and progeny fractions (§3.3.2).  Histories
are repeated cyclically in time beyond the DEM window (as in :mod:`pygrind.breakage.rate`), so the
replay's expectation is exactly ``rate.survival_collision`` and the two converge as rocks are added.
The same seed gives the same result.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .histories import Histories
from .params import Material
from .progeny import progeny_mass_fractions
from .rate import walk


@dataclass
class ReplayResult:
    seed: int
    t_s: np.ndarray
    w_simulated: np.ndarray        # mass fraction of the rocks not yet broken at t
    w_expected: np.ndarray         # expectation (rate.survival_collision)
    break_time_s: np.ndarray       # per rock, inf if unbroken at t_s[-1]
    break_t10: np.ndarray          # per rock, nan if unbroken
    progeny: dict | None           # mass-weighted mean progeny fractions of the broken rocks


def replay(h: Histories, mat: Material, t_s, seed: int, size_basis: str = "particle",
           progeny_family: str = "rosin_rammler") -> ReplayResult:
    """Seeded replay of h (usually one size class) over the grid t_s (s)."""
    rng = np.random.default_rng(seed)
    wk = walk(h, mat, t_s, rng, size_basis)
    w = h.mass_kg / h.mass_kg.sum()
    sim = (wk.break_time_s[None, :] > wk.t_s[:, None]).astype(float) @ w
    exp_ = np.exp(wk.log_survival).T @ w
    prog = None
    broken = np.flatnonzero(np.isfinite(wk.break_time_s))
    cls = int(h.size_class.min())
    top = h.top_size_mm
    if len(broken) and cls >= 0:
        try:
            acc = None
            for i in broken:
                pf = progeny_mass_fractions(wk.break_t10[i], int(h.size_class[i]), top,
                                            parent_mm=float(h.diameter_mm[i]), family=progeny_family)
                acc = pf.fractions * h.mass_kg[i] if acc is None else acc + pf.fractions * h.mass_kg[i]
            m = h.mass_kg[broken].sum()
            prog = {"classes": pf.classes.tolist(), "sieves_mm": pf.sieves_mm.tolist(),
                    "fractions": (acc / m).tolist(), "mean_t10": float(np.mean(wk.break_t10[broken]))}
        except ValueError:
            prog = None
    return ReplayResult(seed, wk.t_s, sim, exp_, wk.break_time_s, wk.break_t10, prog)


def weakening_measure(t_s, w_with, w_without, w_floor: float = 0.1):
    """§3.4.2: area enclosed by the curve w(t), t = 0 and w = w_floor, with vs without weakening.

    Returns (area_with, area_without, ratio), areas in min (w is dimensionless).  The curves must
    reach w_floor inside the grid (the area is integral of max(w - w_floor, 0) dt)."""
    t = np.asarray(t_s, float) / 60.0
    a = []
    for w in (w_with, w_without):
        w = np.asarray(w, float)
        if w.min() > w_floor:
            raise ValueError(f"curve does not reach w = {w_floor} within t <= {t[-1]:.3g} min; extend the grid")
        a.append(float(np.trapezoid(np.maximum(w - w_floor, 0.0), t)))
    return a[0], a[1], a[0] / a[1]
