"""Coupled size-grade model: Eqs. (2.12)-(2.26), texture (§4.3.3), liberation targets, CLI."""
import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pygrind.errors import UserError
from pygrind.cli import liberate as commands
from pygrind.kinetics.model import (SIZE_CONVENTIONS, BreakageParams, RateParams, breakage_matrix,
                                    cumulative_breakage, passing_size,
                                    representative_sizes_mm, solve_batch, specific_rates,
                                    sqrt2_sieves)
from pygrind.liberation.spec import load_liberate_spec
from pygrind.liberation.grades import (GRADE_REP, grade_class_of, king_bounds,
                                       progeny_grade_distribution)
from pygrind.liberation.model import (GradeLaw, GradeObservation, GradeSample, SizeGradeModel,
                                      Texture, degree_of_liberation, feed_grade_distribution,
                                      feed_state, fit_texture, grade_distribution_by_size,
                                      mineral_mass, overall_grade_distribution, time_to_liberation)
from pygrind.liberation.batch import build_liberation, solve_liberation
from pygrind.liberation.texture import liberation_sizes

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SAMPLES = [GradeSample("feed", 0.44, 0.295, 0.8323, 0.4956, 0.6152, 3.6968),
           GradeSample("concentrate", 0.73, 0.295, 0.8844, 0.5757, 0.6569, 3.3023),
           GradeSample("middling", 0.41, 0.295, 0.8477, 0.4996, 0.6378, 4.2308),
           GradeSample("tailing", 0.0, 0.295, 0.7014, 0.3591, 0.5242, 4.1820)]
LAW = GradeLaw.from_samples(SAMPLES)
D_CONC = tuple(np.array([545.03, 433.38, 214.20, 93.80, 40.48]) / 1000)       # Table 4.5, mm

# (rate reference, rate class size, liberation class size): every value of each convention occurs
CONVENTIONS = [("top", "upper", "upper"), ("top", "geometric", "geometric"), ("top", "lower", "lower"),
               (1.0, "upper", "geometric"), (1.0, "geometric", "lower"), (1.0, "lower", "upper"),
               (0.3, "upper", "lower")]
CONV_IDS = [f"x0={r}-rate_{a}-lib_{b}" for r, a, b in CONVENTIONS]


# ---------------------------------------------------------------- grade classes and bounds

def test_grade_classes_section_4_3_2():
    assert GRADE_REP.size == 12 and GRADE_REP[0] == 0 and GRADE_REP[-1] == 1
    assert np.allclose(np.diff(GRADE_REP[1:-1]), 0.1)
    assert grade_class_of([0.0, 1e-9, 0.1, 0.1000001, 0.95, 0.999, 1.0]).tolist() == [0, 1, 1, 2, 10, 10, 11]


def test_king_bounds_limits():
    # progeny as large as the parent and D_lib below it: no spread (both terms <= 1)
    gl, gu = king_bounds(0.4, 0.5, 0.5, 0.1, 1.3)
    assert gl == pytest.approx(0.4) and gu == pytest.approx(0.4)
    # coarse progeny, fine texture: the 0.2-power conservation term governs, Eq. (2.13)
    gl, gu = king_bounds(0.4, 0.5, 0.25, 0.01, 1.3)
    assert gu == pytest.approx(0.4 * 2 ** 0.2) and 1 - gl == pytest.approx(0.6 * 2 ** 0.2)
    # delta is capped at 3 (Eq. 2.15): huge delta0 gives the same bounds as delta = 3
    a = king_bounds(0.4, 0.5, 0.1, 0.45, 100.0)
    b = king_bounds(0.4, 0.5, 0.1, 0.45, 3.0 / np.sqrt(0.45 / 0.5))
    assert np.allclose(a, b)
    assert a[1] == pytest.approx(0.4 * (0.45 / 0.1) ** 3)


