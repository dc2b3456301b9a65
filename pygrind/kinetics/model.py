"""Size-only batch grinding kinetics (Lee 2022, §2.1.1.1-2.1.1.3).

Units: this chapter of the thesis works in **mm and min**, and so does this module
(sizes in mm, times in min, rates in 1/min).  Nothing is converted to SI here.

Size classes
------------
``sieves_mm`` holds the *upper* sieve size of every class, strictly decreasing,
``u_1 > u_2 > ... > u_n``.  Class ``i`` (0-based ``i-1`` in code) holds material in
``(u_{i+1}, u_i]``; the last class ``n`` is the **sink**: everything below ``u_n``.
The sink does not break (S_n = 0) but receives mass, so total mass is conserved.

Conventions (each a named, validated field; docs/chapter4.md gives the evidence)
-------------------------------------------------------------------------------
* representative size of a class (:data:`SIZE_CONVENTIONS`, ``RateParams.class_size``,
  x_i of Eq. 2.3): ``"upper"`` sieve (default), ``"geometric"`` mean or ``"lower"`` sieve;
  the sink counts as one more class with the ratio of the last sieve interval;
* reference size x_0 of Eq. (2.3) (``RateParams.reference``): ``"top"`` (default; x_0 = x_1,
  so S_1 = A before the large-size correction) or a size in mm;
* B_{i,j} (Eq. 2.8): the cumulative mass fraction of the primary fragments of class j finer
  than the upper sieve of class i, with ``x_{i-1}/x_j`` read as ``u_i / u_{j+1}``, so that
  B_{j+1,j} = 1; only sieve ratios enter;
* b_{i,j} = B_{i,j} - B_{i+1,j} with B_{n+1,j} = 0 (the sink collects the rest)."""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import UserError, ValidationError
from ..validation import check, choice, integer, interval, is_number, shown
from ._blas import single_blas_thread

SQRT2 = math.sqrt(2.0)
SIZE_CONVENTIONS = ("upper", "geometric", "lower")   # representative size of a class
REFERENCE_TOP = "top"                                 # x_0 = representative size of class 1
DEFAULT_REFERENCE = REFERENCE_TOP                     # rate-law reference (docs/chapter4.md)
DEFAULT_RATE_SIZE = "upper"                           # x_i of Eq. (2.3): Austin's upper sieve


def check_size_convention(name: str, value) -> str:
    """Validate a representative-size convention; returns it."""
    return check(name, value, choice(*SIZE_CONVENTIONS))


def check_reference(name: str, value) -> str | float:
    """Validate a rate-law reference: ``"top"`` or a size in mm in (0, inf); returns it
    (sizes as float)."""
    if isinstance(value, str) and value == REFERENCE_TOP:
        return value
    if not is_number(value):
        raise ValidationError(f"{name} = {value!r} is not allowed; allowed: 'top' or a size in mm in (0, inf)")
    return float(check(name, value, interval("(0, inf) mm")))


# --------------------------------------------------------------------------
# Parameter dataclasses
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class RateParams:
    """Specific rate of breakage, Eq. (2.3): S = A (x/x0)^alpha / (1 + (x/mu)^Lambda).

    A_per_min: S (1/min) at the reference size x0, before the large-size correction;
    alpha (-); mu_mm: size (mm) where the large-size correction halves S (None = no
    correction, Eq. 4.1); Lambda (-).
    reference: x0, either ``"top"`` (x0 = x_1, the representative size of class 1, so
    S_1 = A) or a size in mm (the usual 1 mm named with Eq. 2.3 is ``1.0``).
    class_size: which size represents class i as x_i (``"upper"``, ``"geometric"``,
    ``"lower"``; see the module docstring).
    """
    A_per_min: float
    alpha: float
    mu_mm: float | None = None
    Lambda: float = 0.0
    reference: str | float = DEFAULT_REFERENCE
    class_size: str = DEFAULT_RATE_SIZE

    def __post_init__(self):
        check("rate.A_per_min", self.A_per_min, interval("[0, inf) 1/min"))
        check("rate.alpha", self.alpha, interval("[-5, 10]"))
        if self.mu_mm is not None:
            check("rate.mu_mm", self.mu_mm, interval("(0, inf) mm"))
            check("rate.Lambda", self.Lambda, interval("[0, 20]"))
        object.__setattr__(self, "reference", check_reference("rate.reference", self.reference))
        check_size_convention("rate.class_size", self.class_size)


