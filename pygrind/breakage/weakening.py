"""Tavares-King weakening by repeated collisions (Lee 2022, §3.3.1, Eqs. 3.9-3.12, 3.15).

The damage D_n of the n-th collision solves the implicit Eq. (3.10)

    D = ( 2 gamma / (2 gamma - 5 D + 5) * r )^(2 gamma / 5),   r = E / E_f,n-1,

with E the effective energy (E_k - E_0) and E_f the fracture energy where Eq. (3.5) reaches 99 %.
Written as r = D^(5/(2 gamma)) (2 gamma + 5 - 5 D) / (2 gamma), the right side rises
monotonically from 0 at D = 0 to 1 at D = 1, so the root is unique for 0 <= r < 1; r >= 1 means
the collision carries the full fracture energy and D = 1.
"""
from __future__ import annotations

import numpy as np

from ..errors import BreakageParameterError
from .probability import fracture_energy


def _check_gamma(gamma_D) -> np.ndarray:
    g = np.asarray(gamma_D, float)
    if np.any(~(g > 0)) or np.any(~np.isfinite(g)):
        raise BreakageParameterError(f"gamma_D = {gamma_D!r}; allowed (0, inf)")
    return g


def damage_residual(D, r, gamma_D) -> np.ndarray:
    """D - RHS of Eq. (3.10), for checking a solution."""
    g = _check_gamma(gamma_D)
    D = np.asarray(D, float)
    return D - (2 * g / (2 * g - 5 * D + 5) * np.asarray(r, float)) ** (2 * g / 5)


_TABLE_N = 4096
_tables: dict[float, np.ndarray] = {}


def _phi(D, g):
    """Left side of Eq. (3.10) rearranged: phi(D) = D^(5/(2g)) (2g + 5 - 5D) / (2g), rising 0 -> 1."""
    return D ** (2.5 / g) * (2 * g + 5 - 5 * D) / (2 * g)


def _phi_table(g: float) -> np.ndarray:
    tab = _tables.get(g)
    if tab is None:
        tab = _phi(np.linspace(0.0, 1.0, _TABLE_N + 1), g)
        if len(_tables) > 64:
            _tables.clear()
        _tables[g] = tab
    return tab


def damage(r, gamma_D, tol: float = 1e-13, max_iter: int = 60) -> np.ndarray:
    """Eq. (3.10), vectorised bisection on D in [0, 1] for energy ratio(s) r = E / E_f (>= 0).

    The bisection runs on the monotone form phi(D) = r (module docstring), which keeps the bracket
    exact even where the right side of (3.10) is steep; for a scalar gamma_D the starting bracket
    is taken from a 4096-interval table of phi, saving 12 halvings.  It stops when the bracket is
    narrower than tol.  r >= 1 gives D = 1, r <= 0 gives D = 0.
    """
    g = _check_gamma(gamma_D)
    r = np.asarray(r, float)
    if np.any(np.isnan(r)):
        raise BreakageParameterError("damage: energy ratio r contains NaN; allowed [0, inf)")
    rr = np.clip(r, 0.0, 1.0)
    if g.ndim == 0:
        gs = float(g)
        tab = _phi_table(gs)
        j = np.clip(np.searchsorted(tab, rr, side="right") - 1, 0, _TABLE_N - 1)
        lo = j / _TABLE_N
        hi = (j + 1) / _TABLE_N
        width = 1.0 / _TABLE_N
        gg = gs
    else:
        rr, gg = np.broadcast_arrays(rr, g)
        lo = np.zeros(rr.shape)
        hi = np.ones(rr.shape)
        width = 1.0
    n = min(max_iter, max(0, int(np.ceil(np.log2(width / tol)))))
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        up = _phi(mid, gg) < rr
        lo = np.where(up, mid, lo)
        hi = np.where(up, hi, mid)
    D = 0.5 * (lo + hi)
    return np.where(rr >= 1.0, 1.0, np.where(rr <= 0.0, 0.0, D))


def damage_from_energy(E_eff_J_per_kg, Eb_J_per_kg, gamma_D, p_fracture: float = 0.99, **kw) -> np.ndarray:
    """Damage of one collision: Eq. (3.10) with r = (E_k - E_0) / E_f, E_f = E_b ln(1/(1-p)) (§3.3.1)."""
    Ef = fracture_energy(Eb_J_per_kg, p_fracture)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(np.asarray(E_eff_J_per_kg) > 0, np.asarray(E_eff_J_per_kg, float) / Ef, 0.0)
    r = np.where(np.isnan(r), 1.0, r)   # E_f = 0: already fully damaged
    return damage(r, gamma_D, **kw)


def weaken(Eb_J_per_kg, E0_J_per_kg, D):
    """Eqs. (3.9), (3.11), (3.12): E_b,n = E_b,n-1 (1 - D_n), E_0,n = E_0,n-1 (1 - D_n)."""
    keep = 1.0 - np.asarray(D, float)
    return np.asarray(Eb_J_per_kg, float) * keep, np.asarray(E0_J_per_kg, float) * keep
