"""Progeny sizes of a broken rock (Lee 2022, §3.3.2): t10 (Eq. 3.13), t_n family, class fractions.

* t10 = M (1 - exp(-(E_k - E_0,n) / E_b,n)), Eq. (3.13), with the minus sign of Eqs. (2.35) and
  (3.5) (the thesis prints Eq. 3.13 without it).
* t_n (fraction passing x_parent / n) from t10 by one of two families:
  'rosin_rammler', t_n = 1 - (1 - t10)^((9/(n-1))^lam), default lam = 0.62 (pygrind's choice);
  'beta', King's t_n = I_{t10}(a_n, b_n) (scipy.special.betainc), default a_n = 1,
  b_n = (9/(n-1))^lam, which reproduces the Rosin-Rammler family exactly; pass fitted (a_n, b_n).
* mass fractions on sqrt(2) classes: a monotone (PCHIP) spline of the cumulative passing P(x)
  through (x_parent / n, t_n) in log size, at the sieves below the parent, so that B_{j+1,j} = 1;
  ``method`` 'BII' (default, §3.3.2; Austin and Luckie's form of Eq. 2.7,
  B_{i,j} = ln(1 - P(x_i)) / ln(1 - P(x_{j+1}))) or 'BI' (B_{i,j} = P(x_i) / P(x_{j+1})).
* the finest rock class ends at x_min = 1.72 mm (§3.3.2): everything finer is lumped into it by
  default (the mass stays in the mill), or returned apart with ``lump_fines=False``.

Sizes in mm.  The sign of Eq. (3.13), the choice of lam and a worked example: docs/validation.md
(grind regeneration)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.special import betainc

from ..errors import BreakageParameterError
from .probability import breakage_probability

TN_SIZES = (2.0, 4.0, 10.0, 25.0, 50.0, 75.0)
RR_LAMBDA = 0.62
# (a_n, b_n) of King's incomplete-beta t_n family; default = the RR family (a_n = 1), see docstring.
BETA_PARAMS: dict[float, tuple[float, float]] = {n: (1.0, (9.0 / (n - 1.0)) ** RR_LAMBDA) for n in TN_SIZES}
X_MIN_MM = 1.72
PROGENY_METHODS = ("BII", "BI")


def t10_from_energy(E_J_per_kg, E0_J_per_kg, Eb_J_per_kg, M: float) -> np.ndarray:
    """Eq. (3.13) with the sign of Eq. (2.35): t10 = M (1 - exp(-(E_k - E_0,n)/E_b,n)), zero below E_0."""
    if not 0 < M <= 1:
        raise BreakageParameterError(f"M = {M!r}; allowed (0, 1]")
    return M * breakage_probability(E_J_per_kg, E0_J_per_kg, Eb_J_per_kg)


def _check_t10(t10) -> np.ndarray:
    t = np.asarray(t10, float)
    if np.any((t < 0) | (t > 1)) or np.any(np.isnan(t)):
        raise BreakageParameterError(f"t10 has a value outside [0, 1] (min {t.min()}, max {t.max()}); "
                                     f"allowed [0, 1]")
    return t


def tn_rosin_rammler(t10, n, lam: float = RR_LAMBDA) -> np.ndarray:
    """Truncated Rosin-Rammler t_n family: t_n = 1 - (1 - t10)^((9/(n-1))^lam), n > 1."""
    t = _check_t10(t10)
    n = np.asarray(n, float)
    if np.any(n <= 1):
        raise BreakageParameterError(f"n = {n!r}; allowed (1, inf)")
    if not lam > 0:
        raise BreakageParameterError(f"lam = {lam!r}; allowed (0, inf)")
    with np.errstate(divide="ignore"):                    # t10 = 1 -> log(0) = -inf -> t_n = 1
        return -np.expm1((9.0 / (n - 1.0)) ** lam * np.log1p(-t))


def tn_beta(t10, n, params: dict[float, tuple[float, float]] | None = None) -> np.ndarray:
    """King's incomplete-beta t_n family: t_n = I_{t10}(a_n, b_n); n must be a key of params."""
    t = _check_t10(t10)
    params = BETA_PARAMS if params is None else params
    if float(n) not in params:
        raise BreakageParameterError(f"n = {n!r} has no beta parameters; allowed {sorted(params)}")
    a, b = params[float(n)]
    return betainc(a, b, t)


def tn_family(t10, family: str = "rosin_rammler", ns=TN_SIZES, **kw) -> np.ndarray:
    """t_n for each n in ns (last axis), by family 'rosin_rammler' or 'beta'."""
    if family == "rosin_rammler":
        return np.stack([tn_rosin_rammler(t10, n, **kw) for n in ns], axis=-1)
    if family == "beta":
        return np.stack([tn_beta(t10, n, **kw) for n in ns], axis=-1)
    raise BreakageParameterError(f"family = {family!r}; allowed 'rosin_rammler', 'beta'")


