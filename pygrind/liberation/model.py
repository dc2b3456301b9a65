"""Coupled size-grade batch grinding model (Lee 2022, Eq. 2.12, §2.1.1.4 and §4.3).

Units: sizes in mm and times in min, the thesis's units for Chapter 4 (no SI conversion).

State: mass fractions ``w[j, k]`` of size class j (sqrt(2) classes, upper sieves decreasing,
the last one the non-breaking sink) and grade class k (12 classes of
:mod:`pygrind.liberation.grades`).  Eq. (2.12) reads

    dw[i, l]/dt = -S[i, l] w[i, l] + sum_{j < i} sum_k S[j, k] b[i, l | j, k] w[j, k]

with b[i, l | j, k] = b_size[i | j; g_k] * p[l | g_k, d_j, d_i, D_lib]:
the size part from Eq. (2.8) with Phi, gamma, beta at the parent grade, and the grade part
from the Andrews-Mika/King/beta model (Eqs. 2.13-2.26).  Following §4.3.1 (Fig. 4.5),
alpha, Phi, gamma and beta vary linearly with grade and A is constant; S follows Eq. (4.1)
(Eq. 2.3 if mu is given).

Conventions the thesis does not state, each a named field (see
:mod:`pygrind.kinetics.model` and docs/chapter4.md):

* ``GradeLaw.reference`` and ``GradeLaw.class_size``: x0 and x_i of Eq. (4.1), as
  :class:`pygrind.kinetics.model.RateParams`;
* ``Texture.class_size``: the representative sizes d_p' (parent class) and d_p (progeny
  class) of Eqs. (2.13)-(2.22), and the feed class's size for a "crushed" feed.

The ODE is linear and block lower-triangular in size, so it is solved exactly with the
matrix exponential (scipy), one exponential per distinct time step.  Each liberation size
D_lib of the texture (§4.3.3) gives its own system; results are weight-averaged.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from ..errors import UserError
from ..kinetics._blas import single_blas_thread
from ..kinetics.model import (DEFAULT_RATE_SIZE, DEFAULT_REFERENCE,
                              check_fractions, check_reference, check_sieves,
                              check_size_convention, passing_size, propagate_expm,
                              rate_reference_mm, representative_sizes_mm)
from ..validation import Bound, check, interval
from .grades import GRADE_REP, LIBERATED_GRADE, N_GRADES, progeny_grade_distribution

DEFAULT_GRADE_SIZE = "upper"    # d_p, d_p' of Eqs. (2.13)-(2.22) (docs/chapter4.md)


# --------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class GradeSample:
    """Breakage parameters measured on one grade sample (Tables 4.3-4.4) and its mineral
    grade (§4.3.1).  A in 1/min."""
    name: str
    grade: float
    A_per_min: float
    alpha: float
    Phi: float
    gamma: float
    beta: float

    def __post_init__(self):
        check(f"samples[{self.name}].grade", self.grade, interval("[0, 1]"))
        check(f"samples[{self.name}].A_per_min", self.A_per_min, interval("(0, inf) 1/min"))
        check(f"samples[{self.name}].Phi", self.Phi, interval("[0, 1]"))
        check(f"samples[{self.name}].gamma", self.gamma, interval("(0, 20]"))
        check(f"samples[{self.name}].beta", self.beta, interval("(0, 50]"))


@dataclass(frozen=True)
class GradeLaw:
    """Breakage parameters linear in grade (§4.3.1, Fig. 4.5): value(g) = c0 + c1 g for
    alpha, Phi, gamma, beta; A constant (1/min); optional mu (mm), Lambda of Eq. (2.3);
    ``reference`` (x0: ``"top"`` or mm) and ``class_size`` (x_i) of Eq. (4.1), as in
    :class:`pygrind.kinetics.model.RateParams`."""
    A_per_min: float
    alpha: tuple[float, float]
    Phi: tuple[float, float]
    gamma: tuple[float, float]
    beta: tuple[float, float]
    mu_mm: float | None = None
    Lambda: float = 0.0
    reference: str | float = DEFAULT_REFERENCE
    class_size: str = DEFAULT_RATE_SIZE

    def __post_init__(self):
        object.__setattr__(self, "reference", check_reference("breakage.reference", self.reference))
        check_size_convention("breakage.class_size", self.class_size)

    @classmethod
    def from_samples(cls, samples: list[GradeSample], mu_mm=None, Lambda=0.0,
                     reference=DEFAULT_REFERENCE, class_size: str = DEFAULT_RATE_SIZE) -> "GradeLaw":
        """Least-squares straight lines through the samples (one sample: constant law)."""
        if not samples:
            raise UserError("breakage samples: at least one sample is needed")
        g = np.array([s.grade for s in samples])
        A = np.array([s.A_per_min for s in samples])
        if np.ptp(A) > 1e-9 * A.max():
            raise UserError(f"breakage samples: A must be the same for every grade (§4.3.1), got "
                            f"{A.tolist()}")

        def line(vals):
            v = np.asarray(vals, float)
            if len(samples) == 1 or np.ptp(g) == 0:
                return (float(v.mean()), 0.0)
            c1, c0 = np.polyfit(g, v, 1)
            return (float(c0), float(c1))

        law = cls(float(A[0]), line([s.alpha for s in samples]), line([s.Phi for s in samples]),
                  line([s.gamma for s in samples]), line([s.beta for s in samples]), mu_mm, Lambda,
                  reference, class_size)
        law.check()
        return law

    def at(self, g):
        """(alpha, Phi, gamma, beta) at grade(s) g."""
        g = np.asarray(g, float)
        return tuple(c[0] + c[1] * g for c in (self.alpha, self.Phi, self.gamma, self.beta))

    def check(self):
        """The linear laws must stay valid over the whole grade range [0, 1]."""
        ends = np.array([0.0, 1.0])
        alpha, Phi, gamma, beta = self.at(ends)
        for name, v, lo, hi in (("Phi", Phi, 0.0, 1.0), ("gamma", gamma, 1e-6, None),
                                ("beta", beta, 1e-6, None)):
            if np.any(v < lo) or (hi is not None and np.any(v > hi)):
                raise UserError(f"breakage law: {name}(grade) = {v.tolist()} at grades 0 and 1 "
                                f"leaves the allowed range [{lo:g}, {hi if hi is not None else 'inf'}]")


@dataclass(frozen=True)
class Texture:
    """Liberation parameters: liberation sizes D_lib (mm) with weights (sum 1), delta0 of
    Eq. (2.15) and eta of Eq. (2.22).  Thesis: delta0 = 1.3, eta = 1.6 (§4.3.3).
    ``class_size``: the size representing a class as d_p' (parent) and d_p (progeny) in
    Eqs. (2.13)-(2.22): ``"upper"``, ``"geometric"`` or ``"lower"``."""
    D_lib_mm: tuple[float, ...]
    delta0: float = 1.3
    eta: float = 1.6
    weights: tuple[float, ...] | None = None
    class_size: str = DEFAULT_GRADE_SIZE

    def __post_init__(self):
        D = np.asarray(self.D_lib_mm, float)
        if D.ndim != 1 or D.size == 0 or np.any(~np.isfinite(D)) or np.any(D <= 0):
            raise UserError(f"liberation.D_lib = {list(self.D_lib_mm)} must be positive sizes")
        check("liberation.delta0", self.delta0, interval("(0, 100]"))
        check("liberation.eta", self.eta, interval("(0, 100]"))
        if self.weights is not None:
            check_fractions(self.weights, D.size, "liberation.weights")
        check_size_convention("liberation.class_size", self.class_size)

    @property
    def w(self) -> np.ndarray:
        n = len(self.D_lib_mm)
        return np.full(n, 1.0 / n) if self.weights is None else np.asarray(self.weights, float)


# --------------------------------------------------------------------------
# Model assembly
# --------------------------------------------------------------------------

def grade_rates(sieves_mm, law: GradeLaw) -> np.ndarray:
    """S[j, k] (1/min), Eq. (4.1) [Eq. (2.3) with mu]: A (x_j/x0)^alpha(g_k) at the
    representative size x_j of size class j (``law.class_size``) relative to x0
    (``law.reference``); the sink (last class) does not break."""
    x = representative_sizes_mm(sieves_mm, law.class_size)[:, None]
    alpha = law.at(GRADE_REP)[0][None, :]
    S = law.A_per_min * (x / rate_reference_mm(sieves_mm, law)) ** alpha
    if law.mu_mm is not None:
        S = S / (1.0 + (x / law.mu_mm) ** law.Lambda)
    S[-1, :] = 0.0
    return S


def size_breakage(sieves_mm, law: GradeLaw) -> np.ndarray:
    """b_size[i, j, k]: Eq. (2.8) -> b_ij for parent grade class k (same size convention as
    :func:`pygrind.kinetics.model.cumulative_breakage`); columns sum to 1 for j < n-1."""
    x = np.asarray(sieves_mm, float)
    n = x.size
    _, Phi, gamma, beta = law.at(GRADE_REP)
    low = np.append(x[1:], np.nan)
    with np.errstate(invalid="ignore"):
        rel = (x[:, None] / low[None, :])[..., None]                 # [i, j, 1]
        B = Phi * rel ** gamma + (1.0 - Phi) * rel ** beta           # [i, j, k]
    lower = np.tri(n, k=-1, dtype=bool)[..., None]
    B = np.where(lower, B, 0.0)
    b = B - np.concatenate([B[1:], np.zeros((1, n, N_GRADES))], axis=0)
    return np.where(lower, b, 0.0)


def grade_transfer(sieves_mm, texture: Texture) -> np.ndarray:
    """p[m, i, l, j, k]: grade-class distribution l of the progeny in size i of a parent of
    size j, grade class k, for liberation size m (Eqs. 2.13-2.26); zero for i <= j.  Classes
    are represented by ``texture.class_size`` (d_p' = size of j, d_p = size of i)."""
    x = np.asarray(sieves_mm, float)
    n = x.size
    mid = representative_sizes_mm(x, texture.class_size)
    D = np.asarray(texture.D_lib_mm, float)
    nm = D.size
    m, i, j, k = np.meshgrid(np.arange(nm), np.arange(n), np.arange(n), np.arange(N_GRADES),
                             indexing="ij")
    sel = i > j
    out = np.zeros((nm, n, n, N_GRADES, N_GRADES))                   # [m, i, j, k, l]
    out[sel] = progeny_grade_distribution(GRADE_REP[k[sel]], mid[j[sel]], mid[i[sel]], D[m[sel]],
                                          texture.delta0, texture.eta)
    return np.moveaxis(out, 4, 2)                                     # [m, i, l, j, k]


@dataclass
class SizeGradeModel:
    """Assembled Eq. (2.12) for one sieve set, grade law and texture."""
    sieves_mm: np.ndarray
    law: GradeLaw
    texture: Texture
    S: np.ndarray = field(init=False)          # [j, k]
    b_size: np.ndarray = field(init=False)     # [i, j, k]
    p_grade: np.ndarray = field(init=False)    # [m, i, l, j, k]
    M: np.ndarray = field(init=False)          # [m, N, N], N = n_sizes * 12, size-major

    def __post_init__(self):
        self.sieves_mm = check_sieves(self.sieves_mm)
        self.S = grade_rates(self.sieves_mm, self.law)
        self.b_size = size_breakage(self.sieves_mm, self.law)
        self.p_grade = grade_transfer(self.sieves_mm, self.texture)
        n = self.sieves_mm.size
        N = n * N_GRADES
        # rate of appearance in (i, l) from (j, k): S[j,k] b_size[i,j,k] p[m,i,l,j,k]
        gain = self.p_grade * (self.b_size * self.S[None, :, :])[None, :, None, :, :]
        M = gain.reshape(len(self.texture.D_lib_mm), N, N).copy()
        idx = np.arange(N)
        M[:, idx, idx] -= self.S.ravel()[None, :]
        self.M = M

    @property
    def n_sizes(self) -> int:
        return self.sieves_mm.size

    def solve(self, w0, times_min) -> np.ndarray:
        """Mass fractions w[t, j, k] (texture-averaged) at times_min (min) from the feed w0[j, k]
        (one array, or one per D_lib as [m, j, k]).  Exact: matrix exponential per step."""
        return np.tensordot(self.texture.w, self.solve_each(w0, times_min), axes=(0, 0))

    def solve_each(self, w0, times_min) -> np.ndarray:
        """Per-D_lib solutions w[m, t, j, k]."""
        n, nm = self.n_sizes, len(self.texture.D_lib_mm)
        w0 = np.asarray(w0, float)
        if w0.shape == (n, N_GRADES):
            w0 = np.broadcast_to(w0, (nm, n, N_GRADES))
        if w0.shape != (nm, n, N_GRADES):
            raise UserError(f"feed has shape {w0.shape}; expected ({n}, {N_GRADES}) or "
                            f"({nm}, {n}, {N_GRADES})")
        t = np.atleast_1d(np.asarray(times_min, float))
        if np.any(t < 0) or not np.all(np.isfinite(t)):
            raise UserError(f"times_min = {t.tolist()} must be finite and >= 0")
        out = np.empty((nm, t.size, n, N_GRADES))
        with single_blas_thread():
            for m in range(nm):
                out[m] = propagate_expm(self.M[m], w0[m].ravel(), t,
                                        blas_limited=True).reshape(t.size, n, N_GRADES)
        return out


# --------------------------------------------------------------------------
# Feed
# --------------------------------------------------------------------------

def feed_grade_distribution(mode: str, mean_grade: float, size_mm: float | None = None,
                            parent_size_mm: float | None = None, texture: Texture | None = None,
                            fractions=None) -> np.ndarray:
    """Feed grade-class fractions: returns [12] or, for mode "crushed", [m, 12] (one per D_lib).

    modes:
      "explicit": ``fractions`` (12 values summing to 1);
      "narrow":   all mass in the two representative grades that bracket ``mean_grade``
                  (unliberated feed with exact mean grade);
      "crushed":  the model's own progeny distribution (Eqs. 2.13-2.26) of an unbroken parent of
                  grade ``mean_grade`` and size ``parent_size_mm`` broken to ``size_mm`` (the
                  feed class's representative size), for each D_lib of ``texture``.
    """
    check("feed.grade", mean_grade, interval("[0, 1]"))
    if mode == "explicit":
        f = check_fractions(fractions, N_GRADES, "feed.grade_fractions")
        mean = float(f @ GRADE_REP)
        if abs(mean - mean_grade) > 1e-6:
            raise UserError(f"feed.grade_fractions have mean grade {mean:.6g} but feed.grade = "
                            f"{mean_grade:g}")
        return f
    if mode == "narrow":
        k = int(np.searchsorted(GRADE_REP, mean_grade))
        f = np.zeros(N_GRADES)
        if GRADE_REP[min(k, N_GRADES - 1)] == mean_grade:
            f[k] = 1.0
            return f
        lo, hi = GRADE_REP[k - 1], GRADE_REP[k]
        f[k] = (mean_grade - lo) / (hi - lo)
        f[k - 1] = 1.0 - f[k]
        return f
    if mode == "crushed":
        if texture is None or size_mm is None or parent_size_mm is None:
            raise UserError("feed.grade_model = 'crushed' needs feed.parent_size_mm and the texture")
        check("feed.parent_size_mm", parent_size_mm, Bound(size_mm, None, True, False, unit="mm"))
        D = np.asarray(texture.D_lib_mm, float)
        return progeny_grade_distribution(mean_grade, parent_size_mm, size_mm, D,
                                          texture.delta0, texture.eta)
    raise UserError(f"feed.grade_model = {mode!r}; allowed: 'explicit', 'narrow', 'crushed'")


def feed_state(size_fractions, grade_fractions) -> np.ndarray:
    """Feed w0[j, k] (or [m, j, k]) = size fraction j x grade fraction k (same grade
    distribution in every size class)."""
    s = np.asarray(size_fractions, float)
    g = np.asarray(grade_fractions, float)
    return s[:, None] * g[None, :] if g.ndim == 1 else s[None, :, None] * g[:, None, :]


# --------------------------------------------------------------------------
# Summaries
# --------------------------------------------------------------------------

def mineral_mass(w) -> np.ndarray:
    """Mineral mass sum_jk w[.., j, k] g_k."""
    return np.einsum("...jk,k->...", np.asarray(w, float), GRADE_REP)


def degree_of_liberation(w, threshold: float = LIBERATED_GRADE) -> np.ndarray:
    """§4.3.2: mineral in particles of grade >= threshold (0.9) over all mineral, on the whole
    size-grade distribution w[..., j, k] (Eq. 4.2 aggregation over sizes)."""
    w = np.asarray(w, float)
    lib = GRADE_REP >= threshold - 1e-12
    num = np.einsum("...jk,k->...", w[..., lib], GRADE_REP[lib])
    return num / mineral_mass(w)


def overall_grade_distribution(w, size_idx=None) -> np.ndarray:
    """Eq. (4.2): grade-class fractions over the chosen size classes (default all)."""
    w = np.asarray(w, float)
    if size_idx is not None:
        w = w[..., size_idx, :]
    tot = w.sum(axis=(-1, -2))
    return w.sum(axis=-2) / np.asarray(tot)[..., None]


def grade_distribution_by_size(w) -> np.ndarray:
    """Normalised grade distribution in each size class, [..., j, k] (NaN where empty)."""
    w = np.asarray(w, float)
    tot = w.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, w / tot, np.nan)


