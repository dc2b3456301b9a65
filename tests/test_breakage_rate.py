"""Rate of breakage S from energy histories (§3.4.3-3.4.4), replay (§3.3), studies, CLI."""
import argparse
import hashlib
import json

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq

from pygrind.breakage import cyclic, studies
from pygrind.breakage.headline import S_dem
from pygrind.breakage.histories import Histories, histories_from_energy, load_histories
from pygrind.breakage.params import BreakageParameterError, Material
from pygrind.breakage.replay import replay, weakening_measure
from pygrind.breakage.synthetic import SyntheticSpec, synthetic_data, write_synthetic
from pygrind.breakage.weakening import damage
from pygrind.cli import rate as commands
from pygrind.energy.store import KIND_WALL, EnergyData, load_energy, write_energy
from pygrind.errors import UserError


def hist(**kw) -> Histories:
    p, e, a = synthetic_data(SyntheticSpec(**kw))
    return histories_from_energy(EnergyData(pd.DataFrame(p), pd.DataFrame(e), a, "synthetic"))


def tiny(E, tau, T=1.0, d_mm=6.675, mass=1e-3):
    """One rock with the given events (J/kg, s since the window start)."""
    E = np.asarray(E, float)
    return Histories(np.array([1]), np.array([d_mm]), np.array([mass]), np.array([0]), 6.675, T,
                     np.zeros(len(E), int), np.asarray(tau, float), E)


# ---------------------------------------------------------------- data handling
def test_loader_filters_and_errors(tmp_path):
    write_synthetic(tmp_path / "run", rocks_per_size=4, rate_per_s=10, seed=3)
    data = load_energy(tmp_path / "run")
    h = load_histories(tmp_path / "run")
    rec = data.recorded()
    assert h.n_events == len(rec) < len(data.events)      # unstabilised events are dropped
    assert h.n_rocks == (data.particles.kind == 0).sum()    # balls are not rocks
    assert h.T_rec_s == pytest.approx(5.0) and h.top_size_mm == pytest.approx(6.675)
    assert np.all(np.diff(h.ev_rock) >= 0) and np.all((h.ev_tau_s >= 0) & (h.ev_tau_s < 5.0))
    with pytest.raises(UserError, match="does not exist"):
        load_histories(tmp_path / "empty")


def test_rock_without_events_survives():
    h = hist(rocks_per_size=3, rate_per_s=5, seed=4)
    # remove all events of rock 0
    keep = h.ev_rock != 0
    h2 = Histories(h.particle_id, h.diameter_mm, h.mass_kg, h.size_class, h.top_size_mm, h.T_rec_s,
                   h.ev_rock[keep], h.ev_tau_s[keep], h.ev_E[keep])
    lam = cyclic.loads_per_s(h2, Material(xE0_Jmm_per_kg=0.0, e_min_J_per_kg=0.0))
    assert lam[0] == 0 and np.all(lam[1:] > 0)
    t = np.array([0.0, 1e4])
    es = cyclic.survival_no_weakening(h2, Material(xE0_Jmm_per_kg=0.0, e_min_J_per_kg=0.0), t)
    assert es[-1] == pytest.approx(h.mass_kg[0] / h.mass_kg.sum(), rel=1e-9)
    # a class where a third of the mass never breaks: the time grid stops near the plateau
    keep = h.ev_rock >= 5
    h3 = Histories(h.particle_id, h.diameter_mm, h.mass_kg, h.size_class, h.top_size_mm, h.T_rec_s,
                   h.ev_rock[keep], h.ev_tau_s[keep], h.ev_E[keep])
    m = Material(xE0_Jmm_per_kg=0.0, e_min_J_per_kg=0.0)
    tg = cyclic.time_grid_s(h3, m)
    p = h.mass_kg[:5].sum() / h.mass_kg.sum()
    es = cyclic.survival_no_weakening(h3, m, tg)
    assert es[-1] == pytest.approx(p + 0.05 * (1 - p), rel=1e-6) and np.isfinite(tg[-1])


