"""Grinding in the DEM: population, regeneration, per-collision rule, cycles, resume, CLI.

Fast: the cycle tests drive the cycle manager with pygrind.grind.synthetic (an engine stand-in with
known collision statistics); the real LIGGGHTS run is in test_grind_liggghts.py."""
import argparse
import json
import math

import numpy as np
import pytest

from pygrind.breakage.params import BreakageParameterError, Material
from pygrind.breakage.progeny import progeny_mass_fractions
from pygrind.cli import grind as commands
from pygrind.config import MillConfig
from pygrind.grind.cycle import GrindSettings, load_state, run_grind
from pygrind.grind.decide import SegmentEvents, decide_segment, walk_segment
from pygrind.grind.population import MASS_TOL, class_of, feed_population, progeny_split, regenerate, representative_mm
from pygrind.grind.synthetic import SyntheticEngine
from pygrind.quantities import mill_quantities, sphere_mass

MAT = Material(xE0_Jmm_per_kg=1.0, Eb_J_per_kg=2.0, gamma_D=None)


def small_cfg(**rock):
    return MillConfig().replace(rock={"top_size_mm": 9.44, "filling_U": 0.15, **rock},
                                sim={"record_time_s": 1.0})


# ------------------------------------------------------------------ classes and population
def test_classes_and_feed():
    s = np.array([9.44, 9.44 / 2 ** 0.5, 4.72, 3.34, 2.36, 1.72])
    assert class_of([9.44, 9.44 * 2 ** -0.4, 6.676, 6.674, 1.73, 1.72, 1.0, 10.0], s).tolist() == \
        [0, 0, 0, 1, 4, 5, 5, -1]
    rep = representative_mm(s)
    assert np.all((rep < s[:-1]) & (rep > s[1:]))
    assert class_of(rep, s).tolist() == [0, 1, 2, 3, 4]
    cfg = small_cfg()
    pop = feed_population(cfg, MAT)
    d = mill_quantities(cfg)
    assert pop.n_rocks == d.n_rocks and np.all(pop.size_class == 0)
    assert pop.charge_kg == pytest.approx(d.rock_mass_total, rel=1e-12)
    assert pop.mass_error() == 0.0
    # an explicit population equal to the feed split reproduces mill_quantities(cfg) exactly
    dp = mill_quantities(cfg, population=pop.deck_population())
    assert np.array_equal(dp.rock_sizes, d.rock_sizes) and np.array_equal(dp.rock_counts, d.rock_counts)
    assert np.array_equal(dp.contacts.kn, d.contacts.kn) and dp.dt == d.dt
    with pytest.raises(ValueError, match=r"population\[1\].count = 0"):
        mill_quantities(cfg, population=[(0.0254, 10, True), (0.005, 0, False)])
    with pytest.raises(BreakageParameterError, match="top_size_mm"):
        feed_population(small_cfg(top_size_mm=2.0), MAT)


def test_regeneration_conserves_mass_and_places_progeny_below_parent():
    cfg = small_cfg()
    pop = feed_population(cfg, MAT)
    rng = np.random.default_rng(5)
    m_rep = sphere_mass(representative_mm(pop.sieves_mm) * 1e-3, pop.rho_rock)
    for _ in range(6):
        broken = rng.random(pop.n_rocks) < 0.3
        t10 = rng.uniform(0.02, 0.5, pop.n_rocks)
        cls_before = pop.size_class
        top_before = pop.top_mass_kg()
        new, rg = regenerate(pop, broken, t10, MAT)
        assert abs(new.mass_error()) <= MASS_TOL and abs(rg.mass_error) < 1e-13
        # pending remainders are below one particle of their class and never negative
        assert np.all(new.pending_kg >= -1e-18) and np.all(new.pending_kg < m_rep)
        # progeny never land in the top class: its mass only falls by the broken top rocks
        assert new.top_mass_kg() == pytest.approx(top_before - pop.mass_kg[broken & (cls_before == 0)].sum(),
                                                  rel=1e-12)
        assert np.all(new.size_class >= 0) and np.all(new.size_class < new.n_classes)
        # unbroken rocks are carried over unchanged
        assert np.array_equal(new.diameter_m[:int((~broken).sum())], pop.diameter_m[~broken])
        # fines kept (the default, §3.3.2): the DEM holds the whole charge, bar < 1 particle per class
        assert new.fines_kg == 0.0
        assert abs(float(new.mass_kg.sum()) + float(new.pending_kg.sum()) - new.charge_kg) <= 1e-9 * new.charge_kg
        pop = new
    # with fines removed, mass leaves the DEM into the fines ledger, still balanced
    gone, rg = regenerate(pop, np.ones(pop.n_rocks, bool), np.full(pop.n_rocks, 0.4), MAT, fines="remove")
    assert gone.fines_kg > 0 and abs(gone.mass_error()) <= MASS_TOL


