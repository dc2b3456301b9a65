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
from pygrind.cli import kinetics as commands
from pygrind.kinetics.fit import fit_batch, predict
from pygrind.kinetics.model import (SIZE_CONVENTIONS, BreakageParams, RateParams, bii_estimate,
                                    breakage_matrix, check_fractions, check_sieves,
                                    cumulative_breakage, cumulative_passing, passing_size,
                                    rate_matrix, rate_reference_mm, reid_coefficients,
                                    representative_sizes_mm, solve_batch, specific_rates,
                                    sqrt2_sieves)
from pygrind.kinetics.spec import load_kinetics_spec

CONC_RATE = RateParams(0.295, 0.8844)                    # Table 4.4, concentrate
CONC_BRK = BreakageParams(0.5757, 0.6569, 3.3023)        # Table 4.3, concentrate
TAIL_RATE = RateParams(0.295, 0.7014)                    # Table 4.4, tailing
TAIL_BRK = BreakageParams(0.3591, 0.5242, 4.1820)        # Table 4.3, tailing

# every rate-law convention: reference x0 ("top" or mm) x representative size of a class
CONVENTIONS = [(ref, cs) for ref in ("top", 1.0, 0.3) for cs in SIZE_CONVENTIONS]
CONV_IDS = [f"x0={ref}-{cs}" for ref, cs in CONVENTIONS]
REID_CONVENTIONS = CONVENTIONS[:6]                       # "top" and 1 mm (a third x0 adds nothing)


def _random_system(rng, n=None, reference="top", class_size="upper"):
    n = int(rng.integers(3, 25)) if n is None else n
    x = sqrt2_sieves(rng.uniform(0.1, 10.0), n)
    rate = RateParams(rng.uniform(0.05, 2.0), rng.uniform(0.0, 2.0),
                      *( (rng.uniform(0.5, 5.0), rng.uniform(1.0, 4.0)) if rng.random() < 0.5 else (None, 0.0)),
                      reference=reference, class_size=class_size)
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
    S = specific_rates(x, RateParams(0.3, 1.1, mu_mm=2.0, Lambda=2.5, reference=1.0))
    # at the reference size x0 = 1 mm, S = A / (1 + (1/mu)^Lambda); at x = mu the correction is 1/2
    assert S[2] == pytest.approx(0.3 / (1 + 0.5 ** 2.5), rel=1e-14)
    assert S[1] == pytest.approx(0.5 * 0.3 * 2.0 ** 1.1, rel=1e-14)
    assert S[-1] == 0.0                                                   # the sink does not break
    S41 = specific_rates(x, RateParams(0.3, 1.1, reference=1.0))           # Eq. (4.1)
    assert S41[:-1] == pytest.approx(0.3 * x[:-1] ** 1.1, rel=1e-14)


def test_rate_reference_top_and_class_sizes():
    x = sqrt2_sieves(0.59, 9)
    # reference "top": x0 is class 1's own size, so S_1 = A exactly whichever size represents a class
    for cs in SIZE_CONVENTIONS:
        S = specific_rates(x, RateParams(0.295, 0.8844, class_size=cs))
        assert S[0] == pytest.approx(0.295, rel=1e-15)
        # sqrt(2) grid: S_i / S_1 = 2^(-alpha (i-1)/2), the same for every class-size convention
        assert S[1:-1] / S[0] == pytest.approx(2.0 ** (-0.8844 * np.arange(1, 8) / 2), rel=1e-13)
    # a size in mm: S_1 = A (x_1 / x0)^alpha with x_1 the chosen representative size of class 1
    up, gm, lo = (representative_sizes_mm(x, c)[0] for c in ("upper", "geometric", "lower"))
    assert (up, lo) == (0.59, pytest.approx(0.59 / math.sqrt(2), rel=1e-15))
    assert gm == pytest.approx(0.59 * 2 ** -0.25, rel=1e-15)
    for cs, x1 in (("upper", up), ("geometric", gm), ("lower", lo)):
        r = RateParams(0.295, 0.8844, reference=1.0, class_size=cs)
        assert specific_rates(x, r)[0] == pytest.approx(0.295 * x1 ** 0.8844, rel=1e-14)
        assert rate_reference_mm(x, r) == 1.0
    assert rate_reference_mm(x, RateParams(0.295, 0.8844, class_size="geometric")) == pytest.approx(gm)
    # with mu: the correction uses the same x_i (absolute sizes), x0 only scales
    r = RateParams(0.3, 1.0, mu_mm=0.2, Lambda=2.0, class_size="lower")
    S = specific_rates(x, r)
    xl = representative_sizes_mm(x, "lower")
    assert S[:-1] == pytest.approx(0.3 * (xl[:-1] / xl[0]) / (1 + (xl[:-1] / 0.2) ** 2), rel=1e-14)
    # the sink's representative sizes continue the last sieve ratio
    assert representative_sizes_mm(x, "lower")[-1] == pytest.approx(x[-1] / math.sqrt(2), rel=1e-14)


