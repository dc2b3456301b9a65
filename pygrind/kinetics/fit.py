"""Least-squares estimation of the breakage parameters from batch size distributions
(Lee 2022, §2.1.1 and §4.3.1: back-calculation of A, alpha with Phi, gamma, beta).

Units: mm and min (as in the thesis's Chapter 4).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from ..errors import UserError
from .model import (BreakageParams, RateParams, breakage_matrix, check_sieves, cumulative_breakage,
                    solve_batch, specific_rates)

_BOUNDS = {"A_per_min": (1e-8, np.inf), "alpha": (-5.0, 10.0), "mu_mm": (1e-6, np.inf),
           "Lambda": (0.0, 20.0), "Phi": (0.0, 1.0), "gamma": (1e-3, 20.0), "beta": (1e-3, 50.0)}


@dataclass
class FitResult:
    """Estimated parameters with 1-sigma standard errors from the Jacobian
    (cov = s^2 (J^T J)^-1, s^2 = RSS / (m - p))."""
    rate: RateParams
    breakage: BreakageParams
    names: list[str]
    values: np.ndarray
    stderr: np.ndarray
    covariance: np.ndarray
    rss: float
    n_obs: int
    success: bool
    message: str = ""
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"parameters": {n: float(v) for n, v in zip(self.names, self.values)},
                "conventions": {"reference": self.rate.reference, "class_size": self.rate.class_size},
                "stderr": {n: float(v) for n, v in zip(self.names, self.stderr)},
                "rss": self.rss, "n_obs": self.n_obs, "success": self.success,
                "message": self.message}


def _unpack(names, p, fixed, conventions):
    d = dict(fixed)
    d.update(zip(names, p))
    rate = RateParams(d["A_per_min"], d["alpha"], d.get("mu_mm"), d.get("Lambda", 0.0),
                      **conventions)
    brk = BreakageParams(d["Phi"], d["gamma"], d["beta"])
    return rate, brk


def predict(sieves_mm, rate: RateParams, brk: BreakageParams, w0, times_min) -> np.ndarray:
    """Mass fractions w[t, i] of Eq. (2.9) for the given parameters."""
    S = specific_rates(sieves_mm, rate)
    b = breakage_matrix(cumulative_breakage(sieves_mm, brk))
    return solve_batch(S, b, w0, times_min)


def fit_batch(sieves_mm, w0, times_min, w_measured, guess_rate: RateParams,
              guess_breakage: BreakageParams, fit_mu: bool = False) -> FitResult:
    """Fit A, alpha (and mu, Lambda if ``fit_mu``), Phi, gamma, beta to measured mass
    fractions w_measured[t, i] at times_min (min) from feed w0, by scipy least_squares on the
    mass-fraction residuals of all classes at all times > 0.  The rate-law conventions
    (reference, class_size) are those of ``guess_rate`` and are kept fixed."""
    x = check_sieves(sieves_mm)
    t = np.asarray(times_min, float)
    W = np.asarray(w_measured, float)
    if W.shape != (t.size, x.size):
        raise UserError(f"measured size distributions have shape {W.shape}; expected "
                        f"({t.size} times, {x.size} classes)")
    names = ["A_per_min", "alpha"] + (["mu_mm", "Lambda"] if fit_mu else []) + ["Phi", "gamma", "beta"]
    start = {"A_per_min": guess_rate.A_per_min, "alpha": guess_rate.alpha,
             "mu_mm": guess_rate.mu_mm if guess_rate.mu_mm is not None else float(x[0]),
             "Lambda": guess_rate.Lambda if guess_rate.mu_mm is not None else 2.0,
             "Phi": guess_breakage.Phi, "gamma": guess_breakage.gamma, "beta": guess_breakage.beta}
    fixed = {} if fit_mu else {"mu_mm": guess_rate.mu_mm, "Lambda": guess_rate.Lambda}
    conv = {"reference": guess_rate.reference, "class_size": guess_rate.class_size}
    lo = np.array([_BOUNDS[n][0] for n in names])
    hi = np.array([_BOUNDS[n][1] for n in names])
    p0 = np.clip(np.array([start[n] for n in names], float), lo, hi)
    keep = t > 0

    def resid(p):
        rate, brk = _unpack(names, p, fixed, conv)
        return (predict(x, rate, brk, w0, t[keep]) - W[keep]).ravel()

    res = scipy.optimize.least_squares(resid, p0, bounds=(lo, hi), x_scale="jac",
                                       xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)
    m, k = res.fun.size, len(names)
    rss = float(res.fun @ res.fun)
    J = res.jac
    try:
        cov = np.linalg.pinv(J.T @ J) * (rss / max(m - k, 1))
    except np.linalg.LinAlgError:
        cov = np.full((k, k), np.nan)
    rate, brk = _unpack(names, res.x, fixed, conv)
    return FitResult(rate, brk, names, res.x.copy(), np.sqrt(np.clip(np.diag(cov), 0, None)), cov,
                     rss, m, bool(res.success), str(res.message))


def fit_breakage_function(rel_size, B_values) -> tuple[BreakageParams, np.ndarray]:
    """Fit Eq. (2.8) B = Phi r^gamma + (1 - Phi) r^beta to BII estimates B(r), r = relative size.
    Returns the parameters and their standard errors."""
    r = np.asarray(rel_size, float)
    B = np.asarray(B_values, float)
    ok = np.isfinite(B) & (r > 0)

    def resid(p):
        return p[0] * r[ok] ** p[1] + (1 - p[0]) * r[ok] ** p[2] - B[ok]

    res = scipy.optimize.least_squares(resid, [0.5, 0.7, 3.0], bounds=([0, 1e-3, 1e-3], [1, 20, 50]),
                                       xtol=1e-14, ftol=1e-14, gtol=1e-14)
    m = int(ok.sum())
    rss = float(res.fun @ res.fun)
    cov = np.linalg.pinv(res.jac.T @ res.jac) * (rss / max(m - 3, 1))
    return BreakageParams(*map(float, res.x)), np.sqrt(np.clip(np.diag(cov), 0, None))
