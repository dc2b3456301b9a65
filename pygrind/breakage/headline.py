"""The headline specific rate of breakage: the DEM's own breakage on the real record (Lee 2022,
§3.4.3, Fig. 3.12), with a time-block jackknife interval and a convergence diagnostic.

Estimator (``S_dem``).  Over the recorded window [0, T] each rock's expected survival after grinding
time t <= T is the product over its own collisions up to t of exp(-(E_k - E_0,k)^+ / E_b,k)
(Eq. 3.5; with Tavares-King weakening, Eqs. 3.9-3.12, E_0 and E_b fall after every effective
collision that does not break the rock: the expectation of :mod:`pygrind.grind.decide`).  The
class's remaining mass fraction is E_S(t) = sum_i m_i P_S,i(t) / sum_i m_i (Eq. 3.17), and S is the
first-order slope of ln E_S(t) (Eq. 2.2, through the origin down to 10 %, Fig. 3.8).  Nothing is
repeated or extrapolated beyond the window.

Interval.  The window is cut into n_b time blocks of length L (default about one drum revolution,
at least 4 blocks); block b is cut out of every rock's history at once and S recomputed; the
delete-one-block values give the jackknife standard error and the 95 % interval S +- t(n_b - 1)
times it (:func:`jackknife_S`).

Convergence.  The same estimator on [0, T/2] and on the whole window, on each half and each quarter
started afresh; ``drift`` = |S(T/2) - S(T)| / S(T), with a warning above 10 % (``DRIFT_LIMIT``).

S in 1/min, times in s.  What it assumes against Eq. (3.20), and why a jackknife rather than a
bootstrap: docs/rate.md."""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import t as student_t

from ..errors import ConvergenceWarning
from .cyclic import (SECONDS_PER_MIN, S_eq320, S_eq321, first_order_fit, survival_no_weakening, time_grid_s,
                     walk_collisions)
from .histories import Histories
from .params import Material

DRIFT_LIMIT = 0.10
N_GRID = 16                     # grid points per block (curve resolution)




# ----------------------------------------------------------------------------- per-rock hazard
def effective_loads(h: Histories, mat: Material, size_basis: str = "particle") -> np.ndarray:
    """Per event (E_k - E_0,i)^+ / E_b,i without weakening (0 below e_min): its -ln survival."""
    x = h.sizes_mm(size_basis)
    eff = h.ev_E - mat.E0(x)[h.ev_rock]
    eff = np.where((eff > 0) & (h.ev_E >= mat.e_min_J_per_kg), eff, 0.0)
    return eff / mat.Eb(x)[h.ev_rock]


def cumulative_hazard(h: Histories, mat: Material, t_s, size_basis: str = "particle") -> np.ndarray:
    """(n_rocks, len(t_s)) sum of the loads of each rock's events with tau <= t (no weakening)."""
    t = np.asarray(t_s, float)
    load = effective_loads(h, mat, size_basis)
    col = np.searchsorted(t, h.ev_tau_s, side="left")          # first grid time >= tau
    ok = (col < len(t)) & (load > 0)
    n_t = len(t)
    H = np.bincount(h.ev_rock[ok] * n_t + col[ok], weights=load[ok], minlength=h.n_rocks * n_t)
    return np.cumsum(H.reshape(h.n_rocks, n_t), axis=1)


def log_survival_real(h: Histories, mat: Material, t_s, size_basis: str = "particle") -> np.ndarray:
    """(n_rocks, len(t_s)) expected ln P_S,i(t) on the real record (t <= T_rec), with weakening
    when mat.gamma_D is set (per-collision walk, no repetition)."""
    t = np.asarray(t_s, float)
    if len(t) and t.max() > h.T_rec_s * (1 + 1e-12):
        raise ValueError(f"t = {t.max()} s beyond the record (T = {h.T_rec_s} s): the real record has no "
                         f"history there")
    if not mat.weakening:
        return -cumulative_hazard(h, mat, t, size_basis)
    # walk_collisions() repeats the history beyond T; inside the window it is the real record
    return walk_collisions(h, mat, np.minimum(t, h.T_rec_s * (1 - 1e-12)), None, size_basis).log_survival


def survival_real(h: Histories, mat: Material, t_s, size_basis: str = "particle") -> np.ndarray:
    """E_S(t) of the rocks of h on the real record (Eq. 3.17), mass-weighted."""
    w = h.mass_kg / h.mass_kg.sum()
    return np.exp(log_survival_real(h, mat, t_s, size_basis)).T @ w