def test_progeny_split_matches_progeny_fractions_and_finest_class_policies():
    pop = feed_population(small_cfg(), MAT)
    last = pop.n_classes - 1
    t10, cls, x, m = np.array([0.2, 0.3]), np.array([0, last]), np.array([9.0, 2.0]), np.array([1.0, 0.5])
    out, lost = progeny_split(t10, cls, x, m, pop)                        # keep: the finest class is a sink
    pf = progeny_mass_fractions(0.2, 0, pop.top_mm, parent_mm=9.0)
    assert np.allclose(out[1:-1], pf.fractions[:-1]) and out[0] == 0.0 and lost == 0.0
    assert out[-1] == pytest.approx(pf.fractions[-1] + 0.5, rel=1e-12)
    assert out.sum() == pytest.approx(1.5, rel=1e-14)
    out, lost = progeny_split(t10, cls, x, m, pop, fines="remove")
    pf = progeny_mass_fractions(0.2, 0, pop.top_mm, parent_mm=9.0, lump_fines=False)
    assert np.allclose(out[1:], pf.fractions) and out[0] == 0.0
    assert lost == pytest.approx(pf.fines + 0.5, rel=1e-12)
    assert out.sum() + lost == pytest.approx(1.5, rel=1e-14)
    bi, _ = progeny_split(t10[:1], cls[:1], x[:1], m[:1], pop, method="BI")
    assert bi[1] < out[1]                       # BI sends less to the class below the parent than BII
    with pytest.raises(BreakageParameterError, match="fines"):
        progeny_split(t10, cls, x, m, pop, fines="drop")


def test_mass_in_the_mill_conserved_over_many_regenerations():
    """Default policy: across 12 regenerations with heavy breakage of every class, the DEM rock mass
    plus the sub-particle remainders equals the feed's to 1e-9, and U stays the feed's."""
    cfg = small_cfg()
    pop = feed_population(cfg, MAT)
    rng = np.random.default_rng(11)
    for _ in range(12):
        broken = rng.random(pop.n_rocks) < 0.5
        pop, rg = regenerate(pop, broken, rng.uniform(0.05, 0.9, pop.n_rocks), MAT)
        held = float(pop.mass_kg.sum()) + float(pop.pending_kg.sum())
        assert abs(held - pop.charge_kg) <= 1e-9 * pop.charge_kg and pop.fines_kg == 0.0
    m_rep = sphere_mass(representative_mm(pop.sieves_mm) * 1e-3, pop.rho_rock)
    assert float(pop.mass_kg.sum()) >= pop.charge_kg - m_rep.sum()       # < one particle per class pending
    assert pop.class_counts()[-1] > 0


# ------------------------------------------------------------------ per-collision rule
def _events(n_rocks, per_rock, E, T=1.0, seed=0):
    rng = np.random.default_rng(seed)
    rock = np.repeat(np.arange(n_rocks), per_rock)
    tau = rng.random(len(rock)) * T
    o = np.argsort(tau)
    e = np.full(len(rock), E) if np.isscalar(E) else np.asarray(E)
    return SegmentEvents(rock[o], tau[o], e[o], T)


def test_walk_breaks_with_eq35_probability():
    n = 20000
    E0, Eb = 0.1, 2.0
    ev = _events(n, 3, 1.1)
    u = np.random.default_rng(1).random(ev.n)
    w = walk_segment(np.ones(n, bool), np.full(n, E0), np.full(n, Eb), ev, u, MAT)
    p_surv = math.exp(-3 * (1.1 - E0) / Eb)            # three collisions, Eq. (3.5) each
    frac = np.isfinite(w.t_break_s).mean()
    assert abs(frac - (1 - p_surv)) < 4 * math.sqrt(p_surv * (1 - p_surv) / n)
    brk = np.isfinite(w.t_break_s)
    assert np.allclose(w.t10[brk], MAT.M * (1 - math.exp(-(1.1 - E0) / Eb)))   # Eq. (3.13)
    # below the threshold nothing breaks
    w0 = walk_segment(np.ones(n, bool), np.full(n, 2.0), np.full(n, Eb), ev, u, MAT)
    assert not np.isfinite(w0.t_break_s).any()