# ---------------------------------------------------------------- S without weakening
def test_S_analytic_single_rock_and_forms():
    # one rock, energies 1, 2, 0.2 J/kg in 1 s, E0 = 0.5, Eb = 4: sum (E-E0)^+ = 0.5 + 1.5 = 2
    h = tiny([1.0, 2.0, 0.2], [0.1, 0.5, 0.9], T=1.0, d_mm=4.0)
    m = Material(xE0_Jmm_per_kg=2.0, Eb_J_per_kg=4.0, e_min_J_per_kg=0.0)
    lam = 2.0 / 4.0 / 1.0                                    # 1/s
    assert cyclic.loads_per_s(h, m)[0] == pytest.approx(lam)
    assert cyclic.S_eq320(h, m) == pytest.approx(lam * 60)     # single rock: Eq. 3.20 = 3.21 exactly
    assert cyclic.S_eq321(h, m) == pytest.approx(lam * 60)
    assert cyclic.S_eq323(h, m, x_mm=4.0) == pytest.approx(lam * 60)
    # e_min cuts the 0.2 J/kg event only when it would count
    assert cyclic.loads_per_s(h, m.replace(xE0_Jmm_per_kg=0.0))[0] == pytest.approx(3.2 / 4.0)
    assert cyclic.loads_per_s(h, m.replace(xE0_Jmm_per_kg=0.0, e_min_J_per_kg=0.5))[0] == pytest.approx(3.0 / 4.0)


def test_eq320_many_matches_single_and_jensen():
    h = hist(rocks_per_size=10, rate_per_s=50, median_J_per_kg=0.3, sigma_ln=1.0, seed=5)
    mats = [Material(strength="size", Einf_J_per_kg=e, x0f_mm=50.0, chi=c, xE0_Jmm_per_kg=x)
            for e in (1.0, 10.0) for c in (0.3, 1.0) for x in (0.0, 2.0)]
    many = cyclic.S_eq320_many(h, mats)
    for m, s in zip(mats, many):
        assert s == pytest.approx(cyclic.S_eq320(h, m), rel=1e-12)
        assert s <= cyclic.S_eq321(h, m) * (1 + 1e-12)        # Jensen: Eq. 3.20 <= Eq. 3.21
    # size_basis 'class': all rocks use the class size, so Eq. 3.23 = Eq. 3.21
    m = Material()
    assert cyclic.S_eq323(h, m) == pytest.approx(cyclic.S_eq321(h, m, size_basis="class"), rel=1e-12)


def test_eq320_equals_first_order_slope_within_1pct():
    """Acceptance: S from Eq. (3.20) vs the slope of the first-order plot, weakening off, S ~ 2/min."""
    h = hist(rocks_per_size=40, rate_per_s=100, median_J_per_kg=1.0, sigma_ln=0.5, seed=6)
    base = Material(xE0_Jmm_per_kg=2.0)
    Eb = brentq(lambda eb: cyclic.S_eq320(h, base.replace(Eb_J_per_kg=eb)) - 2.05, 1.0, 1e5)
    m = base.replace(Eb_J_per_kg=Eb)
    t = cyclic.time_grid_s(h, m, n=241)
    S_slope = cyclic.first_order_fit(t, cyclic.survival_no_weakening(h, m, t))
    assert S_slope == pytest.approx(2.05, rel=0.01)


def test_dlnS_dlnEinf_is_minus_one():
    """Acceptance (§3.4.4, Fig. 3.19): xE0 = 0, narrow energy distribution -> slope -1 within 0.03."""
    h = hist(rocks_per_size=20, rate_per_s=200, median_J_per_kg=1.0, sigma_ln=0.3, seed=7)
    g = studies.rate_grid([h], np.logspace(2, 4, 7), [50.0, 10.0], [0.6, 1.0], [0.0],
                          base=Material(e_min_J_per_kg=0.0))
    assert g.S_eq320.min() < 1.0 < 10.0 < g.S_eq320.max()     # spans the thesis's range of S
    sl = studies.einf_slopes(g)
    assert len(sl) == 4
    assert np.all(np.abs(sl.slope + 1.0) < 0.03)
    # with a threshold and a wide distribution the slope is flatter (Fig. 3.16): |slope| < 1
    hw = hist(rocks_per_size=20, rate_per_s=200, median_J_per_kg=0.3, sigma_ln=1.5, seed=7)
    gw = studies.rate_grid([hw], np.logspace(0, 1.5, 5), [50.0], [0.6], [6.0])
    assert studies.einf_slopes(gw).slope.iloc[0] > -0.97