def S_dem(h: Histories, mat: Material, size_basis: str = "particle", n: int = 121) -> float:
    """Headline S (1/min): first-order slope of the real-record E_S(t) over [0, T] (module docstring),
    on n grid points.  Like the thesis's first-order plot it uses the curve down to 10 %: a record
    longer than the time to 10 % adds nothing to it (a fast material uses the record's start only,
    and its interval says so)."""
    t = np.linspace(0.0, h.T_rec_s, n)
    return first_order_fit(t, survival_real(h, mat, t, size_basis))


# ----------------------------------------------------------------------------- resampling
def default_block_s(T_s: float, revolution_s: float | None) -> float:
    """About one drum revolution: T / max(4, floor(T / revolution)), so the blocks fill the window
    exactly and there are at least 4 of them."""
    n = 4 if revolution_s is None or not revolution_s > 0 else max(4, int(math.floor(T_s / revolution_s + 1e-9)))
    return float(T_s / n)


def without_block(h: Histories, b: int, L: float) -> Histories:
    """The record with time block [bL, (b+1)L) cut out and the later events moved up by L: each rock
    keeps its own history, one block shorter."""
    tau = h.ev_tau_s
    keep = (tau < b * L) | (tau >= (b + 1) * L)
    t = np.where(tau[keep] >= (b + 1) * L, tau[keep] - L, tau[keep])
    return Histories(h.particle_id, h.diameter_mm, h.mass_kg, h.size_class, h.top_size_mm, h.T_rec_s - L,
                     h.ev_rock[keep], t, h.ev_E[keep], h.source, h.revolution_s)


def jackknife_S(h: Histories, mat: Material, block_s: float, size_basis: str = "particle"
                ) -> tuple[float, np.ndarray, int]:
    """(S on the record cut to whole blocks, the delete-one-block values S_(b), number of blocks).

    Each S_(b) is S_dem on the record with block b cut out (:func:`without_block`), on the same grid
    spacing (N_GRID points per block), with weakening walked along the shortened real history.
    Why not a bootstrap with replacement: a block drawn twice doubles, for every rock at once, that
    block's share of its history; the rocks' dispersion grows and S comes out biased low (docs/rate.md).
    Cutting blocks out never repeats a history, so the values stay unbiased."""
    nb = int(math.floor(h.T_rec_s / block_s + 1e-9))
    if nb < 3:
        raise ValueError(f"block length {block_s} s leaves {nb} block(s) in the {h.T_rec_s} s window; "
                         f"allowed: at least 3 blocks")
    hc = h.window(0.0, nb * block_s)
    S = S_dem(hc, mat, size_basis, n=nb * N_GRID + 1)
    loo = np.array([S_dem(without_block(hc, b, block_s), mat, size_basis, n=(nb - 1) * N_GRID + 1)
                    for b in range(nb)])
    return S, loo, nb