def test_progeny_mean_grade_exact_and_distribution_valid():
    rng = np.random.default_rng(1)
    n = 4000
    g = rng.choice(GRADE_REP[1:-1], n)
    dP = rng.uniform(0.02, 2.0, n)
    dp = dP / rng.uniform(1.05, 200.0, n)
    D = rng.uniform(0.005, 1.0, n)
    P = progeny_grade_distribution(g, dP, dp, D, rng.uniform(0.3, 3.0, n), 1.6)
    assert P.shape == (n, 12)
    assert np.all(P >= 0)
    assert np.abs(P.sum(1) - 1).max() < 1e-13
    assert np.abs(P @ GRADE_REP - g).max() < 1e-12            # acceptance: 1e-8
    # also for a non-representative parent grade (used for crushed feeds)
    P2 = progeny_grade_distribution(0.73, 9.5, 0.5, np.array(D_CONC), 1.3, 1.6)
    assert np.abs(P2 @ GRADE_REP - 0.73).max() < 1e-12


def test_progeny_distribution_shape_limits():
    # coarse progeny (d_p >> D_lib): tight around the parent grade; fine progeny: U-shaped
    coarse = progeny_grade_distribution(0.45, 0.6, 0.5, 0.01, 1.3, 1.6)
    assert coarse[5] > 0.99
    fine = progeny_grade_distribution(0.45, 0.6, 0.001, 0.5, 1.3, 1.6)
    assert fine[0] + fine[-1] > 0.95
    assert fine[-1] == pytest.approx(0.45, abs=0.03)            # liberated ends carry the mineral
    # liberated parents stay liberated
    assert np.array_equal(progeny_grade_distribution(0.0, 0.6, 0.01, 0.5, 1.3, 1.6), np.eye(12)[0])
    assert np.array_equal(progeny_grade_distribution(1.0, 0.6, 0.01, 0.5, 1.3, 1.6), np.eye(12)[11])


# ---------------------------------------------------------------- assembled model

def _model(n=13, D=D_CONC, law=LAW, delta0=1.3, eta=1.6, class_size="upper"):
    return SizeGradeModel(sqrt2_sieves(0.59, n), law, Texture(tuple(D), delta0, eta, None, class_size))


def _law(reference, rate_size):
    return GradeLaw.from_samples(SAMPLES, reference=reference, class_size=rate_size)


@pytest.mark.parametrize("reference,rate_size,lib_size", CONVENTIONS, ids=CONV_IDS)
def test_conservation_of_mass_and_mineral_at_every_time(reference, rate_size, lib_size):
    m = _model(13, law=_law(reference, rate_size), class_size=lib_size)
    x = m.sieves_mm
    d_feed = representative_sizes_mm(x, lib_size)[0]
    fg = feed_grade_distribution("crushed", 0.73, d_feed, 9.5, m.texture)
    sf = np.zeros(13)
    sf[0] = 1.0
    w0 = feed_state(sf, fg)
    t = np.arange(0, 64.5, 0.5)
    w = m.solve(w0, t)
    assert np.abs(w.sum((1, 2)) - 1).max() < 1e-10
    assert np.abs(mineral_mass(w) - 0.73).max() < 1e-10
    assert w.min() > -1e-14                                     # grades stay in the 12 classes in [0, 1]
    # per D_lib too, and each progeny column conserves mass and mineral
    assert np.abs(m.solve_each(w0, [64.0]).sum((2, 3)) - 1).max() < 1e-10
    gain = m.p_grade * m.b_size[None, :, None, :, :]           # [m, i, l, j, k]
    col = gain.sum((1, 2))
    assert np.allclose(col[:, :-1, :], 1.0, atol=1e-13)
    minr = (gain * GRADE_REP[None, None, :, None, None]).sum((1, 2))
    assert np.allclose(minr[:, :-1, :], GRADE_REP[None, None, :], atol=1e-13)