def test_alpha_equals_chi(tmp_path):
    """Acceptance (§3.4.4, Fig. 3.21): xE0 = 0, x << x0f, size-independent energies -> alpha = chi."""
    feeds = [hist(top_size_mm=x, rocks_per_size=20, rate_per_s=200, median_J_per_kg=1.0, sigma_ln=0.3,
                  seed=10 + i) for i, x in enumerate([3.34, 4.72, 6.675, 9.44])]
    chis = [0.3, 0.6, 0.9, 1.2]
    g = studies.rate_grid(feeds, [1e3, 1e4], [1e6], chis, [0.0], base=Material(e_min_J_per_kg=0.0))
    av = studies.alpha_vs_chi(g)
    assert len(av) == 8
    files = studies.plot_study(g, tmp_path)
    assert [f.rsplit("/", 1)[-1] for f in files] == ["S_vs_Einf.png", "alpha_vs_chi.png"]
    assert all((tmp_path / f.rsplit("/", 1)[-1]).stat().st_size > 1000 for f in files)
    assert np.all(np.abs(av.alpha - av.chi) < 0.03)
    # E_inf does not change alpha (Fig. 3.18), only A (inversely)
    for c in chis:
        a = av[av.chi == c].sort_values("Einf")
        assert abs(a.alpha.iloc[0] - a.alpha.iloc[1]) < 0.01
        assert a.A.iloc[0] / a.A.iloc[1] == pytest.approx(10.0, rel=0.05)
    # x0f = 50 mm (Fig. 3.18): the '1 +' of Eq. (3.8) lowers alpha below chi (Eq. 3.24, not 3.25),
    # but alpha still rises linearly with chi at slope 1
    g50 = studies.rate_grid(feeds, [1e3], [50.0], chis, [0.0], base=Material(e_min_J_per_kg=0.0))
    av50 = studies.alpha_vs_chi(g50)
    assert np.all(av50.alpha < av50.chi - 0.05)
    assert np.polyfit(av50.chi, av50.alpha, 1)[0] == pytest.approx(1.0, abs=0.05)


def test_fit_helpers_exact():
    x = np.array([3.34, 4.72, 6.675, 9.44])
    A, al = studies.fit_size_power(x, 0.7 * x ** 0.85)
    assert A == pytest.approx(0.7) and al == pytest.approx(0.85)
    assert studies.loglog_slope([1, 2, 4], [8, 4, 2]) == pytest.approx(-1.0)
    t = np.linspace(0, 120, 50)
    assert cyclic.first_order_fit(t, np.exp(-2.0 * t / 60)) == pytest.approx(2.0)


# ---------------------------------------------------------------- weakening, cyclic histories
def test_cyclic_step_survival_matches_smooth_at_whole_windows():
    h = hist(rocks_per_size=4, rate_per_s=30, median_J_per_kg=0.5, sigma_ln=1.0, seed=8)
    m = Material()
    t = h.T_rec_s * np.arange(0, 6)                         # whole windows: cumulative = c * sum
    smooth = cyclic.survival_no_weakening(h, m, t)
    assert np.allclose(cyclic.survival_collision(h, m, t), smooth, rtol=1e-10)
    tt = np.linspace(0, 30, 37)
    # without damage the per-collision and Eqs. 3.14-3.17 procedures are the same step function
    assert np.allclose(cyclic.survival_collision(h, m, tt), cyclic.survival_cumulative(h, m, tt), rtol=1e-10)


def test_weakening_single_rock_by_hand():
    # two effective collisions: the second one sees E0, Eb reduced by the first one's damage
    h = tiny([3.0, 3.0], [0.2, 0.6], T=1.0, d_mm=2.0)        # E0 = 1 J/kg with xE0 = 2
    m = Material(xE0_Jmm_per_kg=2.0, Eb_J_per_kg=4.0, gamma_D=2.0, e_min_J_per_kg=0.0)
    D1 = damage(2.0 / (4.0 * np.log(100.0)), 2.0)
    Eb2, E02 = 4.0 * (1 - D1), 1.0 * (1 - D1)
    logS = -2.0 / 4.0 - (3.0 - E02) / Eb2
    got = cyclic.survival_collision(h, m, [0.1, 0.4, 0.9])
    assert got == pytest.approx([1.0, np.exp(-0.5), np.exp(logS)], rel=1e-12)