@dataclass(frozen=True)
class BreakageParams:
    """Cumulative primary breakage distribution, Eq. (2.8).

    Phi: intercept (-, in [0, 1]); gamma: fines slope (> 0); beta: coarse slope (> 0).
    """
    Phi: float
    gamma: float
    beta: float

    def __post_init__(self):
        check("breakage.Phi", self.Phi, interval("[0, 1]"))
        check("breakage.gamma", self.gamma, interval("(0, 20]"))
        check("breakage.beta", self.beta, interval("(0, 50]"))


# --------------------------------------------------------------------------
# Size grid
# --------------------------------------------------------------------------

#: most size classes a spec may have: 64 sqrt(2) classes span 2^31.5 in size (the solvers' cost
#: grows with the cube of the class count, the liberate outputs with its square)
MAX_CLASSES = 64


def sqrt2_sieves(top_mm: float, n_classes: int) -> np.ndarray:
    """Upper sieve sizes (mm) of ``n_classes`` sqrt(2)-spaced classes, the last being the sink."""
    check("sizes.top_mm", top_mm, interval("(0, inf) mm"))
    n = check("sizes.n (classes, the last one the sink)", n_classes, integer(2, MAX_CLASSES))
    return float(top_mm) / SQRT2 ** np.arange(n)


def check_sieves(sieves_mm, name: str = "sizes.sieves_mm") -> np.ndarray:
    """Validate upper sieve sizes: finite, positive, strictly decreasing, 2 to MAX_CLASSES."""
    try:
        x = np.asarray(sieves_mm, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"{name} = {sieves_mm!r} must be a list of sieve sizes (mm)") from None
    if x.ndim != 1 or not 2 <= x.size <= MAX_CLASSES:
        raise UserError(f"{name} must list 2 to {MAX_CLASSES} sieve sizes (mm), got {sieves_mm!r}"[:300])
    if not np.all(np.isfinite(x)) or np.any(x <= 0):
        raise UserError(f"{name} = {x.tolist()} must be finite and > 0 mm")
    d = np.diff(x)
    if np.any(d >= 0):
        k = int(np.argmax(d >= 0))
        raise UserError(f"{name}: size classes must be strictly decreasing, but entry {k + 1} "
                        f"({x[k + 1]:g} mm) is not smaller than entry {k} ({x[k]:g} mm)")
    return x


def check_fractions(w, n: int, name: str = "feed.size_fractions", tol: float = 1e-6) -> np.ndarray:
    """Validate a mass-fraction vector of length n: entries in [0, 1], sum 1 within ``tol``."""
    try:
        w = np.asarray(w, dtype=float)
    except (TypeError, ValueError, RecursionError):
        raise UserError(f"{name} = {shown(w)} must be a list of mass fractions") from None
    if w.shape != (n,):
        raise UserError(f"{name} has {w.size} entries; {n} expected (one per class)")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or np.any(w > 1):
        raise UserError(f"{name} = {w.tolist()}: every fraction must lie in [0, 1]")
    s = float(w.sum())
    if abs(s - 1.0) > tol:
        raise UserError(f"{name} sums to {s:.9g}; fractions must sum to 1 within {tol:g}")
    return w


def lower_sieves_mm(sieves_mm) -> np.ndarray:
    """Lower sieve of each class, mm: u_{i+1}; the sink's is u_n / (u_{n-1} / u_n), one more
    class with the ratio of the last sieve interval."""
    x = np.asarray(sieves_mm, float)
    return np.append(x[1:], x[-1] * x[-1] / x[-2])


def representative_sizes_mm(sieves_mm, convention: str = "geometric") -> np.ndarray:
    """Size (mm) that represents each class: ``"upper"`` sieve u_i, ``"geometric"`` mean
    sqrt(u_i u_{i+1}) or ``"lower"`` sieve u_{i+1} (sink: see :func:`lower_sieves_mm`)."""
    check_size_convention("class size convention", convention)
    x = np.asarray(sieves_mm, float)
    if convention == "upper":
        return x.copy()
    low = lower_sieves_mm(x)
    return low if convention == "lower" else np.sqrt(x * low)


def class_mid_mm(sieves_mm) -> np.ndarray:
    """Geometric-mean size of each class, mm (``representative_sizes_mm(x, "geometric")``)."""
    return representative_sizes_mm(sieves_mm, "geometric")


def rate_reference_mm(sieves_mm, rate) -> float:
    """x0 of Eq. (2.3)/(4.1) in mm for this grid: the representative size of class 1 when
    ``rate.reference == "top"``, else the given size.  ``rate``: a :class:`RateParams` or a
    grade law (anything with ``reference`` and ``class_size``)."""
    if rate.reference == REFERENCE_TOP:
        return float(representative_sizes_mm(sieves_mm, rate.class_size)[0])
    return float(rate.reference)