@pytest.mark.parametrize("reference,rate_size,lib_size", CONVENTIONS, ids=CONV_IDS)
def test_grade_independent_law_reduces_to_size_only_kinetics(reference, rate_size, lib_size):
    law = GradeLaw.from_samples([GradeSample("one", 0.5, 0.295, 0.8844, 0.5757, 0.6569, 3.3023)],
                                reference=reference, class_size=rate_size)
    m = _model(11, law=law, D=D_CONC[1:4:2], class_size=lib_size)
    x = m.sieves_mm
    fg = feed_grade_distribution("narrow", 0.44)
    sf = np.zeros(11)
    sf[:2] = [0.7, 0.3]
    t = np.array([0.0, 1.0, 4.0, 16.0, 64.0])
    w = m.solve(feed_state(sf, fg), t)
    S = specific_rates(x, RateParams(0.295, 0.8844, reference=reference, class_size=rate_size))
    b = breakage_matrix(cumulative_breakage(x, BreakageParams(0.5757, 0.6569, 3.3023)))
    assert np.abs(w.sum(-1) - solve_batch(S, b, sf, t)).max() < 1e-10
    assert np.abs(m.S[:, 0] - S).max() < 1e-15


def test_grade_rates_reference_top_gives_A_for_every_grade():
    # Table 4.4's single A: with x0 = top, S of the top class is A whatever the grade (alpha(g))
    m = _model(13, law=_law("top", "upper"))
    assert np.allclose(m.S[0], 0.295, rtol=1e-15, atol=0)
    m1 = _model(13, law=_law(1.0, "upper"))
    alpha = LAW.at(GRADE_REP)[0]
    assert np.allclose(m1.S[0], 0.295 * 0.59 ** alpha, rtol=1e-14, atol=0)
    assert np.ptp(m1.S[0]) > 0.01                            # grade-dependent top-size rate
    # the liberation class size moves d_p only: S and b_size do not change with it
    for cs in SIZE_CONVENTIONS:
        mc = _model(13, law=_law("top", "upper"), class_size=cs, D=D_CONC[:1])
        assert np.array_equal(mc.S, _model(13, law=_law("top", "upper"), D=D_CONC[:1]).S)


def test_liberation_class_size_sets_d_p_of_the_grade_transfer():
    # p[m, i, l, j, k] equals the progeny distribution evaluated at the chosen representative sizes
    x = sqrt2_sieves(0.59, 6)
    for cs in SIZE_CONVENTIONS:
        m = SizeGradeModel(x, LAW, Texture(D_CONC[2:3], 1.3, 1.6, None, cs))
        d = representative_sizes_mm(x, cs)
        j, i, k = 1, 4, 6
        expect = progeny_grade_distribution(GRADE_REP[k], d[j], d[i], D_CONC[2], 1.3, 1.6)
        assert np.allclose(m.p_grade[0, i, :, j, k], expect, atol=1e-15)
    with pytest.raises(UserError, match="liberation.class_size = 'mid' is not allowed"):
        Texture(D_CONC, class_size="mid")
    with pytest.raises(UserError, match="breakage.reference = 'bottom' is not allowed"):
        GradeLaw.from_samples(SAMPLES, reference="bottom")
    with pytest.raises(UserError, match="breakage.class_size = 'x' is not allowed"):
        GradeLaw.from_samples(SAMPLES, class_size="x")


def test_liberation_increases_and_liberated_feed_stays_liberated():
    m = _model(10, D=D_CONC[:2])
    sf = np.eye(10)[0]
    w = m.solve(feed_state(sf, feed_grade_distribution("narrow", 0.73)), np.arange(0, 33, 4.0))
    L = degree_of_liberation(w)
    assert L[0] == 0.0 and np.all(np.diff(L) > 0)
    pure = np.zeros(12)
    pure[[0, 11]] = [0.5, 0.5]
    wp = m.solve(feed_state(sf, pure), [10.0])
    assert degree_of_liberation(wp)[0] == pytest.approx(1.0, abs=1e-14)
    assert wp[0][:, 1:11].max() == 0.0