def test_weakening_speeds_breakage_and_large_gamma_vanishes():
    h = hist(rocks_per_size=6, rate_per_s=40, median_J_per_kg=0.3, sigma_ln=1.0, seed=9)
    m = Material(Eb_J_per_kg=20.0)
    t = cyclic.time_grid_s(h, m, n=61)
    es = cyclic.survival_no_weakening(h, m, t)
    ec = cyclic.survival_collision(h, m, t)
    for g in (2.0, 0.5):
        w = cyclic.survival_collision(h, m.replace(gamma_D=g), t)
        assert np.all(w <= ec + 1e-12) and w[-1] < ec[-1]
        wc = cyclic.survival_cumulative(h, m.replace(gamma_D=g), t)
        assert np.all(wc <= cyclic.survival_cumulative(h, m, t) + 1e-12) and wc[-1] < es[-1]
    # smaller gamma_D weakens more (Fig. 3.11)
    assert cyclic.survival_collision(h, m.replace(gamma_D=0.5), t)[-1] < \
        cyclic.survival_collision(h, m.replace(gamma_D=2.0), t)[-1]
    # gamma_D -> infinity: no damage below the fracture energy
    assert np.allclose(cyclic.survival_collision(h, m.replace(gamma_D=1e3), t), ec, atol=1e-3)


def test_weakening_measure_analytic():
    t = np.linspace(0, 300, 30001)
    S1, S2 = 2.0, 2.7
    a1, a2, ratio = weakening_measure(t, np.exp(-S2 * t / 60), np.exp(-S1 * t / 60))
    exact = lambda S: (0.9 - 0.1 * np.log(10)) / S            # noqa: E731  area to w = 0.1, in min
    assert a1 == pytest.approx(exact(S2), rel=1e-4) and a2 == pytest.approx(exact(S1), rel=1e-4)
    assert ratio == pytest.approx(S1 / S2, rel=1e-4)
    with pytest.raises(ValueError, match="does not reach"):
        weakening_measure(t[:10], np.exp(-S2 * t[:10] / 60), np.exp(-S1 * t[:10] / 60))


# ---------------------------------------------------------------- replay
def test_replay_reproducible_and_converges():
    m = Material(Eb_J_per_kg=8.0, gamma_D=2.0)
    errs = []
    for n in (10, 160):
        h = hist(rocks_per_size=n, rate_per_s=10, median_J_per_kg=0.3, sigma_ln=1.0, seed=11).of_class(0)
        t = cyclic.time_grid_s(h, m.replace(gamma_D=None), n=41)
        r1 = replay(h, m, t, seed=5)
        r2 = replay(h, m, t, seed=5)
        assert np.array_equal(r1.break_time_s, r2.break_time_s) and np.array_equal(r1.w_simulated, r2.w_simulated)
        assert not np.array_equal(replay(h, m, t, seed=6).break_time_s, r1.break_time_s)
        assert np.allclose(r1.w_expected, cyclic.survival_collision(h, m, t))
        w = h.mass_kg / h.mass_kg.sum()
        n_eff = 1.0 / np.sum(w ** 2)
        err = np.max(np.abs(r1.w_simulated - r1.w_expected))
        assert err < 3.0 / np.sqrt(n_eff)                    # binomial 6-sigma bound (sd <= 0.5/sqrt(n))
        errs.append(np.mean([np.max(np.abs(replay(h, m, t, seed=s).w_simulated - r1.w_expected))
                             for s in range(4)]))
        # broken rocks have t10 in (0, M], unbroken none
        b = np.isfinite(r1.break_time_s)
        assert np.all((r1.break_t10[b] > 0) & (r1.break_t10[b] <= m.M)) and np.all(np.isnan(r1.break_t10[~b]))
        assert r1.progeny is not None and sum(r1.progeny["fractions"]) == pytest.approx(1.0)
    assert errs[1] < errs[0] / 2                               # 16x the rocks: error ~ 4x smaller


# ---------------------------------------------------------------- CLI
def _parser():
    p = argparse.ArgumentParser()
    commands.register(p.add_subparsers())
    return p


