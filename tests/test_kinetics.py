"""Size-only batch grinding: Eqs. (2.1)-(2.11), BII (2.4)-(2.7), least-squares fitting, CLI."""
import argparse
import json
import math

import numpy as np
import pandas as pd
import pytest
import scipy.integrate
import scipy.linalg

from pygrind.errors import UserError
from pygrind.kinetics import commands
from pygrind.kinetics.fit import fit_batch, predict
from pygrind.kinetics.model import (BreakageParams, RateParams, bii_estimate, breakage_matrix,
                                    check_fractions, check_sieves, cumulative_breakage,
                                    cumulative_passing, passing_size, rate_matrix,
                                    reid_coefficients, solve_batch, specific_rates, sqrt2_sieves)
from pygrind.kinetics.spec import load_kinetics_spec

CONC_RATE = RateParams(0.295, 0.8844)                    # Table 4.4, concentrate
CONC_BRK = BreakageParams(0.5757, 0.6569, 3.3023)        # Table 4.3, concentrate


def _random_system(rng, n=None):
    n = int(rng.integers(3, 25)) if n is None else n
    x = sqrt2_sieves(rng.uniform(0.1, 10.0), n)
    rate = RateParams(rng.uniform(0.05, 2.0), rng.uniform(0.0, 2.0),
                      *( (rng.uniform(0.5, 5.0), rng.uniform(1.0, 4.0)) if rng.random() < 0.5 else (None, 0.0)))
    brk = BreakageParams(rng.uniform(0, 1), rng.uniform(0.3, 1.5), rng.uniform(1.0, 6.0))
    S = specific_rates(x, rate)
    b = breakage_matrix(cumulative_breakage(x, brk))
    w0 = rng.dirichlet(np.ones(n))
    return x, S, b, w0


def _direct(S, b, w0, t):
    M = rate_matrix(S, b)
    return np.array([scipy.linalg.expm(M * tk) @ w0 for tk in t])


# ---------------------------------------------------------------- breakage functions

def test_rate_function_eq_2_3():
    x = np.array([4.0, 2.0, 1.0, 0.5])
    S = specific_rates(x, RateParams(0.3, 1.1, mu_mm=2.0, Lambda=2.5))
    # at the reference size x0 = 1 mm, S = A / (1 + (1/mu)^Lambda); at x = mu the correction is 1/2
    assert S[2] == pytest.approx(0.3 / (1 + 0.5 ** 2.5), rel=1e-14)
    assert S[1] == pytest.approx(0.5 * 0.3 * 2.0 ** 1.1, rel=1e-14)
    assert S[-1] == 0.0                                                   # the sink does not break
    S41 = specific_rates(x, RateParams(0.3, 1.1))                          # Eq. (4.1)
    assert S41[:-1] == pytest.approx(0.3 * x[:-1] ** 1.1, rel=1e-14)


def test_breakage_matrix_eq_2_8_normalised_and_conserving():
    x = sqrt2_sieves(0.59, 13)
    B = cumulative_breakage(x, CONC_BRK)
    b = breakage_matrix(B)
    n = x.size
    assert np.allclose(np.diag(B, -1), 1.0, atol=1e-15)                   # B_{j+1,j} = 1
    assert np.all(b >= 0)
    assert np.allclose(b[:, :-1].sum(0), 1.0, atol=1e-14)                 # every fragment lands somewhere
    # sqrt(2) grid: B_ij depends on i - j only (normalisable), and B at relative size 1/sqrt(2)
    assert B[5, 2] == pytest.approx(B[4, 1], rel=1e-14)
    r = 1 / math.sqrt(2)
    assert B[2, 0] == pytest.approx(CONC_BRK.Phi * r ** CONC_BRK.gamma
                                    + (1 - CONC_BRK.Phi) * r ** CONC_BRK.beta, rel=1e-14)
    assert np.all(np.triu(B) == 0) and b.shape == (n, n)