@dataclass
class TargetResult:
    target_liberation: float
    time_min: float
    p80_mm: float
    liberation_at_time: float


#: the longest grinding time searched for a liberation target (min): a scan point per dt_min
MAX_TARGET_MIN = 100_000.0


def time_to_liberation(model: SizeGradeModel, w0, target: float, t_max_min: float = 256.0,
                       dt_min: float = 1.0, fraction: float = 0.8) -> TargetResult:
    """Grinding time (min) at which the degree of liberation reaches ``target`` and the product's
    P80 (mm) then (Fig. 4.15): scan a uniform grid, then Brent's method on the exact solution."""
    check("target_liberation", target, interval("(0, 1)"))
    check("target.t_max_min", t_max_min, Bound(0, MAX_TARGET_MIN, lo_open=True, unit="min"))
    t = np.arange(0.0, t_max_min + 0.5 * dt_min, dt_min)
    L = degree_of_liberation(model.solve(w0, t))
    if L[0] >= target:
        tt = 0.0
    else:
        above = np.nonzero(L >= target)[0]
        if above.size == 0:
            raise UserError(f"the degree of liberation reaches only {L.max():.4f} by "
                            f"{t_max_min:g} min; target {target:g} not reached (raise t_max)")
        k = int(above[0])

        def f(tq):
            return float(degree_of_liberation(model.solve(w0, [tq]))[0]) - target

        tt = scipy.optimize.brentq(f, t[k - 1], t[k], xtol=1e-10, rtol=1e-12)
    w = model.solve(w0, [tt])[0]
    p80 = float(passing_size(model.sieves_mm, w.sum(-1), fraction))
    return TargetResult(target, float(tt), p80, float(degree_of_liberation(w)))