def test_rate_conventions_validated_with_clear_errors():
    with pytest.raises(UserError,
                       match=r"rate.reference = 'bottom' is not allowed; allowed: 'top' or a size in mm"):
        RateParams(0.3, 0.8, reference="bottom")
    with pytest.raises(UserError, match=r"rate.reference = -1.0 is out of range; allowed \(0, inf\) mm"):
        RateParams(0.3, 0.8, reference=-1.0)
    with pytest.raises(UserError, match=r"rate.class_size = 'middle' is not allowed; allowed: 'upper', "
                                        r"'geometric', 'lower'"):
        RateParams(0.3, 0.8, class_size="middle")
    assert RateParams(0.3, 0.8, reference=2).reference == 2.0 and isinstance(
        RateParams(0.3, 0.8, reference=2).reference, float)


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

@pytest.mark.parametrize("reference,class_size", REID_CONVENTIONS, ids=CONV_IDS[:6])
def test_reid_equals_matrix_exponential_random_sets(reference, class_size):
    rng = np.random.default_rng(12345)
    worst = 0.0
    n_reid = 0
    for _ in range(80):
        x, S, b, w0 = _random_system(rng, reference=reference, class_size=class_size)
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
    assert n_reid > 25                                      # the Reid branch was really exercised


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


@pytest.mark.parametrize("reference,class_size", CONVENTIONS, ids=CONV_IDS)
def test_batch_solution_against_ode_integration_and_first_order_top_size(reference, class_size):
    x = sqrt2_sieves(0.59, 9)
    S = specific_rates(x, RateParams(0.295, 0.8844, reference=reference, class_size=class_size))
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

@pytest.mark.parametrize("reference,class_size", CONVENTIONS, ids=CONV_IDS)
def test_bii_exact_when_compensation_holds(reference, class_size):
    # S_j B_ij depends on i only when B is one power law with gamma = alpha (Phi = 1 or beta = gamma)
    x = sqrt2_sieves(1.0, 12)
    for alpha, brk in ((0.8, BreakageParams(1.0, 0.8, 3.0)), (1.2, BreakageParams(0.4, 1.2, 1.2))):
        S = specific_rates(x, RateParams(0.5, alpha, reference=reference, class_size=class_size))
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


@pytest.mark.parametrize("reference", ["top", 1.0])
def test_bii_on_thesis_concentrate_parameters_within_few_percent(reference):
    x = sqrt2_sieves(0.59, 9)
    S = specific_rates(x, RateParams(0.295, 0.8844, reference=reference))
    B = cumulative_breakage(x, CONC_BRK)
    w0 = np.eye(9)[0]
    w = solve_batch(S, breakage_matrix(B), w0, [1.0])[0]      # 1 min, as in §4.3.1
    err = np.abs(bii_estimate(w0, w)[1:] / B[2:, 0] - 1)
    assert err.max() < 0.02


def test_top_reference_puts_the_bii_time_in_the_20_to_30_percent_window():
    # §2.1.1.2: BII wants 20-30 % of the feed out of the top size; §4.3.1 used 1 min.  With x0 = top
    # every sample loses 1 - exp(-0.295) = 25.5 %; with x0 = 1 mm, 17-18.5 %.
    x = sqrt2_sieves(0.59, 9)
    for alpha in (0.8323, 0.8844, 0.8477, 0.7014):                       # Table 4.4
        top = 1 - math.exp(-specific_rates(x, RateParams(0.295, alpha))[0])
        one = 1 - math.exp(-specific_rates(x, RateParams(0.295, alpha, reference=1.0))[0])
        assert 0.20 <= top <= 0.30
        assert one < 0.20


@pytest.mark.parametrize("reference,class_size", CONVENTIONS, ids=CONV_IDS)
def test_mass_conserved_and_p80_monotone_under_each_convention(reference, class_size):
    x = sqrt2_sieves(0.59, 13)
    S = specific_rates(x, RateParams(0.295, 0.8844, reference=reference, class_size=class_size))
    b = breakage_matrix(cumulative_breakage(x, CONC_BRK))
    t = np.linspace(0, 64, 33)
    w = solve_batch(S, b, np.eye(13)[0], t)
    assert np.abs(w.sum(1) - 1).max() < 1e-13
    assert w.min() > -1e-14
    p80 = passing_size(x, w, 0.8)
    ok = np.isfinite(p80)
    assert np.all(np.diff(p80[ok]) < 0)                           # grinding only makes it finer