# ---------------------------------------------------------------- Reid solution vs expm

def test_reid_equals_matrix_exponential_random_sets():
    rng = np.random.default_rng(12345)
    worst = 0.0
    n_reid = 0
    for _ in range(150):
        x, S, b, w0 = _random_system(rng)
        t = np.sort(rng.uniform(0, 120, 6))
        w = solve_batch(S, b, w0, t, method="auto")
        worst = max(worst, np.abs(w - _direct(S, b, w0, t)).max())
        a = reid_coefficients(S, b, w0)
        if np.all(np.isfinite(a)) and np.finfo(float).eps * np.abs(a).sum(1).max() < 1e-12 \
                and np.min(np.diff(np.sort(S))) / S.max() > 1e-3:
            n_reid += 1
            wr = np.exp(-np.outer(t, S)) @ a.T              # Eq. (2.10) directly
            assert np.abs(wr - _direct(S, b, w0, t)).max() < 1e-10
    assert worst < 1e-10
    assert n_reid > 50                                      # the Reid branch was really exercised


def test_repeated_S_values_fall_back_and_match_analytic():
    # alpha = 0: all breakable classes share one S; the Reid formula would divide by zero
    x = sqrt2_sieves(1.0, 3)
    S = specific_rates(x, RateParams(0.4, 0.0))
    b = breakage_matrix(cumulative_breakage(x, CONC_BRK))
    t = np.array([0.0, 0.5, 3.0, 10.0])
    w = solve_batch(S, b, [1.0, 0.0, 0.0], t)
    s = 0.4
    # analytic: w1 = e^{-st}, w2 = b21 s t e^{-st}, sink = the rest
    assert np.allclose(w[:, 0], np.exp(-s * t), atol=1e-14, rtol=0)
    assert np.allclose(w[:, 1], b[1, 0] * s * t * np.exp(-s * t), atol=1e-14, rtol=0)
    assert np.allclose(w.sum(1), 1.0, atol=1e-14)
    # random systems with exact duplicates inside the chain
    rng = np.random.default_rng(7)
    for _ in range(30):
        x, S, b, w0 = _random_system(rng)
        k = int(rng.integers(0, S.size - 2))
        S[k + 1] = S[k]
        S[rng.integers(0, S.size - 1)] = S[0]
        tt = np.array([0.0, 2.0, 40.0])
        assert np.abs(solve_batch(S, b, w0, tt) - _direct(S, b, w0, tt)).max() < 1e-10


def test_batch_solution_against_ode_integration_and_first_order_top_size():
    x = sqrt2_sieves(0.59, 9)
    S = specific_rates(x, CONC_RATE)
    b = breakage_matrix(cumulative_breakage(x, CONC_BRK))
    w0 = np.eye(9)[0]
    t = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    w = solve_batch(S, b, w0, t)
    # Eq. (2.1)/(2.2): the top size decays first-order with S_1
    assert np.allclose(np.log(w[:, 0]), -S[0] * t, rtol=1e-12)
    M = rate_matrix(S, b)
    sol = scipy.integrate.solve_ivp(lambda _, y: M @ y, (0, 16), w0, t_eval=t, rtol=1e-12,
                                    atol=1e-14, method="DOP853")
    assert np.abs(sol.y.T - w).max() < 1e-9
    assert np.abs(w.sum(1) - 1.0).max() < 1e-13           # mass conservation
    assert np.all(w >= -1e-15)


# ---------------------------------------------------------------- BII method