def test_degree_of_liberation_hand_example_and_eq_4_2():
    w = np.zeros((2, 12))
    w[0, 11] = 0.2          # 0.2 of pure mineral
    w[0, 10] = 0.1          # grade 0.95
    w[1, 5] = 0.5           # grade 0.45
    w[1, 0] = 0.2
    mineral = 0.2 + 0.095 + 0.225
    assert degree_of_liberation(w) == pytest.approx((0.2 + 0.095) / mineral)
    og = overall_grade_distribution(w)
    assert og.sum() == pytest.approx(1.0) and og[5] == pytest.approx(0.5)
    gd = grade_distribution_by_size(w)
    assert gd[1, 5] == pytest.approx(0.5 / 0.7)


def test_time_to_liberation_target():
    m = _model(10, D=D_CONC[:3])
    sf = np.eye(10)[0]
    w0 = feed_state(sf, feed_grade_distribution("narrow", 0.73))
    r = time_to_liberation(m, w0, 0.5, t_max_min=128)
    assert degree_of_liberation(m.solve(w0, [r.time_min]))[0] == pytest.approx(0.5, abs=1e-9)
    assert degree_of_liberation(m.solve(w0, [0.95 * r.time_min]))[0] < 0.5
    assert 0.0 < r.p80_mm < 0.59
    with pytest.raises(UserError, match="not reached"):
        time_to_liberation(m, w0, 0.999, t_max_min=4)


def test_thesis_concentrate_target_within_ten_percent():
    """Thesis §4.3.3, Fig. 4.15: about 38 min to 80 % liberation, P80 about 0.060 mm.  The example's
    documented conventions (x0 = top class, upper sieves; docs/chapter4.md) with the assumed feed
    grade distribution give 34.5 min and 0.065 mm: both within 10 %."""
    spec = load_liberate_spec(EXAMPLES / "liberate_concentrate.toml")
    assert (spec.law.reference, spec.law.class_size, spec.texture.class_size) == ("top", "upper", "upper")
    model, w0, _ = build_liberation(spec)
    r = time_to_liberation(model, w0, 0.8)
    assert r.time_min == pytest.approx(38.0, rel=0.10)
    assert r.p80_mm == pytest.approx(0.060, rel=0.10)
    assert r.liberation_at_time == pytest.approx(0.8, abs=1e-9)


def test_eq_2_3_one_mm_reading_misses_the_thesis_pair():
    """With x0 = 1 mm (the usual reference named with Eq. 2.3) the concentrate takes 55 min with the
    upper sieves, and at 38 min its P80 is near 0.10 mm whatever the liberation side does."""
    spec = load_liberate_spec(EXAMPLES / "liberate_concentrate.toml")
    law1 = dataclasses.replace(spec.law, reference=1.0)
    s1 = dataclasses.replace(spec, law=law1)
    model, w0, _ = build_liberation(s1)
    r = time_to_liberation(model, w0, 0.8)
    assert r.time_min > 45.0                                  # 55 min with upper sieves
    p80_38 = passing_size(s1.sieves_mm, model.solve(w0, [38.0])[0].sum(-1), 0.8)
    assert p80_38 > 0.09


# ---------------------------------------------------------------- texture

def test_liberation_sizes_from_lognormal_grain_distribution():
    from scipy.stats import norm
    med, s = 0.15, 0.9
    size = np.geomspace(0.005, 3.0, 400)
    P = norm.cdf(np.log(size / med) / s)
    D, wts = liberation_sizes(size, P)
    expect = med * np.exp(s * norm.ppf([0.82, 0.66, 0.50, 0.34, 0.18]))
    assert np.allclose(D, expect, rtol=2e-3)
    assert np.allclose(wts, 0.2) and np.all(np.diff(D) < 0)
    with pytest.raises(UserError, match="must not decrease"):
        liberation_sizes([0.1, 0.2, 0.3], [0.1, 0.5, 0.4])


# ---------------------------------------------------------------- fitting delta0, eta