# --------------------------------------------------------------------------
# Breakage functions
# --------------------------------------------------------------------------

def specific_rates(sieves_mm, rate: RateParams) -> np.ndarray:
    """Eq. (2.3) [Eq. (4.1) when mu is None]: S_i (1/min) at the representative size x_i of
    each class (``rate.class_size``) relative to x0 (``rate.reference``); the sink gets S = 0."""
    x = representative_sizes_mm(sieves_mm, rate.class_size)
    s = rate.A_per_min * (x / rate_reference_mm(sieves_mm, rate)) ** rate.alpha
    if rate.mu_mm is not None:
        s = s / (1.0 + (x / rate.mu_mm) ** rate.Lambda)
    s[-1] = 0.0
    return s


def cumulative_breakage(sieves_mm, brk: BreakageParams) -> np.ndarray:
    """Eq. (2.8): matrix B[i, j] (0-based), cumulative fraction of primary progeny of class j
    finer than the upper sieve of class i, for i > j (zero elsewhere); B[j+1, j] = 1."""
    x = np.asarray(sieves_mm, float)
    n = x.size
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    low = np.append(x[1:], np.nan)       # lower sieve of class j
    with np.errstate(invalid="ignore"):
        rel = x[i] / low[j]
        B = brk.Phi * rel ** brk.gamma + (1.0 - brk.Phi) * rel ** brk.beta
    return np.where(i > j, B, 0.0)


def breakage_matrix(B: np.ndarray) -> np.ndarray:
    """b[i, j] = B[i, j] - B[i+1, j] (Eq. 2.8 -> b_ij of Eq. 2.9); the sink takes B[n-1, j].
    Each column j < n-1 sums to B[j+1, j] = 1 (mass conservation)."""
    B = np.asarray(B, float)
    Bn = np.vstack([B[1:], np.zeros((1, B.shape[1]))])
    b = B - Bn
    n = B.shape[0]
    return np.where(np.tri(n, k=-1, dtype=bool), b, 0.0)