def test_bii_exact_when_compensation_holds():
    # S_j B_ij depends on i only when B is one power law with gamma = alpha (Phi = 1 or beta = gamma)
    x = sqrt2_sieves(1.0, 12)
    for alpha, brk in ((0.8, BreakageParams(1.0, 0.8, 3.0)), (1.2, BreakageParams(0.4, 1.2, 1.2))):
        S = specific_rates(x, RateParams(0.5, alpha))
        B = cumulative_breakage(x, brk)
        w0 = np.eye(12)[0]
        t1 = -math.log(0.75) / S[0]                         # 25 % of the top size broken
        w = solve_batch(S, breakage_matrix(B), w0, [t1])[0]
        est = bii_estimate(w0, w)
        assert est[0] == 1.0
        assert np.max(np.abs(est[1:] / B[2:, 0] - 1)) < 0.02
        assert np.max(np.abs(est[1:] / B[2:, 0] - 1)) < 1e-10   # in fact exact


def test_bii_biased_when_compensation_fails():
    # alpha far from gamma: the BII estimate is visibly off (the test above could fail)
    x = sqrt2_sieves(1.0, 12)
    S = specific_rates(x, RateParams(0.5, 0.3))
    B = cumulative_breakage(x, BreakageParams(1.0, 1.2, 3.0))
    w0 = np.eye(12)[0]
    w = solve_batch(S, breakage_matrix(B), w0, [-math.log(0.75) / S[0]])[0]
    assert np.max(np.abs(bii_estimate(w0, w)[1:] / B[2:, 0] - 1)) > 0.05


def test_bii_on_thesis_concentrate_parameters_within_few_percent():
    x = sqrt2_sieves(0.59, 9)
    S = specific_rates(x, CONC_RATE)
    B = cumulative_breakage(x, CONC_BRK)
    w0 = np.eye(9)[0]
    w = solve_batch(S, breakage_matrix(B), w0, [1.0])[0]      # 1 min, as in §4.3.1
    err = np.abs(bii_estimate(w0, w)[1:] / B[2:, 0] - 1)
    assert err.max() < 0.02


# ---------------------------------------------------------------- least squares

def test_least_squares_recovers_parameters_noiseless_and_noisy():
    x = sqrt2_sieves(0.59, 9)
    w0 = np.eye(9)[0]
    t = np.array([0.0, 1.0, 2.0, 4.0, 8.0, 16.0])
    W = predict(x, CONC_RATE, CONC_BRK, w0, t)
    guess_r, guess_b = RateParams(0.2, 0.6), BreakageParams(0.4, 0.8, 2.5)
    res = fit_batch(x, w0, t, W, guess_r, guess_b)
    true = np.array([0.295, 0.8844, 0.5757, 0.6569, 3.3023])
    assert np.allclose(res.values, true, rtol=1e-5)
    assert res.rss < 1e-20
    # with noise: estimates within 4 standard errors, and standard errors are finite and > 0
    rng = np.random.default_rng(3)
    Wn = W + rng.normal(0, 0.002, W.shape) * (t[:, None] > 0)
    res2 = fit_batch(x, w0, t, Wn, guess_r, guess_b)
    assert np.all(np.isfinite(res2.stderr)) and np.all(res2.stderr > 0)
    assert np.all(np.abs(res2.values - true) < 4 * res2.stderr)


def test_least_squares_with_mu_lambda():
    x = sqrt2_sieves(4.0, 12)
    w0 = np.zeros(12)
    w0[:3] = [0.5, 0.3, 0.2]
    t = np.array([0.0, 0.5, 1.0, 2.0, 4.0, 8.0])
    rate = RateParams(0.5, 1.0, mu_mm=2.0, Lambda=2.5)
    W = predict(x, rate, CONC_BRK, w0, t)
    res = fit_batch(x, w0, t, W, RateParams(0.4, 0.9, 2.5, 2.0), BreakageParams(0.5, 0.7, 3.0),
                    fit_mu=True)
    assert res.names == ["A_per_min", "alpha", "mu_mm", "Lambda", "Phi", "gamma", "beta"]
    assert np.allclose(res.values, [0.5, 1.0, 2.0, 2.5, 0.5757, 0.6569, 3.3023], rtol=1e-4)


# ---------------------------------------------------------------- summaries, errors