def test_fit_delta0_eta_recovers_thesis_values():
    x = sqrt2_sieves(0.59, 8)
    tex_true = Texture(D_CONC[1:4:2], 1.3, 1.6)
    m = SizeGradeModel(x, LAW, tex_true)
    w0 = feed_state(np.eye(8)[0], feed_grade_distribution("narrow", 0.41))
    times = [1.0, 4.0, 8.0]
    gd = grade_distribution_by_size(m.solve(w0, times))
    obs = [GradeObservation(t, j, gd[i, j]) for i, t in enumerate(times) for j in (0, 2, 4, 6)]
    fit = fit_texture(x, LAW, tex_true.D_lib_mm, None, w0, obs, guess=(0.8, 1.0))
    assert fit.delta0 == pytest.approx(1.3, rel=1e-4)
    assert fit.eta == pytest.approx(1.6, rel=1e-4)
    assert fit.rss < 1e-12


# ---------------------------------------------------------------- specs, errors, CLI

SPEC_SMALL = """
[sizes]
top_mm = 0.59
n = 8
[[breakage.samples]]
name = "a"
grade = 0.0
A_per_min = 0.295
alpha = 0.7014
Phi = 0.3591
gamma = 0.5242
beta = 4.1820
[[breakage.samples]]
name = "b"
grade = 0.73
A_per_min = 0.295
alpha = 0.8844
Phi = 0.5757
gamma = 0.6569
beta = 3.3023
[liberation]
D_lib_um = [433.38, 93.80]
[feed]
grade = {grade}
grade_model = "crushed"
parent_size_mm = 9.5
[time]
t_end_min = 32
dt_min = 2
[target]
liberation = 0.5
t_max_min = 128
"""


def test_spec_conventions_fields(tmp_path):
    p = tmp_path / "s.toml"
    body = SPEC_SMALL.format(grade=0.5)
    p.write_text(body.replace("[[breakage.samples]]\nname = \"a\"",
                              "[breakage]\nreference = 1.0\nclass_size = \"lower\"\n"
                              "[[breakage.samples]]\nname = \"a\"", 1)
                 .replace("D_lib_um = [433.38, 93.80]",
                          "D_lib_um = [433.38, 93.80]\nclass_size = \"geometric\""))
    spec = load_liberate_spec(p)
    assert (spec.law.reference, spec.law.class_size, spec.texture.class_size) == (1.0, "lower", "geometric")
    # the crushed feed is broken to the feed class's size in the liberation convention
    model, w0, fg = build_liberation(spec)
    d = representative_sizes_mm(spec.sieves_mm, "geometric")[0]
    assert np.allclose(fg, feed_grade_distribution("crushed", 0.5, d, 9.5, spec.texture), atol=0)
    p.write_text(body.replace("D_lib_um = [433.38, 93.80]",
                              "D_lib_um = [433.38, 93.80]\nclass_size = \"mid\""))
    with pytest.raises(UserError, match="liberation.class_size = 'mid' is not allowed; allowed: 'upper', "
                                        "'geometric', 'lower'"):
        load_liberate_spec(p)
    p.write_text(body.replace("[[breakage.samples]]\nname = \"a\"",
                              "[breakage]\nreference = \"one\"\n[[breakage.samples]]\nname = \"a\"", 1))
    with pytest.raises(UserError, match="breakage.reference = 'one' is not allowed"):
        load_liberate_spec(p)


def test_spec_errors(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SPEC_SMALL.format(grade=1.3))
    with pytest.raises(UserError, match=r"feed.grade = 1.3 .*\[0, 1\]"):
        load_liberate_spec(p)
    p.write_text(SPEC_SMALL.format(grade=0.5).replace("top_mm = 0.59\nn = 8", "sieves_mm = [0.59, 0.6]"))
    with pytest.raises(UserError, match="strictly decreasing"):
        load_liberate_spec(p)
    p.write_text(SPEC_SMALL.format(grade=0.5).replace('grade_model = "crushed"',
                 'grade_model = "explicit"\ngrade_fractions = [0.5, 0.4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]'))
    spec = load_liberate_spec(p)
    with pytest.raises(UserError, match="grade_fractions sums to 0.9"):
        build_liberation(spec)
    p.write_text(SPEC_SMALL.format(grade=0.5).replace("grade = 0.73", "grade = -0.1"))
    with pytest.raises(UserError, match="grade = -0.1"):
        load_liberate_spec(p)