def test_weakening_matches_scalar_reference_and_only_accelerates_breakage():
    n = 300
    rng = np.random.default_rng(3)
    E = rng.lognormal(np.log(0.6), 1.0, n * 8)
    ev = _events(n, 8, E, seed=4)
    u = np.random.default_rng(2).random(ev.n)
    wm = MAT.replace(gamma_D=2.0)
    E0 = np.full(n, 0.1)
    Eb = np.full(n, 2.0)
    w = walk_segment(np.ones(n, bool), E0, Eb, ev, u, wm)
    w_no = walk_segment(np.ones(n, bool), E0, Eb, ev, u, MAT)
    # same random numbers: weakening lowers E_0 and E_b, so a rock breaks no later than without
    assert np.all(w.t_break_s <= w_no.t_break_s)
    assert np.isfinite(w.t_break_s).sum() > np.isfinite(w_no.t_break_s).sum()
    # scalar reference: one rock at a time, plain loop over its events in time order
    from pygrind.breakage.weakening import damage_from_energy
    for r in range(0, n, 37):
        e0, eb, tb = 0.1, 2.0, np.inf
        for k in np.flatnonzero(ev.rock == r):
            eff = ev.E[k] - e0
            if ev.E[k] < wm.e_min_J_per_kg or eff <= 0:
                continue
            if u[k] < 1 - math.exp(-eff / eb):
                tb = ev.tau_s[k]
                break
            D = float(damage_from_energy(eff, eb, 2.0, wm.p_fracture))
            eb, e0 = eb * (1 - D), e0 * (1 - D)
        assert w.t_break_s[r] == tb
        if not np.isfinite(tb):
            assert w.Eb[r] == pytest.approx(eb, rel=1e-12) and w.E0[r] == pytest.approx(e0, rel=1e-12)


def test_decide_stops_at_target_and_discards_later_collisions():
    n = 2000
    ev = _events(n, 10, 0.5, T=2.0, seed=9)
    u = np.random.default_rng(8).random(ev.n)
    mass = np.ones(n)
    top = np.ones(n, bool)
    wm = MAT.replace(gamma_D=2.0)
    out = decide_segment(np.ones(n, bool), np.full(n, 0.1), np.full(n, 2.0), mass, top, ev, u, wm, 0.7 * n)
    assert out.reached
    nb = np.isfinite(out.walk.t_break_s).sum()
    assert nb == math.ceil(0.3 * n)                      # the break that reaches 70 % ends the cycle
    assert np.nanmax(np.where(np.isfinite(out.walk.t_break_s), out.walk.t_break_s, np.nan)) == out.t_end_s
    # survivors carry the weakening of their collisions up to t_end only
    cut = walk_segment(np.ones(n, bool), np.full(n, 0.1), np.full(n, 2.0),
                       SegmentEvents(ev.rock[ev.tau_s <= out.t_end_s], ev.tau_s[ev.tau_s <= out.t_end_s],
                                     ev.E[ev.tau_s <= out.t_end_s], ev.T_s), u[ev.tau_s <= out.t_end_s], wm)
    assert np.array_equal(cut.Eb, out.walk.Eb) and np.array_equal(cut.t_break_s, out.walk.t_break_s)
    full = walk_segment(np.ones(n, bool), np.full(n, 0.1), np.full(n, 2.0), ev, u, wm)
    assert np.isfinite(full.t_break_s).sum() > nb
    # unreachable target: the whole window is used
    out2 = decide_segment(np.ones(n, bool), np.full(n, 0.1), np.full(n, 2.0), mass, top, ev, u, wm, 0.0)
    assert not out2.reached and out2.t_end_s == ev.T_s