def test_cli_rate_and_replay(tmp_path, capsys):
    run = tmp_path / "run"
    write_synthetic(run, rocks_per_size=8, rate_per_s=40, median_J_per_kg=0.1, sigma_ln=1.0, seed=12)
    digest = hashlib.sha256((run / "energy.h5").read_bytes()).hexdigest()
    a = _parser().parse_args(["rate", str(run), "--Eb", "8.1", "--xE0", "2", "--gammaD", "2", "--json"])
    assert a.func(a) == 0
    out = json.loads(capsys.readouterr().out)
    res = json.loads((run / "analysis" / "rate.json").read_text())
    assert out["classes"] == res["classes"]
    c0 = res["classes"][0]
    h = load_histories(run)
    assert c0["S_eq320"] == pytest.approx(cyclic.S_eq320(h, Material()), rel=1e-12)
    assert c0["S_slope_weak"] > c0["S_slope"] > 0
    # the headline: S on the real record with its interval and drift, with and without weakening
    hd = res["headline"][0]
    assert hd["size_class"] == 0 and out["headline"] == res["headline"]
    nw, wk = hd["no_weakening"], hd["weakening"]
    blocks = h.of_class(0).window(0.0, nw["n_blocks"] * nw["block_s"])
    assert nw["S_per_min"] == pytest.approx(S_dem(blocks, Material(), n=nw["n_blocks"] * 16 + 1), rel=1e-12)
    assert nw["ci95_per_min"][0] < nw["S_per_min"] < nw["ci95_per_min"][1]
    assert wk["S_per_min"] > nw["S_per_min"] and wk["weakening"] and not nw["weakening"]
    assert isinstance(nw["converged"], bool) and nw["drift"] >= 0
    rv = res["headline_rival_basis"]          # the normal basis counts less energy than the total
    assert rv["energy_basis"] == "normal" and 0 < rv["S_per_min"] <= nw["S_per_min"]
    for f in ("first_order.png", "survival.png"):
        assert (run / "analysis" / f).stat().st_size > 1000
    a = _parser().parse_args(["replay", str(run), "--seed", "3", "--n-times", "41"])
    assert a.func(a) == 0
    rj = json.loads((run / "analysis" / "replay_seed3.json").read_text())
    assert rj["n_broken"] > 0 and 0 < rj["weakening_measure"]["ratio"] < 1
    assert hashlib.sha256((run / "energy.h5").read_bytes()).hexdigest() == digest   # never modified
    # Einf selects Eq. (3.8); impossible parameters and missing data are clear user errors
    a = _parser().parse_args(["rate", str(run), "--Einf", "2", "--chi", "0.6", "--no-weakening"])
    assert commands.material_from_args(a).strength == "size"
    for argv, match in ((["rate", str(run), "--Eb", "0"], "Eb_J_per_kg"),
                        (["rate", str(run), "--M", "1.5"], "M = 1.5"),
                        (["rate", str(run), "--gammaD", "-1"], "gamma_D"),
                        (["rate", str(tmp_path / "nothing")], "does not exist"),
                        (["rate", str(tmp_path)], "energy.h5 does not exist")):
        a = _parser().parse_args(argv)
        with pytest.raises(UserError, match=match):
            a.func(a)
    with pytest.raises(BreakageParameterError):
        commands.material_from_args(_parser().parse_args(["rate", str(run), "--Eb", "-3"]))


def test_energy_basis_normal_uses_the_normal_damping_share(tmp_path):
    """--energy-basis normal: each event's J/kg scaled by e_normal / (e_normal + e_tangential)."""
    n = 6
    parts = {"id": np.arange(1, 4), "type": [2, 2, 2], "kind": [0, 0, 0], "size_class": [0, 0, 0],
             "diameter_m": [6e-3] * 3, "mass_kg": [4e-4] * 3}
    en = np.array([1.0, 2.0, 0.5, 0.0, 3.0, 1.0]) * 1e-4
    et = np.array([1.0, 0.0, 1.5, 0.0, 1.0, 3.0]) * 1e-4
    share = np.full(n, 0.5)
    ev = {"particle_id": np.array([1, 1, 2, 2, 3, 3]), "partner_id": np.full(n, -1), "partner_kind": np.full(n, 2),
          "t_start_s": np.linspace(1.1, 1.9, n), "t_end_s": np.linspace(1.1, 1.9, n) + 1e-3,
          "e_normal_J": en, "e_tangential_J": et, "share": share, "energy_J": share * (en + et),
          "energy_J_per_kg": share * (en + et) / 4e-4, "v_impact_m_s": np.ones(n), "delta_max_m": np.ones(n) * 1e-5,
          "stabilized": np.ones(n, bool)}
    write_energy(tmp_path / "energy.h5", parts, ev, {"t_record_start_s": 1.0, "t_record_end_s": 2.0,
                                                      "config_toml": ""})
    tot, nor = load_histories(tmp_path, "total"), load_histories(tmp_path, "normal")
    expect = share * en / 4e-4
    kept = (en + et) > 0
    assert np.allclose(np.sort(nor.ev_E), np.sort(expect[kept]))
    assert np.allclose(np.sort(tot.ev_E), np.sort((share * (en + et) / 4e-4)[kept]))
    with pytest.raises(Exception, match="allowed: 'total', 'normal'"):
        load_histories(tmp_path, "kinetic")