def _p80(rate, brk, t, n=13):
    x = sqrt2_sieves(0.59, n)
    S = specific_rates(x, rate)
    b = breakage_matrix(cumulative_breakage(x, brk))
    return passing_size(x, solve_batch(S, b, np.eye(n)[0], t), 0.8)


def test_grade_ordering_of_fineness_follows_section_4_3_1_only_with_top_reference():
    """§4.3.1: at short times the high-grade product is finer; the tailing is finer after over 32 min.
    Concentrate vs tailing, size-only model, Tables 4.3-4.4."""
    t = np.array([8.0, 16.0, 30.0, 36.0, 48.0])
    conc = _p80(CONC_RATE, CONC_BRK, t)
    tail = _p80(TAIL_RATE, TAIL_BRK, t)
    assert np.all(conc[:3] < tail[:3]) and np.all(tail[3:] < conc[3:])   # crossover in 30-36 min
    # with x0 = 1 mm the tailing is already finer at 8 min (contrary to the text)
    one = dict(reference=1.0)
    c1 = _p80(RateParams(0.295, 0.8844, **one), CONC_BRK, t)
    t1 = _p80(RateParams(0.295, 0.7014, **one), TAIL_BRK, t)
    assert t1[0] < c1[0]


def test_p80_at_38_min_with_one_mm_reference_cannot_be_0_060():
    # the grinding side alone: P80 of the concentrate at the thesis's 38 min, any liberation parameters
    top = _p80(CONC_RATE, CONC_BRK, [38.0])[0]
    one = _p80(RateParams(0.295, 0.8844, reference=1.0), CONC_BRK, [38.0])[0]
    assert top == pytest.approx(0.060, rel=0.10)           # 0.056 mm
    assert one > 0.09                                       # 0.097 mm


# ---------------------------------------------------------------- least squares

@pytest.mark.parametrize("reference,class_size", [("top", "upper"), (1.0, "geometric"), (0.3, "lower")])
def test_least_squares_recovers_parameters_under_each_convention(reference, class_size):
    x = sqrt2_sieves(0.59, 9)
    w0 = np.eye(9)[0]
    t = np.array([0.0, 1.0, 2.0, 4.0, 8.0, 16.0])
    rate = RateParams(0.295, 0.8844, reference=reference, class_size=class_size)
    W = predict(x, rate, CONC_BRK, w0, t)
    res = fit_batch(x, w0, t, W, RateParams(0.2, 0.6, reference=reference, class_size=class_size),
                    BreakageParams(0.4, 0.8, 2.5))
    assert np.allclose(res.values, [0.295, 0.8844, 0.5757, 0.6569, 3.3023], rtol=1e-5)
    assert res.rate.reference == rate.reference and res.rate.class_size == class_size
    assert res.as_dict()["conventions"] == {"reference": rate.reference, "class_size": class_size}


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
    base = ("[sizes]\ntop_mm = 0.59\nn = 3\n[rate]\nA_per_min = 0.3\nalpha = 0.8\n{extra}"
            "[breakage]\nPhi = 0.5\ngamma = 0.6\nbeta = 3.0\n")
    spec.write_text(base.format(extra='reference = "bottom"\n'))
    with pytest.raises(UserError, match="rate.reference = 'bottom' is not allowed"):
        load_kinetics_spec(spec)
    spec.write_text(base.format(extra="reference = 0\n"))
    with pytest.raises(UserError, match=r"rate.reference = 0 is out of range; allowed \(0, inf\) mm"):
        load_kinetics_spec(spec)
    spec.write_text(base.format(extra='class_size = "mean"\n'))
    with pytest.raises(UserError, match="rate.class_size = 'mean' is not allowed; allowed: 'upper'"):
        load_kinetics_spec(spec)
    spec.write_text(base.format(extra='reference = 1.0\nclass_size = "geometric"\n'))
    s = load_kinetics_spec(spec)
    assert (s.rate.reference, s.rate.class_size) == (1.0, "geometric")
    spec.write_text(base.format(extra=""))
    s = load_kinetics_spec(spec)
    assert (s.rate.reference, s.rate.class_size) == ("top", "upper")      # the documented defaults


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
    conv = json.loads((out / "summary.json").read_text())["conventions"]
    assert conv["rate_reference"] == "top" and conv["rate_reference_mm"] == pytest.approx(0.59)
    assert conv["rate_class_size"] == "upper" and conv["rate_sizes_mm"] == pytest.approx(x.tolist())
    df = pd.read_csv(out / "size_distribution.csv")
    assert np.allclose(df.groupby("time_min")["mass_fraction"].sum(), 1.0, atol=1e-12)
    assert (out / "size_distributions.png").stat().st_size > 1000
    assert (out / "bii.png").exists()