def test_cli_liberate(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(SPEC_SMALL.format(grade=0.6))
    ap = argparse.ArgumentParser()
    commands.register(ap.add_subparsers())
    args = ap.parse_args(["liberate", str(p), "--out", str(tmp_path / "o"), "--target-liberation", "0.6"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "time to 60% liberation" in out and "P80" in out
    o = tmp_path / "o"
    s = json.loads((o / "summary.json").read_text())
    assert s["conservation"]["mass_max_error"] < 1e-10 and s["conservation"]["mineral_max_error"] < 1e-10
    c = s["conventions"]                                   # the defaults, written to the output
    assert (c["rate_reference"], c["rate_class_size"], c["liberation_class_size"]) == ("top", "upper", "upper")
    assert c["rate_reference_mm"] == pytest.approx(0.59)
    assert c["liberation_sizes_mm"] == pytest.approx(sqrt2_sieves(0.59, 8).tolist())
    assert "x0 = the top class (0.59 mm)" in out
    assert s["target"]["liberation"] == 0.6
    lib = pd.read_csv(o / "liberation.csv")
    assert np.isclose(np.interp(s["target"]["time_min"], lib.time_min, lib.degree_of_liberation), 0.6,
                      atol=0.02)
    sg = pd.read_csv(o / "size_grade.csv")
    assert np.allclose(sg.groupby("time_min")["mass_fraction"].sum(), 1.0, atol=1e-10)
    for f in ("size_distributions.png", "grade_by_size.png", "andrews_mika.png", "liberation.png"):
        assert (o / f).stat().st_size > 1000


def test_spec_with_grain_size_distribution(tmp_path):
    from scipy.stats import norm
    size_um = np.geomspace(10, 600, 30)
    P = norm.cdf(np.log(size_um / 120.0) / 0.8)
    P = P / P[-1]
    body = SPEC_SMALL.format(grade=0.5).replace(
        "D_lib_um = [433.38, 93.80]",
        f"grain_size_um = {size_um.tolist()}\ngrain_passing = {P.tolist()}")
    p = tmp_path / "g.toml"
    p.write_text(body)
    spec = load_liberate_spec(p)
    D, _ = liberation_sizes(size_um / 1000, P)
    assert np.allclose(spec.texture.D_lib_mm, D) and len(D) == 5
    assert np.allclose(spec.texture.w, 0.2)


def test_cli_liberate_fits_delta0_eta_from_grade_csv(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SPEC_SMALL.format(grade=0.5))
    spec = load_liberate_spec(p)                       # delta0 = 1.3, eta = 1.6 by default
    model, w0, _ = build_liberation(spec)
    gd = grade_distribution_by_size(model.solve(w0, [2.0, 8.0]))
    rows = [[t, j + 1, *gd[i, j]] for i, t in enumerate([2.0, 8.0]) for j in (0, 2, 4)]
    hdr = "time_min,size_class," + ",".join(f"g{k}" for k in range(12))
    np.savetxt(tmp_path / "grades.csv", rows, delimiter=",", header=hdr, comments="", fmt="%.17g")
    p.write_text(SPEC_SMALL.format(grade=0.5).replace("D_lib_um = [433.38, 93.80]",
                 "D_lib_um = [433.38, 93.80]\ndelta0 = 0.9\neta = 1.1") + '\n[fit]\ngrade_csv = "grades.csv"\n')
    r = solve_liberation(p)
    assert r.summary["fit"]["delta0"] == pytest.approx(1.3, rel=1e-3)
    assert r.summary["fit"]["eta"] == pytest.approx(1.6, rel=1e-3)