def jackknife_interval(S: float, loo: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """(low, high, standard error) of S from its delete-one-block values: the jackknife standard
    error sqrt((n-1)/n sum (S_(b) - mean)^2) and Student's t with n - 1 degrees of freedom."""
    n = len(loo)
    se = float(math.sqrt((n - 1) / n * float(np.sum((loo - loo.mean()) ** 2))))
    q = float(student_t.ppf(0.5 + level / 2, n - 1))
    return S - q * se, S + q * se, se


# ----------------------------------------------------------------------------- headline
@dataclass
class HeadlineRate:
    """The validated S of one size class and how far it can be trusted (1/min, s)."""
    size_class: int
    n_rocks: int
    T_rec_s: float                         # the record used: cut to whole blocks
    weakening: bool
    S_per_min: float                       # S_dem on the whole record
    ci95_per_min: tuple[float, float]      # time-block jackknife, Student's t
    se_per_min: float                      # jackknife standard error
    block_s: float
    n_blocks: int
    S_first_half_per_min: float            # the same estimator on [0, T/2]
    S_halves_per_min: list[float]          # each half started afresh
    S_quarters_per_min: list[float]        # each quarter started afresh
    drift: float                           # |S(T/2) - S(T)| / S(T)
    converged: bool                        # drift <= DRIFT_LIMIT
    t_s: np.ndarray = field(repr=False, default=None)
    E_S: np.ndarray = field(repr=False, default=None)

    @property
    def half_width_rel(self) -> float:
        lo, hi = self.ci95_per_min
        return (hi - lo) / 2 / self.S_per_min if self.S_per_min > 0 else float("inf")

    def summary(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()
                if not isinstance(v, np.ndarray)} | {"ci95_half_width_rel": self.half_width_rel}


def _parts(h: Histories, mat: Material, k: int, size_basis: str) -> list[float]:
    L = h.T_rec_s / k
    return [S_dem(h.window(j * L, (j + 1) * L), mat, size_basis) for j in range(k)]


def headline_rate(h: Histories, mat: Material, block_s: float | None = None, revolution_s: float | None = None,
                  size_basis: str = "particle", warn: bool = True) -> HeadlineRate:
    """Headline S of the rocks in h (one size class), its interval and convergence (module docstring).
    revolution_s defaults to the run's drum revolution (h.revolution_s)."""
    rev = h.revolution_s if revolution_s is None else revolution_s
    L = default_block_s(h.T_rec_s, rev) if block_s is None else float(block_s)
    S, loo, nb = jackknife_S(h, mat, L, size_basis)
    hc = h.window(0.0, nb * L)              # the record cut to whole blocks, on their grid
    lo, hi, se = jackknife_interval(S, loo)
    S_half = S_dem(hc.window(0.0, hc.T_rec_s / 2), mat, size_basis, n=(nb * N_GRID) // 2 + 1)
    drift = abs(S_half - S) / S if S > 0 else (0.0 if S_half == 0 else float("inf"))
    t = np.linspace(0.0, hc.T_rec_s, 121)
    out = HeadlineRate(int(h.size_class.min()) if h.n_rocks else -1, h.n_rocks, hc.T_rec_s, mat.weakening, S,
                       (lo, hi), se, L, nb, S_half, _parts(hc, mat, 2, size_basis),
                       _parts(hc, mat, 4, size_basis), drift, drift <= DRIFT_LIMIT, t, survival_real(hc, mat, t, size_basis))
    if warn and not out.converged:
        warnings.warn(f"S = {S:.4g} /min moves by {drift:.0%} between T/2 = {h.T_rec_s / 2:.3g} s and "
                      f"T = {h.T_rec_s:.3g} s (limit {DRIFT_LIMIT:.0%}): record longer to converge",
                      ConvergenceWarning, stacklevel=2)
    return out


def window_study(h: Histories, mat: Material, windows_s, size_basis: str = "particle") -> list[dict]:
    """Every estimator against window length (the validation of the headline): for each length L,
    the mean and spread over the non-overlapping sub-windows [jL, (j+1)L) of S_dem, Eq. (3.20),
    the cyclic-repetition slope, Eq. (3.21) and the per-collision mean of P_B per unit time."""
    rows = []
    nomat = mat.replace(gamma_D=None)
    for L in windows_s:
        k = int(math.floor(h.T_rec_s / L + 1e-9))
        if k < 1:
            continue
        vals: dict[str, list[float]] = {"S_dem": [], "S_eq320": [], "S_slope_cyclic": [], "S_eq321": [],
                                        "S_per_collision": []}
        for j in range(k):
            hw = h.window(j * L, (j + 1) * L)
            vals["S_dem"].append(S_dem(hw, mat, size_basis))
            vals["S_eq320"].append(S_eq320(hw, nomat, size_basis))
            tg = time_grid_s(hw, nomat, size_basis=size_basis)
            vals["S_slope_cyclic"].append(first_order_fit(tg, survival_no_weakening(hw, nomat, tg, size_basis)))
            vals["S_eq321"].append(S_eq321(hw, nomat, size_basis))
            pb = -np.expm1(-effective_loads(hw, nomat, size_basis))
            per_rock = np.bincount(hw.ev_rock, weights=pb, minlength=hw.n_rocks)
            vals["S_per_collision"].append(float(np.average(per_rock, weights=hw.mass_kg)) / L * SECONDS_PER_MIN)
        row = {"window_s": float(L), "n_windows": k}
        for name, v in vals.items():
            a = np.asarray(v, float)
            row[name] = float(a.mean())
            row[name + "_sd"] = float(a.std(ddof=1)) if k > 1 else None
        rows.append(row)
    return rows