# --------------------------------------------------------------------------
# Fitting delta0, eta to measured grade distributions by size
# --------------------------------------------------------------------------

@dataclass
class GradeObservation:
    """Measured grade-class fractions (12) in one size class at one grinding time (min)."""
    time_min: float
    size_index: int
    fractions: np.ndarray


@dataclass
class LiberationFit:
    delta0: float
    eta: float
    stderr: tuple[float, float]
    rss: float
    n_obs: int
    success: bool


def fit_texture(sieves_mm, law: GradeLaw, D_lib_mm, weights, feed, observations,
                guess=(1.0, 1.0), feed_builder=None, grid: int = 7,
                bounds=((0.2, 6.0), (0.2, 6.0)), class_size: str = DEFAULT_GRADE_SIZE,
                xatol: float = 1e-9, fatol: float = 1e-16) -> LiberationFit:
    """Least-squares estimates of delta0 and eta (§4.3.3: thesis 1.3 and 1.6) from measured grade
    distributions by size.  ``feed`` is w0[j, k] or a callable(texture) -> w0 (e.g. a crushed feed
    depending on the texture).  ``class_size`` is the texture's representative-size convention
    (held fixed); ``xatol`` and ``fatol`` are Nelder-Mead's tolerances on log(delta0), log(eta)
    and on the residual sum of squares (it stops when both are met).

    The residuals are continuous but, where the beta distribution is strongly U-shaped (small r),
    extremely steep whenever a grade bound g_u or g_l crosses a class edge: the mass piled at the
    bound changes class almost at once.  Gradient-based least squares then stalls in the ripples,
    so the minimiser is derivative-free: a log-spaced ``grid`` x ``grid`` search (plus ``guess``)
    within ``bounds``, then Nelder-Mead on the residual sum of squares.  Standard errors come from
    a central-difference Jacobian with a 1e-3 relative step (indicative only).
    """
    obs = list(observations)
    if not obs:
        raise UserError("fit_texture: no grade observations")
    times = np.array(sorted({o.time_min for o in obs}))
    tix = {t: i for i, t in enumerate(times)}
    meas = np.array([check_fractions(o.fractions, N_GRADES, "observation.fractions") for o in obs])
    (lo0, hi0), (lo1, hi1) = bounds

    def resid(p):
        tex = Texture(tuple(D_lib_mm), float(p[0]), float(p[1]),
                      None if weights is None else tuple(weights), class_size)
        model = SizeGradeModel(np.asarray(sieves_mm, float), law, tex)
        w0 = feed(tex) if callable(feed) else feed
        gd = grade_distribution_by_size(model.solve(w0, times))
        pred = np.array([gd[tix[o.time_min], o.size_index] for o in obs])
        return np.nan_to_num(pred - meas, nan=1.0).ravel()

    def rss_of(q):                      # q = log parameters, clipped to the bounds
        p = np.exp(np.clip(q, np.log([lo0, lo1]), np.log([hi0, hi1])))
        r = resid(p)
        return float(r @ r)

    cands = [np.log(np.clip(np.asarray(guess, float), [lo0, lo1], [hi0, hi1]))]
    for a in np.linspace(np.log(lo0), np.log(hi0), grid):
        for b in np.linspace(np.log(lo1), np.log(hi1), grid):
            cands.append(np.array([a, b]))
    vals = [rss_of(c) for c in cands]
    start = cands[int(np.argmin(vals))]
    step = 0.5 * (np.log(hi0 / lo0) / max(grid - 1, 1))
    simplex = np.array([start, start + [step, 0.0], start + [0.0, step]])
    res = scipy.optimize.minimize(rss_of, start, method="Nelder-Mead",
                                  options=dict(initial_simplex=simplex, xatol=xatol, fatol=fatol,
                                               maxiter=2000, maxfev=2000))
    p = np.exp(np.clip(res.x, np.log([lo0, lo1]), np.log([hi0, hi1])))
    r0 = resid(p)
    rss = float(r0 @ r0)
    m = r0.size
    J = np.empty((m, 2))
    for k in range(2):
        h = 1e-3 * p[k]
        e = np.zeros(2)
        e[k] = h
        J[:, k] = (resid(p + e) - resid(p - e)) / (2 * h)
    cov = np.linalg.pinv(J.T @ J) * (rss / max(m - 2, 1))
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    return LiberationFit(float(p[0]), float(p[1]), (float(se[0]), float(se[1])), rss, m,
                         bool(res.success))