def test_passing_size_interpolation():
    x = np.array([1.0, 0.5, 0.25, 0.125])
    w = np.array([0.2, 0.3, 0.3, 0.2])              # passing 1, 0.8, 0.5, 0.2
    assert passing_size(x, w, 0.8) == pytest.approx(0.5, rel=1e-14)
    assert passing_size(x, w, 0.65) == pytest.approx(math.sqrt(0.5 * 0.25), rel=1e-12)
    assert np.allclose(cumulative_passing(w), [1.0, 0.8, 0.5, 0.2])


def test_clear_errors_for_bad_input(tmp_path):
    with pytest.raises(UserError, match="strictly decreasing"):
        check_sieves([0.59, 0.42, 0.5])
    with pytest.raises(UserError, match="sum"):
        check_fractions([0.5, 0.4], 2)
    with pytest.raises(UserError, match=r"breakage.Phi = 1.2 .*\[0, 1\]"):
        BreakageParams(1.2, 0.6, 3.0)
    spec = tmp_path / "k.toml"
    spec.write_text("[sizes]\nsieves_mm = [0.59, 0.42, 0.6]\n[rate]\nA_per_min = 0.3\nalpha = 0.8\n"
                    "[breakage]\nPhi = 0.5\ngamma = 0.6\nbeta = 3.0\n")
    with pytest.raises(UserError, match="sizes.sieves_mm.*strictly decreasing"):
        load_kinetics_spec(spec)
    spec.write_text("[sizes]\ntop_mm = 0.59\nn = 3\n[rate]\nA_per_min = 0.3\nalpha = 0.8\n"
                    "[breakage]\nPhi = 0.5\ngamma = 0.6\nbeta = 3.0\n[feed]\nsize_fractions = [0.5, 0.4, 0.0]\n")
    with pytest.raises(UserError, match="feed.size_fractions sums to 0.9"):
        load_kinetics_spec(spec)
    spec.write_text("[sizes]\ntop_mm = 0.59\nn = 3\nbogus = 1\n")
    with pytest.raises(UserError, match="unknown key"):
        load_kinetics_spec(spec)


def test_cli_kinetics_with_fit(tmp_path):
    # synthetic "measured" data from the concentrate parameters, then BII + least squares via CLI
    x = sqrt2_sieves(0.59, 9)
    t = np.array([0.0, 1.0, 2.0, 4.0, 8.0, 16.0])
    W = predict(x, CONC_RATE, CONC_BRK, np.eye(9)[0], t)
    pd.DataFrame(np.column_stack([t, W]), columns=["time_min"] + [f"w{i}" for i in range(1, 10)]) \
        .to_csv(tmp_path / "data.csv", index=False, float_format="%.17g")
    spec = tmp_path / "spec.toml"
    spec.write_text("[sizes]\ntop_mm = 0.59\nn = 9\n[rate]\nA_per_min = 0.2\nalpha = 0.7\n"
                    "[breakage]\nPhi = 0.5\ngamma = 0.7\nbeta = 3.0\n[time]\ntimes_min = [0, 1, 4, 16]\n"
                    "[fit]\ndata_csv = \"data.csv\"\n")
    p = argparse.ArgumentParser()
    commands.register(p.add_subparsers())
    args = p.parse_args(["kinetics", str(spec), "--out", str(tmp_path / "out")])
    assert args.func(args) == 0
    out = tmp_path / "out"
    fit = json.loads((out / "fit.json").read_text())
    assert fit["least_squares"]["parameters"]["alpha"] == pytest.approx(0.8844, rel=1e-5)
    assert fit["bii"]["B_i1"][0] == 1.0
    df = pd.read_csv(out / "size_distribution.csv")
    assert np.allclose(df.groupby("time_min")["mass_fraction"].sum(), 1.0, atol=1e-12)
    assert (out / "size_distributions.png").stat().st_size > 1000
    assert (out / "bii.png").exists()
