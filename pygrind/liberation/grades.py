"""Grade classes and the progeny grade distribution of a breaking binary particle
(Lee 2022, §2.1.1.4, Eqs. 2.13-2.26; grade classes of §4.3.2).

Units: sizes in mm (the thesis's Chapter 4 unit); grades are volume/mass fractions of the
valuable mineral (magnetite) in [0, 1].

Grade classes (§4.3.2): 12 classes, ``{0}``, ten equal intervals ``(0, 0.1], ..., (0.9, 1)``
and ``{1}``.  Each class is represented by a fixed grade, ``GRADE_REP`` = 0, 0.05, 0.15, ...,
0.95, 1 (interval midpoints; exact ends for the liberated classes).

Discretisation: the continuous progeny distribution (transformed beta between King's bounds plus
the liberated ends L0/L1, Eqs. 2.16-2.26) is integrated over each class with scipy's regularised
incomplete beta function.  To conserve mineral, the grade entering the beta shape parameters p, q
(Eqs. 2.18-2.19) is an effective transformed grade chi* in (0, 1), found by root bracketing
(Illinois regula falsi, vectorised) so that the discrete mean ``sum_l p_l * GRADE_REP[l]`` equals
the parent grade g'; a final transfer of the residual (< 1e-12) between two neighbouring classes
makes it equal to rounding error.  Why a root always exists: docs/chapter4.md (grade classes)."""
from __future__ import annotations

import numpy as np
import scipy.special

N_GRADES = 12
GRADE_EDGES = np.linspace(0.0, 1.0, 11)                       # interval edges 0, 0.1, ..., 1
GRADE_REP = np.concatenate([[0.0], 0.5 * (GRADE_EDGES[:-1] + GRADE_EDGES[1:]), [1.0]])
LIBERATED_GRADE = 0.9                                          # "liberated" threshold, §4.3.2


def grade_class_of(g) -> np.ndarray:
    """Index (0..11) of the grade class containing grade g; g <= 0 -> 0, g >= 1 -> 11."""
    g = np.asarray(g, float)
    k = np.ceil(np.round(g * 10.0, 12)).astype(int)           # (e_{k-1}, e_k] -> k
    k = np.clip(k, 1, 10)
    return np.where(g <= 0.0, 0, np.where(g >= 1.0, 11, k))


def king_bounds(g_parent, d_parent_mm, d_progeny_mm, D_lib_mm, delta0):
    """Eqs. (2.13)-(2.15): lower and upper progeny grade bounds (g_l, g_u) of the
    Andrews-Mika diagram.  Values may fall outside [0, 1]; the excess becomes the
    liberated ends L0 / L1 of Eqs. (2.24)-(2.25)."""
    g = np.asarray(g_parent, float)
    ratio = np.asarray(d_parent_mm, float) / np.asarray(d_progeny_mm, float)
    D = np.asarray(D_lib_mm, float)
    delta = np.minimum(delta0 * np.sqrt(D / np.asarray(d_parent_mm, float)), 3.0)   # Eq. (2.15)
    tex = (D / np.asarray(d_progeny_mm, float)) ** delta
    g_u = np.maximum(g * ratio ** 0.2, g * tex)                                   # Eq. (2.13)
    g_l = 1.0 - np.maximum((1.0 - g) * ratio ** 0.2, (1.0 - g) * tex)             # Eq. (2.14)
    return g_l, g_u


def beta_r(d_progeny_mm, D_lib_mm, eta):
    """Eqs. (2.20)-(2.22): r = (1 - f)/f = (d_p / D_lib)^eta, f = 1/(1 + (d_p/D_lib)^eta);
    p + q = r sets the spread (variance sigma^2 = g'(1-g') f)."""
    return (np.asarray(d_progeny_mm, float) / np.asarray(D_lib_mm, float)) ** eta


def _class_probs(chi_star, r, g_l, g_u):
    """Class masses (..., 12) of the transformed beta with p = chi* r, q = (1 - chi*) r on
    [g_l, g_u] (Eqs. 2.17-2.19, 2.23), with L0 (grade <= 0) and L1 (grade >= 1), Eqs. 2.24-2.26."""
    p = (chi_star * r)[..., None]
    q = ((1.0 - chi_star) * r)[..., None]
    x = np.clip((GRADE_EDGES - g_l[..., None]) / (g_u - g_l)[..., None], 0.0, 1.0)   # Eq. (2.17)
    F = scipy.special.betainc(p, q, x)                       # CDF at the edges 0, 0.1, ..., 1
    F = np.where(x <= 0.0, 0.0, np.where(x >= 1.0, 1.0, F))
    out = np.empty(F.shape[:-1] + (N_GRADES,))
    out[..., 0] = F[..., 0]                                  # L0, Eq. (2.24)
    out[..., 1:11] = np.diff(F, axis=-1)
    out[..., 11] = 1.0 - F[..., -1]                          # L1, Eq. (2.25)
    return out