# ------------------------------------------------------------------ cycles
def _settings(**kw):
    base = dict(material=MAT, seed=3, until=0.1, cycle_fraction=0.7, x_min_mm=3.34)
    base.update(kw)
    return GrindSettings(**base)


def test_grind_cycles_first_order_slope_and_mass_balance(tmp_path):
    cfg = small_cfg(n_sizes=1)                           # one size: the hazard per collision is known
    eng = SyntheticEngine(rate_per_s=30.0, median_J_per_kg=0.3, sigma_ln=0.8)
    st = run_grind(cfg, tmp_path / "g", _settings(), engine=eng, figures=False)
    assert st.status == "complete"
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert s["w_top"] <= 0.1 and s["cycles_done"] >= 6            # 0.7^6 = 0.118 > 0.1
    assert s["mass_balance"]["max_abs_rel_error"] <= 1e-9
    mb = s["mass_balance"]
    assert mb["dem_rock_kg"] + mb["pending_kg"] + mb["fines_kg"] == pytest.approx(mb["charge_kg"], rel=1e-12)
    m_rock = float(sphere_mass(9.44e-3, 3500.0))
    for c in s["cycles"]:            # each cycle ends at the break that takes the top mass to its target
        assert c["top_end_kg"] <= c["target_kg"] * (1 + 1e-12)
        assert c["top_end_kg"] + m_rock > c["target_kg"]
    fo = s["first_order"]
    S_exact = eng.S_per_s(1.0 / 9.44, 2.0) * 60           # marked Poisson process: rate * E[P_B]
    n = fo["n_eff_top"]
    tol = 4 * math.sqrt(1 / (0.9 * n)) + 0.02
    assert fo["S_grind_per_min"] == pytest.approx(S_exact, rel=tol)
    assert fo["max_abs_z_cycle_ends"] < 4
    assert fo["straightness"]["p_value"] >= 0.01 and fo["straightness"]["straight"] == (fo["straightness"]["p_value"] >= 0.05)
    # S from the first cycle's basic energy data (expected survival over cycle 1's own window)
    b = s["basic_energy_data"]
    assert b["S_compare_per_min"] == b["S_dem_per_min"]
    lo, hi = b["S_dem_ci95_per_min"]
    assert lo < b["S_dem_per_min"] < hi
    assert b["S_window_per_min"] == pytest.approx(S_exact, rel=tol)
    assert fo["S_ratio_grind_over_basic"] == pytest.approx(1.0, abs=2 * tol)
    # every cycle's own energy data expects the same rate (the synthetic engine is stationary)
    for c in s["cycles"][:-1]:
        assert c["S_expected_seg1_per_min"] == pytest.approx(S_exact, rel=4 / math.sqrt(c["n_rocks_before"] * 0.3) + 0.05)
    assert s["psd_after_cycle"][-1]["fines_fraction"] == 0.0          # fines kept in the mill (default)
    for c in s["cycles"]:                                                # U stays the feed's (bar rounding)
        assert c["U_after"] == pytest.approx(cfg.rock.filling_U, rel=0.02)


def test_grind_resumes_after_kill_with_identical_result(tmp_path):
    cfg = small_cfg()
    ref = run_grind(cfg, tmp_path / "ref", _settings(until=0.3), engine=SyntheticEngine(), figures=False)
    eng = SyntheticEngine(fail_at_call=3)
    with pytest.raises(KeyboardInterrupt):
        run_grind(cfg, tmp_path / "g", _settings(until=0.3), engine=eng, figures=False)
    assert load_state(tmp_path / "g").cycles_done == 2
    st = run_grind(cfg, tmp_path / "g", _settings(until=0.3), engine=SyntheticEngine(), figures=False)
    assert st.status == "complete" and st.cycles_done == ref.cycles_done
    assert st.curve == ref.curve and st.population.to_dict() == ref.population.to_dict()
    assert json.loads((tmp_path / "g" / "state.json").read_text()) == json.loads(json.dumps(st.to_json()))
    assert any(p.name.startswith("seg_1.incomplete") for p in (tmp_path / "g" / "cycle_003").iterdir())
    with pytest.raises(Exception, match="other settings"):
        run_grind(cfg, tmp_path / "g", _settings(until=0.3, seed=4), engine=SyntheticEngine(), figures=False)