def _death_curve(rates_per_min, n, seed, t_switch_min=np.inf):
    """Break times of n particles: rate r0 until t_switch, then r1 (one rate: first order)."""
    rng = np.random.default_rng(seed)
    r0, r1 = rates_per_min
    t = rng.exponential(1 / r0, n)
    late = t > t_switch_min
    t[late] = t_switch_min + rng.exponential(1 / r1, late.sum())
    t = np.sort(t) * 60.0
    w = 1.0 - np.arange(1, n + 1) / n
    return np.concatenate([[0.0], t]), np.concatenate([[1.0], w])


def test_first_order_scatter_calls_a_first_order_curve_straight_and_a_bent_one_not():
    # exactly first-order grinds (N particles, one rate) are called straight about 95 % of the time
    p = []
    for seed in range(20):
        t, w = _death_curve((5.0, 5.0), 200, seed)
        S = cyclic.first_order_fit(t, w)
        tc = t[np.searchsorted(-w, -np.array([0.7, 0.49, 0.34, 0.24, 0.17, 0.12]))]
        p.append(cyclic.first_order_scatter(t, w, tc, 200, S, n_sim=1000, seed=seed)["p_value"])
    assert sum(pv < 0.05 for pv in p) <= 4          # binomial(20, 0.05): P(> 4) < 0.3 %
    # the rate doubling halfway (w ~ 0.5) is seen with 2000 particles
    t, w = _death_curve((5.0, 10.0), 2000, 1, t_switch_min=np.log(2) / 5.0)
    S = cyclic.first_order_fit(t, w)
    tc = t[np.searchsorted(-w, -np.array([0.7, 0.49, 0.34, 0.24, 0.17, 0.12]))]
    sc = cyclic.first_order_scatter(t, w, tc, 2000, S, n_sim=1000)
    assert sc["p_value"] < 0.01 and sc["max_abs_z"] > sc["max_abs_z_95"]


def test_wall_share_and_energy_basis_reallocate_at_analysis_time(tmp_path):
    """--wall-share scales the rock-wall events (0 drops them); the normal basis keeps the normal part."""
    run = tmp_path / "run"
    write_synthetic(run, rocks_per_size=6, rate_per_s=30, median_J_per_kg=1.0, sigma_ln=0.5, seed=3)
    data = load_energy(run)
    full = histories_from_energy(data)
    half = histories_from_energy(data, wall_share=0.5)
    none = histories_from_energy(data, wall_share=0.0)
    rec = data.recorded()
    rec = rec[(rec["t_start_s"] >= data.attrs["t_record_start_s"]) & (rec["t_start_s"] < data.attrs["t_record_end_s"])]
    wall_e = rec.loc[rec["partner_kind"] == KIND_WALL, "energy_J_per_kg"].sum()
    assert full.ev_E.sum() - half.ev_E.sum() == pytest.approx(0.5 * wall_e, rel=1e-9)
    assert none.n_events == full.n_events - int((rec["partner_kind"] == KIND_WALL).sum())
    normal = histories_from_energy(data, "normal")
    assert normal.ev_E.sum() == pytest.approx(0.8 * full.ev_E.sum(), rel=1e-9)     # e_normal is 80 % here
    with pytest.raises(UserError, match="wall share"):
        histories_from_energy(data, wall_share=1.5)