def sqrt2_sieves_mm(top_mm: float, x_min_mm: float = X_MIN_MM) -> np.ndarray:
    """Upper sieve sizes of sqrt(2) classes top, top/sqrt2, ... while above x_min, then x_min itself.

    Class c holds sizes in (sieve[c+1], sieve[c]]; the last entry is the lower end of the finest class.
    """
    if not top_mm > x_min_mm > 0:
        raise BreakageParameterError(f"top_mm = {top_mm!r} must exceed x_min_mm = {x_min_mm!r} > 0")
    k = int(np.floor(np.log(top_mm / x_min_mm) / np.log(np.sqrt(2.0)) + 1e-9))
    s = top_mm * 2.0 ** (-0.5 * np.arange(k + 1))
    if s[-1] > x_min_mm * (1 + 1e-9):
        s = np.append(s, x_min_mm)
    return s


def passing_spline(t10: float, parent_mm: float, family: str = "rosin_rammler", **kw) -> PchipInterpolator:
    """Monotone spline of the progeny's cumulative passing vs ln(size) through (x/n, t_n) and (x, 1)."""
    tn = tn_family(float(t10), family, **kw)
    ns = np.asarray(TN_SIZES)
    x = np.concatenate(([parent_mm], parent_mm / ns))[::-1]
    y = np.concatenate(([1.0], tn))[::-1]
    y = np.maximum.accumulate(y)
    return PchipInterpolator(np.log(x), y, extrapolate=True)


@dataclass
class ProgenyFractions:
    """Mass fractions of the progeny of one breakage on the classes below the parent's."""
    classes: np.ndarray            # class indices parent+1 .. last rock class
    fractions: np.ndarray          # mass fraction per class (fines lumped into the last if lump_fines)
    fines: float                   # fraction finer than x_min (0 if lumped)
    sieves_mm: np.ndarray = field(repr=False, default=None)


def cumulative_breakage(passing: np.ndarray, method: str = "BII") -> np.ndarray:
    """B_{i,j} at the sieves x_{j+1} >= x_{j+2} >= ... from the progeny's passing P there (module
    docstring): 'BII' = ln(1 - P_i) / ln(1 - P_{j+1}) (Eq. 2.7 form), 'BI' = P_i / P_{j+1}.
    B_{j+1,j} = 1 in both; a passing of 1 (t10 = 1) is read as 1 - 1e-15, so everything goes to
    the finest classes rather than 0/0; a passing of 0 at x_{j+1} puts everything into class j+1."""
    P = np.minimum.accumulate(np.clip(np.asarray(passing, float), 0.0, 1.0))
    first = (np.arange(len(P)) == 0).astype(float)
    if method == "BII":
        lg = np.log1p(-np.minimum(P, 1.0 - 1e-15))
        return lg / lg[0] if lg[0] < 0 else first
    if method == "BI":
        return P / P[0] if P[0] > 0 else first
    raise BreakageParameterError(f"progeny method = {method!r}; allowed " + ", ".join(map(repr, PROGENY_METHODS)))


def progeny_mass_fractions(t10: float, parent_class: int, top_mm: float, parent_mm: float | None = None,
                           family: str = "rosin_rammler", x_min_mm: float = X_MIN_MM,
                           lump_fines: bool = True, method: str = "BII", **kw) -> ProgenyFractions:
    """Progeny of a rock of class parent_class (sqrt(2) classes from top_mm, finest ending at x_min).

    parent_mm is the size the t_n are relative to (default: the parent class's upper sieve).
    method: 'BII' (default, §3.3.2) or 'BI' (module docstring).  No progeny stays in the parent's
    class; fractions sum to 1 (with fines if not lumped).
    """
    sieves = sqrt2_sieves_mm(top_mm, x_min_mm)
    n_classes = len(sieves) - 1
    if not 0 <= parent_class < n_classes - 1:
        raise BreakageParameterError(f"parent_class = {parent_class!r}; allowed [0, {n_classes - 2}] "
                                     f"(the finest class {n_classes - 1} ends at x_min = {x_min_mm} mm)")
    t10 = float(_check_t10(t10))
    if t10 <= 0:
        raise BreakageParameterError("t10 = 0: an unbroken particle has no progeny; allowed (0, 1]")
    parent_mm = sieves[parent_class] if parent_mm is None else float(parent_mm)
    P = passing_spline(t10, parent_mm, family, **kw)
    lower = sieves[parent_class + 1:]                     # sieves from the parent's lower edge down
    cum = cumulative_breakage(P(np.log(lower)), method)   # B_{j+1,j} = 1: nothing stays in the parent class
    frac = -np.diff(cum)                                  # classes parent+1 .. last
    fines = float(cum[-1])
    if lump_fines:
        frac[-1] += fines
        fines = 0.0
    return ProgenyFractions(np.arange(parent_class + 1, n_classes), frac, fines, sieves)