def _one_hot(k, shape):
    out = np.zeros(shape + (N_GRADES,))
    np.put_along_axis(out, np.broadcast_to(np.asarray(k), shape)[..., None], 1.0, axis=-1)
    return out


def progeny_grade_distribution(g_parent, d_parent_mm, d_progeny_mm, D_lib_mm, delta0, eta,
                               tol: float = 1e-13, max_iter: int = 100) -> np.ndarray:
    """Mass fractions (..., 12) of the progeny of one parent grade/size in one progeny size,
    over the 12 grade classes; arguments broadcast.  The discrete mean grade equals
    ``g_parent`` (see the module docstring).  Liberated parents (g' = 0 or 1) produce
    progeny of their own grade."""
    g, dP, dp, D = np.broadcast_arrays(*(np.asarray(a, float) for a in
                                          (g_parent, d_parent_mm, d_progeny_mm, D_lib_mm)))
    shape = g.shape
    out = _one_hot(grade_class_of(g), shape)
    inner = (g > 0.0) & (g < 1.0)
    if not inner.any():
        return out
    g_i, dP_i, dp_i, D_i = g[inner], dP[inner], dp[inner], D[inner]
    g_l, g_u = king_bounds(g_i, dP_i, dp_i, D_i, delta0)
    r = beta_r(dp_i, D_i, eta)

    def mean_err(c, idx):
        P = _class_probs(c, r[idx], g_l[idx], g_u[idx])
        return P, P @ GRADE_REP - g_i[idx]

    # bracket: chi* -> 0 puts all mass at g_l, chi* -> 1 at g_u
    a = np.zeros_like(g_i)
    b = np.ones_like(g_i)
    fa = GRADE_REP[grade_class_of(g_l)] - g_i
    fb = GRADE_REP[grade_class_of(g_u)] - g_i
    c = (g_i - g_l) / (g_u - g_l)                    # thesis start value chi(g'), Eq. (2.18)
    P, fc = mean_err(c, slice(None))
    side = np.zeros(g_i.shape, int)                  # Illinois bookkeeping
    act = np.nonzero(np.abs(fc) > tol)[0]            # iterate on the unconverged entries only
    for _ in range(max_iter):
        if act.size == 0:
            break
        ca, fca = c[act], fc[act]
        lo = fca < 0
        a[act] = np.where(lo, ca, a[act])
        fa[act] = np.where(lo, fca, fa[act])
        b[act] = np.where(~lo, ca, b[act])
        fb[act] = np.where(~lo, fca, fb[act])
        # Illinois: halve the stale end's value when the same end moved twice in a row
        new_side = np.where(lo, -1, 1)
        fb[act] = np.where((new_side == -1) & (side[act] == -1), fb[act] * 0.5, fb[act])
        fa[act] = np.where((new_side == 1) & (side[act] == 1), fa[act] * 0.5, fa[act])
        side[act] = new_side
        aa, bb, fa_, fb_ = a[act], b[act], fa[act], fb[act]
        den = fb_ - fa_
        cn = np.where(den != 0, (aa * fb_ - bb * fa_) / np.where(den != 0, den, 1.0), 0.5 * (aa + bb))
        cn = np.where((cn <= aa) | (cn >= bb) | ~np.isfinite(cn), 0.5 * (aa + bb), cn)
        c[act] = cn
        Pa, fa_new = mean_err(cn, act)
        P[act] = Pa
        fc[act] = fa_new
        act = act[(np.abs(fa_new) > tol) & (bb - aa > 1e-15)]
    P = _exact_mean_fix(P, g_i)
    out[inner] = P
    return out


def _exact_mean_fix(P, g):
    """Move the tiny residual between neighbouring classes so that P @ GRADE_REP == g
    to rounding error (keeps sum(P) = 1 and P >= 0)."""
    P = P.copy()
    e = g - P @ GRADE_REP
    rows = np.nonzero(np.abs(e) > 0)[0]
    if rows.size == 0:
        return P
    up = e[rows] > 0
    masked = np.where(np.where(up[:, None], GRADE_REP[None, :] <= g[rows, None],
                               GRADE_REP[None, :] >= g[rows, None]), P[rows], -1.0)
    d = np.argmax(masked, axis=1)
    d = np.where(up, np.minimum(d, N_GRADES - 2), np.maximum(d, 1))
    rcv = np.where(up, d + 1, d - 1)
    step = np.abs(GRADE_REP[rcv] - GRADE_REP[d])
    delta = np.minimum(np.abs(e[rows]) / step, P[rows, d])
    P[rows, d] -= delta
    P[rows, rcv] += delta
    return P
