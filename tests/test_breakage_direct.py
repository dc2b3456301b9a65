"""The headline S (pygrind.breakage.headline): the DEM's own breakage on the real record, its
time-block bootstrap interval and convergence diagnostic, against analytic marked-Poisson cases."""
import math
import warnings

import numpy as np
import pytest

from pygrind.breakage.cyclic import S_eq320, survival_collision
from pygrind.breakage.headline import (ConvergenceWarning, S_dem, cumulative_hazard, headline_rate, jackknife_interval,
                                       jackknife_S, survival_real, window_study, without_block)
from pygrind.breakage.histories import Histories
from pygrind.breakage.params import Material

MAT = Material(xE0_Jmm_per_kg=1.0, Eb_J_per_kg=4.0)
MEDIAN, SIGMA, D_MM = 0.3, 1.2, 6.0


def poisson_histories(n=600, T=6.0, rate=lambda t: 10.0 + 0 * t, seed=1, rate_max=10.0):
    """Each rock gets collisions of a Poisson process of intensity rate(t) (thinning), lognormal
    energies independent of everything: the top size decays with S(t) = rate(t) E[P_B] exactly."""
    rng = np.random.default_rng(seed)
    cnt = rng.poisson(rate_max * T, n)
    rock = np.repeat(np.arange(n), cnt)
    tau = rng.random(len(rock)) * T
    keep = rng.random(len(rock)) < rate(tau) / rate_max
    rock, tau = rock[keep], tau[keep]
    E = rng.lognormal(math.log(MEDIAN), SIGMA, len(rock))
    o = np.lexsort((tau, rock))
    return Histories(np.arange(n), np.full(n, D_MM), np.full(n, 1e-3), np.zeros(n, int), 6.675, T,
                     rock[o], tau[o], E[o], "synthetic", revolution_s=0.85)


def mean_pb(mat=MAT):
    """E[P_B] of one collision, by quadrature over the lognormal energy."""
    z = np.linspace(-9, 9, 20001)
    E = np.exp(math.log(MEDIAN) + SIGMA * z)
    pb = np.where(E > mat.xE0_Jmm_per_kg / D_MM, -np.expm1(-(E - mat.xE0_Jmm_per_kg / D_MM) / mat.Eb_J_per_kg), 0.0)
    return float(np.trapezoid(pb * np.exp(-z * z / 2) / math.sqrt(2 * math.pi), z))


def test_real_record_survival_is_the_product_of_per_collision_survivals():
    h = poisson_histories(n=50, T=2.0)
    t = np.array([0.0, 0.5, 1.3, 2.0])
    H = cumulative_hazard(h, MAT, t)
    i = 7
    e, tau = h.ev_E[h.ev_rock == i], h.ev_tau_s[h.ev_rock == i]
    load = np.maximum(e - MAT.E0(D_MM), 0) / 4.0
    for j, tj in enumerate(t):
        assert H[i, j] == pytest.approx(load[tau <= tj].sum(), abs=1e-12)
    # with weakening: the real-record survival equals the per-collision walk inside the window
    mw = MAT.replace(gamma_D=2.0)
    assert np.allclose(survival_real(h, mw, t[:-1]), survival_collision(h, mw, t[:-1]), rtol=1e-12)
    assert np.all(survival_real(h, mw, t[1:]) < survival_real(h, MAT, t[1:]))   # weakening breaks faster
    with pytest.raises(ValueError, match="beyond the record"):
        survival_real(h, MAT, [2.5])


def test_headline_matches_analytic_rate_where_eq320_does_not():
    h = poisson_histories()
    exact = 10.0 * mean_pb() * 60                           # 1/min
    r = headline_rate(h, MAT)
    assert r.S_per_min == pytest.approx(exact, rel=0.05)
    lo, hi = r.ci95_per_min
    assert lo <= exact <= hi and lo < r.S_per_min < hi and r.half_width_rel < 0.1
    assert r.converged and r.drift < 0.1 and r.n_blocks == 7            # 6 s / 0.85 s revolutions
    assert r.block_s == pytest.approx(6.0 / 7) and r.T_rec_s == pytest.approx(6.0)
    assert all(s == pytest.approx(exact, rel=0.12) for s in r.S_halves_per_min)
    # Eq. (3.20) extrapolates each rock's short window: biased low by the rocks' dispersion
    assert S_eq320(h.window(0.0, 0.5), MAT) < 0.8 * exact


def test_without_block_cuts_one_stretch_of_time_from_every_rock():
    h = poisson_histories(n=40, T=2.0)
    cut = without_block(h, 1, 0.5)
    assert cut.T_rec_s == 1.5 and cut.n_events == int(((h.ev_tau_s < 0.5) | (h.ev_tau_s >= 1.0)).sum())
    assert cut.ev_tau_s.max() < 1.5
    # rock by rock, the loads of the remaining stretches are unchanged
    H = cumulative_hazard(h, MAT, [0.5, 1.0, 2.0])
    Hc = cumulative_hazard(cut, MAT, [1.5])
    assert np.allclose(Hc[:, 0], H[:, 0] + H[:, 2] - H[:, 1], atol=1e-12)


def test_jackknife_interval_covers_the_truth_at_about_the_nominal_rate():
    exact = 10.0 * mean_pb() * 60
    hits = 0
    for seed in range(16):
        h = poisson_histories(n=250, T=3.0, seed=100 + seed)
        S, loo, nb = jackknife_S(h, MAT, 0.5)
        assert nb == 6 and S == pytest.approx(S_dem(h, MAT, n=6 * 16 + 1), rel=1e-12)   # the same grid
        lo, hi, se = jackknife_interval(S, loo)
        assert lo < S < hi and se > 0
        hits += lo <= exact <= hi
    assert hits >= 12                   # 95 % nominal: 16 trials give >= 12 with probability > 0.99


def test_drift_is_flagged_when_the_rate_changes_over_the_record():
    h = poisson_histories(T=6.0, rate=lambda t: np.where(t < 1.5, 10.0, 2.5), rate_max=10.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = headline_rate(h, MAT)
    assert not r.converged and r.drift > 0.1
    assert any(issubclass(w.category, ConvergenceWarning) for w in caught)
    assert r.S_halves_per_min[0] > 1.8 * r.S_halves_per_min[1]


def test_window_study_rows():
    h = poisson_histories(n=300, T=4.0)
    rows = window_study(h, MAT, [0.5, 1.0, 2.0, 4.0])
    assert [r["n_windows"] for r in rows] == [8, 4, 2, 1]
    exact = 10.0 * mean_pb() * 60
    for r in rows:
        assert r["S_dem"] == pytest.approx(exact, rel=0.1)       # window-independent
        assert r["S_per_collision"] == pytest.approx(exact, rel=0.1)
    s320 = [r["S_eq320"] for r in rows]
    assert s320 == sorted(s320) and s320[0] < 0.8 * exact          # grows with the window