def rate_matrix(S: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Matrix M of the batch equation (2.9), dw/dt = M w: M = b diag(S) - diag(S)."""
    S = np.asarray(S, float)
    return b * S[None, :] - np.diag(S)


# --------------------------------------------------------------------------
# Solutions of Eq. (2.9)
# --------------------------------------------------------------------------

def reid_coefficients(S: np.ndarray, b: np.ndarray, w0: np.ndarray) -> np.ndarray:
    """Eq. (2.11): Reid coefficients a[i, j], computed top size first.  Requires distinct S."""
    S = np.asarray(S, float)
    n = S.size
    a = np.zeros((n, n))
    a[0, 0] = w0[0]
    for i in range(1, n):
        # a_ij = 1/(S_i - S_j) * sum_{k=j}^{i-1} S_k b_ik a_kj   (j < i)
        contrib = (S[:i] * b[i, :i]) @ a[:i, :i]          # sum over k of S_k b_ik a_kj, shape (i,)
        a[i, :i] = contrib / (S[i] - S[:i])
        a[i, i] = w0[i] - a[i, :i].sum()
    return a


def _min_rel_gap(S: np.ndarray) -> float:
    s = np.sort(np.asarray(S, float))
    scale = max(float(np.max(np.abs(s))), 1e-300)
    return float(np.min(np.diff(s))) / scale if s.size > 1 else np.inf


# relative gap below which the Reid coefficients lose too many digits to cancellation
REID_MIN_REL_GAP = 1e-3
# largest tolerated rounding-error estimate of the Reid sum before falling back to expm
REID_MAX_ERR = 1e-12


def solve_batch(S, b, w0, times_min, method: str = "auto") -> np.ndarray:
    """Solve Eq. (2.9) for mass fractions w[t, i] at ``times_min``.

    method: "reid" (Eqs. 2.10-2.11), "expm" (scipy matrix exponential) or "auto":
    Reid unless two S values are equal or nearly equal (relative gap < REID_MIN_REL_GAP),
    where Eq. (2.11) divides by zero, or unless the Reid coefficients are so large that
    the sum (2.10) cancels catastrophically (eps * max_i sum_j |a_ij| > REID_MAX_ERR);
    then the matrix exponential is used.
    """
    S = np.asarray(S, float)
    w0 = np.asarray(w0, float)
    t = np.atleast_1d(np.asarray(times_min, float))
    if np.any(t < 0) or not np.all(np.isfinite(t)):
        raise UserError(f"times_min = {t.tolist()} must be finite and >= 0")
    if method == "auto":
        method = "expm"
        if _min_rel_gap(S) >= REID_MIN_REL_GAP:
            a = reid_coefficients(S, b, w0)
            # rounding error of sum_j a_ij exp(-S_j t) is about eps * sum_j |a_ij|
            if np.all(np.isfinite(a)) and np.finfo(float).eps * np.abs(a).sum(1).max() < REID_MAX_ERR:
                return np.exp(-np.outer(t, S)) @ a.T      # Eq. (2.10)
    if method == "reid":
        a = reid_coefficients(S, b, w0)
        return np.exp(-np.outer(t, S)) @ a.T          # Eq. (2.10): w_i = sum_j a_ij exp(-S_j t)
    if method == "expm":
        return propagate_expm(rate_matrix(S, b), w0, t)
    raise UserError(f"method = {method!r}; allowed: 'auto', 'reid', 'expm'")


def propagate_expm(M: np.ndarray, w0: np.ndarray, times_min, blas_limited: bool = False) -> np.ndarray:
    """w(t) = expm(M t) w0 for each time; consecutive equal steps reuse one exponential
    (a uniform time grid costs one expm).  Returns w[t, :].  ``blas_limited``: the caller
    already holds :func:`single_blas_thread` (saves entering it again per call)."""
    t = np.atleast_1d(np.asarray(times_min, float))
    order = np.argsort(t, kind="stable")
    out = np.empty((t.size, w0.size))
    cache: dict[float, np.ndarray] = {}
    w = np.asarray(w0, float).copy()
    t_prev = 0.0
    with contextlib.nullcontext() if blas_limited else single_blas_thread():
        for idx in order:
            dt = float(t[idx]) - t_prev
            if dt > 0:
                key = round(dt, 12)
                E = cache.get(key)
                if E is None:
                    E = scipy.linalg.expm(M * dt)
                    cache[key] = E
                w = E @ w
            out[idx] = w
            t_prev = float(t[idx])
    return out


# --------------------------------------------------------------------------
# Size distribution summaries
# --------------------------------------------------------------------------

def cumulative_passing(w: np.ndarray) -> np.ndarray:
    """Cumulative fraction finer than each class's upper sieve: P_i = sum_{k>=i} w_k
    (works on the last axis)."""
    w = np.asarray(w, float)
    return np.flip(np.cumsum(np.flip(w, -1), -1), -1)


def passing_size(sieves_mm, w, fraction: float = 0.8) -> np.ndarray:
    """Size (mm) at which the cumulative passing equals ``fraction`` (P80 for 0.8), by linear
    interpolation of passing against log size between sieves.  NaN if below the sink's sieve."""
    check("fraction", fraction, interval("(0, 1)"))
    x = np.asarray(sieves_mm, float)
    P = cumulative_passing(w)
    P = np.atleast_2d(P)
    out = np.full(P.shape[0], np.nan)
    lx = np.log(x)
    for r, p in enumerate(P):
        # p decreases with index (finer sieves); find k with p[k] >= f > p[k+1]
        above = np.nonzero(p >= fraction)[0]
        if above.size == 0:
            continue
        k = int(above.max())
        if k == x.size - 1:
            continue  # the fraction is reached only inside the sink
        p1, p2 = p[k], p[k + 1]
        frac = (p1 - fraction) / (p1 - p2) if p1 > p2 else 0.0
        out[r] = math.exp(lx[k] + frac * (lx[k + 1] - lx[k]))
    return out if np.ndim(w) > 1 else out[0]


# --------------------------------------------------------------------------
# BII method, Eqs. (2.4)-(2.7)
# --------------------------------------------------------------------------

def bii_estimate(w_initial, w_t) -> np.ndarray:
    """Eq. (2.7): estimate B_{i,1} (i = 2..n, 0-based rows 1..n-1) from a single-fraction test.

    w_initial, w_t: mass fractions per class at time 0 and after a short grinding time.
    P_i is the fraction finer than the upper sieve of class i.  Returns B[1:], with
    B_{2,1} = 1 by construction.  Exact when S_j B_{i,j} depends on i only (the
    compensation condition of Austin and Luckie).
    """
    P0 = cumulative_passing(np.asarray(w_initial, float))
    Pt = cumulative_passing(np.asarray(w_t, float))
    if P0.shape != Pt.shape:
        raise UserError("bii_estimate: the two size distributions have different lengths")
    with np.errstate(divide="ignore", invalid="ignore"):
        num = np.log((1.0 - P0[1:]) / (1.0 - Pt[1:]))
    den = num[0]
    if not den > 0:
        raise UserError("bii_estimate: the top class did not break (P_2 unchanged); "
                        "use a longer grinding time or check the data")
    return num / den