def test_cycle_continues_with_more_segments_when_window_is_short(tmp_path):
    cfg = small_cfg().replace(sim={"record_time_s": 0.2})
    st = run_grind(cfg, tmp_path / "g", _settings(until=0.6, min_record_s=0.05), engine=SyntheticEngine(rate_per_s=5.0),
                   figures=True, stop_after_cycles=1)
    c1 = st.cycles[0]
    assert len(c1["segments"]) >= 2 and not c1["segments"][0]["reached"] and c1["reached"]
    assert c1["t_end_s"] > c1["segments"][0]["T_s"]
    assert (tmp_path / "g" / "figures" / "first_order.png").exists()
    assert (tmp_path / "g" / "figures" / "regeneration.png").stat().st_size > 1000


def test_settings_and_cli(tmp_path, capsys):
    with pytest.raises(BreakageParameterError, match=r"cycle_fraction = 1.2 .*allowed \(0, 1\)"):
        GrindSettings(cycle_fraction=1.2)
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    commands.register(sub)
    a = ap.parse_args(["grind", "--until", "0.2", "--cycle-fraction", "0.8", "--Eb", "1.5", "--no-weakening",
                       "--out", str(tmp_path / "g")])
    s = commands.settings_from_args(a)
    assert s.until == 0.2 and s.cycle_fraction == 0.8 and s.material.Eb_J_per_kg == 1.5
    assert not s.material.weakening and s.x_min_mm == 1.72
    from pygrind.errors import UserError
    for extra in (["--energy-basis", "normal"], ["--wall-share", "0"]):   # analysis-only options: refused
        with pytest.raises(UserError, match="stored energies"):
            commands.settings_from_args(ap.parse_args(["grind", *extra]))
    with pytest.raises(UserError, match="--report"):
        a.report = True
        a.func(a)
    # --report --compare on two finished (synthetic) grinds: 70 % and 80 % cycles
    for name, f in (("g70", 0.7), ("g80", 0.8)):
        run_grind(small_cfg(), tmp_path / name, _settings(until=0.4, cycle_fraction=f), engine=SyntheticEngine(),
                  figures=False)
    a = ap.parse_args(["grind", "--report", "--out", str(tmp_path / "g70"), "--compare", str(tmp_path / "g80")])
    assert a.func(a) == 0
    assert (tmp_path / "g70" / "figures" / "first_order_compare.png").exists()
    assert "first-order slope" in capsys.readouterr().out
    st80 = load_state(tmp_path / "g80")
    assert st80.cycles_done > load_state(tmp_path / "g70").cycles_done   # shorter cycles, more of them


def test_segment_energy_accepts_last_frame_within_one_dump_interval(tmp_path):
    from pygrind.energy.store import EnergyWriter
    from pygrind.errors import EngineError
    from pygrind.grind.cycle import load_segment_energy
    parts = {"id": [1], "type": [2], "kind": [0], "size_class": [0], "diameter_m": [0.009], "mass_kg": [1e-3]}
    dt, every = 1e-5, 10
    for name, short_steps, status, ok in (("a", 9, "complete", True), ("b", 12, "complete", False),
                                          ("c", 3, "interrupted", False)):
        d = tmp_path / name
        d.mkdir()
        w = EnergyWriter(d / "energy.h5", parts, {"t_record_start_s": 0.5, "truncated_frames": 0})
        w.close(complete=False, t_record_end_s=1.0 - short_steps * dt)
        (d / "deck_columns.json").write_text(json.dumps({"energy": {"every": every, "dt_s": dt,
                                                                    "t_record_end_s": 1.0}}))
        (d / "summary.json").write_text(json.dumps({"status": status}))
        if ok:
            assert load_segment_energy(d).attrs["t_record_end_s"] == pytest.approx(1.0 - 9 * dt)
        else:
            with pytest.raises(EngineError, match="interrupted"):
                load_segment_energy(d)


def test_segment_events_maps_types_and_detects_missing_particles(tmp_path):
    from pygrind.energy.store import load_energy
    from pygrind.errors import EngineError
    from pygrind.grind.cycle import segment_events
    cfg = small_cfg()
    pop = feed_population(cfg, MAT)
    SyntheticEngine()(cfg, pop.deck_population(), tmp_path / "r")
    data = load_energy(tmp_path / "r")
    ev = segment_events(data, pop)
    # every recorded event lands on the rock with the diameter LIGGGHTS gave its particle
    rec = data.recorded()
    d_by_id = dict(zip(data.particles["id"], data.particles["diameter_m"]))
    assert ev.n == len(rec)
    assert np.allclose(pop.diameter_m[ev.rock], [d_by_id[i] for i in rec["particle_id"]])
    assert ev.n_missing == 0
    short = pop.copy()
    short.diameter_m, short.E0, short.Eb = short.diameter_m[1:], short.E0[1:], short.Eb[1:]
    with pytest.raises(EngineError, match="not this population's run"):
        segment_events(data, short)
    # one rock more than the DEM holds (a particle lost through the wall): kept, but without collisions
    extra = pop.copy()
    for k in ("diameter_m", "E0", "Eb"):
        setattr(extra, k, np.append(getattr(extra, k), getattr(extra, k)[-1]))
    ev2 = segment_events(data, extra)
    assert ev2.n_missing == 1 and ev2.n == ev.n
    hit = np.bincount(ev2.rock, minlength=extra.n_rocks)
    assert (hit == 0).sum() >= 1
    many = pop.copy()
    for k in ("diameter_m", "E0", "Eb"):
        setattr(many, k, np.append(getattr(many, k), np.repeat(getattr(many, k)[-1], 5)))
    with pytest.raises(EngineError, match="missing from the settled charge"):
        segment_events(data, many)


def test_planned_window_covers_the_breaks_still_needed():
    """The next segment's window covers the time to the k breaks still needed with >= 95 %
    probability for a Poisson stream of breaks at the rate seen so far (Gamma(k) quantile)."""
    from scipy.stats import gamma

    from pygrind.config import MillConfig
    from pygrind.grind.cycle import _new_state, _plan_record
    s = _settings(min_record_s=1e-6)
    n = 200.0
    fresh = _new_state(small_cfg(), s)
    for k in (1, 2, 5, 20, 60):
        state = fresh.replace(t_grind_s=1.0, top0_kg=1.0, n_eff_top=n)
        top_now, target = 0.7, 0.7 - k / n
        need = math.log(top_now / target) / math.log(1 / top_now)      # expected time at the seen rate
        planned = _plan_record(state, MillConfig(), s, top_now, target)
        assert planned / need >= gamma.ppf(0.95, k) / k


def test_grind_state_round_trip_and_refusals(tmp_path):
    from pygrind.errors import GrindStateError
    from pygrind.grind.cycle import _new_state
    from pygrind.grind.state import FORMAT, GrindState, TopCurve
    st = run_grind(small_cfg(), tmp_path / "g", _settings(until=0.6), engine=SyntheticEngine(), figures=False,
                   stop_after_cycles=1)
    doc = json.loads((tmp_path / "g" / "state.json").read_text())
    assert doc["format"] == FORMAT and doc["cycles_done"] == 1 and "last_record_s" in doc
    back = GrindState.from_json(doc)
    assert isinstance(back.curve, TopCurve) and back.population.n_rocks == st.population.n_rocks
    assert json.loads(json.dumps(back.to_json())) == doc                    # exact round trip
    assert back.status == doc["status"] and back.cycles_done == 1
    fresh = _new_state(small_cfg(), _settings())
    assert fresh.last_record_s is None and "last_record_s" not in fresh.to_json()
    assert GrindState.from_json(json.loads(json.dumps(fresh.to_json()))).curve == fresh.curve
    p = tmp_path / "g" / "state.json"
    for bad, needle in (({**doc, "format": "pygrind-grind-1"}, "format 'pygrind-grind-1'"),
                        ({**doc, "colour": 1}, "unknown keys ['colour']"),
                        ({k: v for k, v in doc.items() if k != "top0_kg"}, "missing keys ['top0_kg']"),
                        ({**doc, "status": "paused"}, "status = 'paused'"),
                        ({**doc, "curve": {"t_s": [0.0]}}, "malformed grind state"),
                        ([1, 2], "a JSON object expected")):
        p.write_text(json.dumps(bad))
        with pytest.raises(GrindStateError) as e:
            load_state(tmp_path / "g")
        assert needle in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)
    p.write_text('{"format": ')
    with pytest.raises(GrindStateError, match="not valid JSON"):
        load_state(tmp_path / "g")
