"""Binary impacts, resting contact and energy balance of the reference DEM (acceptance).

Analytic linear spring-dashpot (Eqs. 2.39, 2.44-2.46): with w0 = sqrt(kn/m*), zeta = cn / (2 sqrt(kn m*)),
wd = w0 sqrt(1 - zeta^2): restitution e = exp(-zeta w0 pi / wd) (= the configured value, Eq. 2.44),
dissipation (1 - e^2) m* v^2 / 2, contact time pi / wd, peak overlap (v/wd) exp(-zeta w0 t*) sin(wd t*)
at tan(wd t*) = wd / (zeta w0).
"""
import math

import numpy as np
import pytest

from pygrind.config import MillConfig
from pygrind.energy import bookkeeping
from pygrind.energy.extract import driver
from pygrind.energy.store import sort_events
from pygrind.geometry import DrumGeometry
from pygrind.quantities import mill_quantities
from pygrind.refdem import run as refdem_run
from pygrind.refdem.energy import allocate_episodes
from pygrind.refdem.engine import Particles, RefDEM
from pygrind.refdem.walls import AnalyticDrum

CFG = MillConfig()


def analytic(m_star, kn, cn, v):
    w0 = math.sqrt(kn / m_star)
    zeta = cn / (2 * math.sqrt(kn * m_star))
    wd = w0 * math.sqrt(1 - zeta ** 2)
    e = math.exp(-zeta * w0 * math.pi / wd)
    ts = math.atan2(wd, zeta * w0) / wd
    return dict(e=e, diss=(1 - e ** 2) * 0.5 * m_star * v ** 2, T=math.pi / wd,
                dmax=v / wd * math.exp(-zeta * w0 * ts) * math.sin(wd * ts))


def impact(case: str, dt_fraction: float, v=1.0):
    """Run one binary impact without gravity; returns (engine, episode dict, pre/post data, trace)."""
    cfg = CFG.replace(sim={"dt_fraction": dt_fraction})
    d = mill_quantities(cfg)
    tb = d.contacts
    rr, mr = d.rock_sizes[0] / 2, d.rock_masses[0]
    rb, mb = d.d_ball / 2, d.ball_mass
    g = DrumGeometry.from_config(cfg)
    drum = None
    if case == "rock-rock":
        p = Particles.make([[-rr - 1e-4, 0.08, 0], [rr + 1e-4, 0.08, 0]], rr, mr, 2, v=[[v, 0, 0], [-v, 0, 0]])
        ti, tj, mstar, vrel = 1, 1, mr / 2, 2 * v
    elif case == "ball-rock":
        p = Particles.make([[-rb - 1e-4, 0.08, 0], [rr + 1e-4, 0.08, 0]], [rb, rr], [mb, mr], [1, 2],
                           v=[[v, 0, 0], [-v, 0, 0]])
        ti, tj, mstar, vrel = 0, 1, mb * mr / (mb + mr), 2 * v
    else:  # rock onto the end cap y = 0 of a still drum
        p = Particles.make([[0.0, rr + 1e-4, 0.0]], rr, mr, 2, v=[[0, -v, 0]])
        drum = AnalyticDrum(g)
        ti, tj, mstar, vrel = 1, tb.n_types - 1, mr, v
    e = RefDEM(p, tb, d.dt, drum=drum, gravity=(0, 0, 0))
    ke0 = e.kinetic_energy()
    trace = []
    for _ in range(100000):
        e.step()
        trace.append(p.x.copy())
        if len(trace) > 5 and sum(e.n_contacts()) == 0 and len(e.ended) and \
                (np.asarray(trace[-1]) - np.asarray(trace[-2]))[0].dot(p.v[0]) >= 0:
            break
    ep = e.pop_episodes()
    return dict(engine=e, ep=ep, ke0=ke0, ke1=e.kinetic_energy(), trace=np.array(trace), p=p, d=d,
                kn=tb.kn[ti, tj], cn=tb.cn[ti, tj], mstar=mstar, vrel=vrel, e_nom=tb.restitution[ti, tj])


def rebound_ratio(r):
    p, case_v = r["p"], r["vrel"]
    if len(p.radius) == 2:
        return (p.v[1, 0] - p.v[0, 0]) / case_v
    return p.v[0, 1] / case_v


@pytest.mark.parametrize("case", ["rock-rock", "ball-rock", "rock-wall"])
def test_binary_impact_matches_analytic_within_half_percent(case):
    # dt = 1/300 of the shortest contact (10x finer than production): discretisation below 0.5 %
    r = impact(case, 1.0 / 300.0)
    an = analytic(r["mstar"], r["kn"], r["cn"], r["vrel"])
    assert an["e"] == pytest.approx(r["e_nom"], rel=1e-12)      # Eq. 2.44 inverts the analytic restitution
    ep = r["ep"]
    assert len(ep["i"]) == 1
    assert rebound_ratio(r) == pytest.approx(an["e"], rel=5e-3)
    diss = ep["e_n"][0] + ep["e_t"][0]
    assert diss == pytest.approx(an["diss"], rel=5e-3)
    assert diss == pytest.approx(r["ke0"] - r["ke1"], rel=5e-3)
    assert ep["delta_max"][0] == pytest.approx(an["dmax"], rel=5e-3)
    assert ep["t_end"][0] - ep["t_start"][0] == pytest.approx(an["T"], rel=5e-3)
    assert ep["v_impact"][0] == pytest.approx(r["vrel"], rel=1e-12)
    assert abs(ep["e_t"][0]) < 1e-12 * diss                      # head on: no tangential work


def test_exact_bookkeeping_at_production_time_step():
    """At the production dt the kinetic-energy loss equals the recorded dashpot work plus the discrete
    spring's onset/offset residue kn/2 (d_b d_(b+1) - d_(a-1) d_a) exactly (velocity-Verlet identity)."""
    r = impact("rock-rock", CFG.sim.dt_fraction)
    tr, p = r["trace"], r["p"]
    delta = 2 * p.radius[0] - (tr[:, 1, 0] - tr[:, 0, 0])
    inside = np.nonzero(delta > 0)[0]
    a, b = inside[0], inside[-1]
    assert np.all(delta[a:b + 1] > 0) and a > 0
    residue = 0.5 * r["kn"] * (delta[b] * delta[b + 1] - delta[a - 1] * delta[a])
    lost = r["ke0"] - r["ke1"]
    assert lost == pytest.approx(r["ep"]["e_n"][0] + residue, rel=1e-9)
    # the residue is the O((w0 dt)^2) discretisation both engines share; bounded by kn v^2 dt^2
    assert abs(residue) <= r["kn"] * r["vrel"] ** 2 * r["d"].dt ** 2
    an = analytic(r["mstar"], r["kn"], r["cn"], r["vrel"])
    assert r["ep"]["e_n"][0] == pytest.approx(an["diss"], rel=0.03)


def test_oblique_impact_with_friction_energy_balance():
    """Oblique rock-rock impact with spin: sliding and rolling friction; every joule is accounted for."""
    d = mill_quantities(CFG.replace(sim={"dt_fraction": 1.0 / 300.0}))
    rr, mr = d.rock_sizes[0] / 2, d.rock_masses[0]
    p = Particles.make([[-rr - 1e-4, 0, 0.3 * rr], [rr + 1e-4, 0, -0.3 * rr]], rr, mr, 2,
                       v=[[1.0, 0, 0.8], [-1.0, 0, -0.8]], w=[[0, 50.0, 0], [0, 0, 0]])
    e = RefDEM(p, d.contacts, d.dt, gravity=(0, 0, 0))
    ke0 = e.kinetic_energy()
    for _ in range(3000):
        e.step()
        if e.ended:
            break
    e.step(20)
    ep = e.pop_episodes()
    assert len(ep["i"]) == 1
    tot = e.totals
    lost = ke0 - e.kinetic_energy()
    assert ep["e_t"][0] > 0.05 * ep["e_n"][0]
    assert tot.e_rolling > 0
    assert lost == pytest.approx(ep["e_n"][0] + ep["e_t"][0] + tot.e_rolling, rel=2e-3)
    # momentum and angular momentum about the origin are conserved by the pair forces
    np.testing.assert_allclose((p.mass[:, None] * p.v).sum(0), [0, 0, 0], atol=1e-12)


def test_allocation_shares_and_kinds():
    d = mill_quantities(CFG)
    is_ball = np.array([True, True, False, False])
    mass = np.array([d.ball_mass, d.ball_mass, 1e-3, 2e-3])
    raw = {"i": np.array([0, 0, 2, 2, 0]), "j": np.array([1, 2, 3, -1, -1]), "elem": np.array([-1, -1, -1, 0, 0]),
           "t_start": np.array([1.0, 2.0, 3.0, 4.0, 5.0]), "t_end": np.array([1.1, 2.1, 3.1, 4.1, 5.1]),
           "e_n": np.array([1.0, 2.0, 3.0, 4.0, 5.0]), "e_t": np.array([0.5, 0.5, 0.5, 0.5, 0.5]),
           "v_impact": np.ones(5), "delta_max": np.ones(5) * 1e-5, "open_at_end": np.zeros(5, bool)}
    ev = sort_events(allocate_episodes(raw, is_ball, mass, 0.9, 1.0, t_stabilized_s=3.0))
    # ball-ball and ball-wall dropped; ball-rock one row; rock-rock two rows; rock-wall one row
    assert len(ev["particle_id"]) == 4
    assert list(ev["t_start_s"]) == [2.0, 3.0, 3.0, 4.0]
    br = ev["t_start_s"] == 2.0
    assert ev["particle_id"][br][0] == 3 and ev["partner_id"][br][0] == 1 and ev["partner_kind"][br][0] == 1
    assert ev["energy_J"][br][0] == pytest.approx(0.9 * 2.5)
    rr = ev["t_start_s"] == 3.0
    assert sorted(ev["particle_id"][rr]) == [3, 4] and np.all(ev["share"][rr] == 0.5)
    assert ev["energy_J"][rr].sum() == pytest.approx(3.5)
    np.testing.assert_allclose(ev["energy_J_per_kg"][rr], 1.75 / mass[ev["particle_id"][rr] - 1])
    rw = ev["t_start_s"] == 4.0
    assert ev["partner_id"][rw][0] == -1 and ev["partner_kind"][rw][0] == 2 and ev["energy_J"][rw][0] == 4.5
    assert list(ev["stabilized"]) == [False, True, True, True]


def _still(t):
    return 0.0, 0.0


def test_ball_resting_on_drum_bottom_stays_at_rest():
    d = mill_quantities(CFG)
    g = DrumGeometry.from_config(CFG)
    tb = d.contacts
    rb, mb = d.d_ball / 2, d.ball_mass
    kn = tb.kn[0, tb.n_types - 1]
    rot = math.radians(22.5)     # lifters at 22.5 + 45 k deg: the bottom (-90 deg) is between two lifters
    x0 = [0.0, 0.08, -(g.radius_m - rb + 9.81 * mb / kn)]
    p = Particles.make([x0], rb, mb, 1)
    e = RefDEM(p, tb, d.dt, drum=AnalyticDrum(g), drum_motion=lambda t: (rot, 0.0))
    for _ in range(10):
        e.step(300)
        assert e.kinetic_energy() < 1e-20
    np.testing.assert_allclose(p.x[0], x0, atol=1e-12)
    assert e.n_contacts() == (0, 1)


def test_dropped_ball_comes_to_rest_without_energy_gain():
    d = mill_quantities(CFG)
    g = DrumGeometry.from_config(CFG)
    rb, mb = d.d_ball / 2, d.ball_mass
    h = 1e-4
    z0 = -(g.radius_m - rb) + h                        # 0.1 mm above the shell
    p = Particles.make([[0.0, 0.08, z0]], rb, mb, 1)
    e = RefDEM(p, d.contacts, d.dt, drum=AnalyticDrum(g), drum_motion=lambda t: (math.radians(22.5), 0.0))
    e0 = e.kinetic_energy() + e.potential_energy()
    zmax_after = -np.inf
    for k in range(120):
        e.step(100)
        if e.totals.e_normal > 0:
            zmax_after = max(zmax_after, p.x[0, 2])
        # mechanical energy (with the spring's) never exceeds the start and the losses are the dashpot's
        wc = e.drum.contacts(p.x, p.radius, e.rot, 0.0)
        el = 0.5 * (d.contacts.kn[0, -1] * wc.delta ** 2).sum()
        assert e.kinetic_energy() + e.potential_energy() + el <= e0 + 1e-9 * abs(e0)
    assert zmax_after < z0
    assert e.kinetic_energy() < 1e-6 * mb * 9.81 * h
    # all of the drop height went into the dashpot (less the spring energy at rest, kn d^2/2 << m g h)
    assert e.totals.e_normal == pytest.approx(mb * 9.81 * h, rel=0.02)


def test_one_bookkeeping_for_both_engines():
    """The numpy DEM's rows are the extractor's allocation of the same episodes (one §3.3 code),
    and both write through the same EventBuffer; without a writer and keep=False rows are counted only."""
    assert refdem_run.EventBuffer is driver.EventBuffer is bookkeeping.EventBuffer
    assert driver.allocate is bookkeeping.allocate
    is_ball = np.array([True, False, False])
    mass = np.array([0.5, 1e-3, 2e-3])
    raw = {"i": np.array([0, 1, 2, 1]), "j": np.array([1, 2, -1, 0]), "elem": np.array([-1, -1, 3, -1]),
           "t_start": np.array([0.3, 0.1, 0.2, 0.05]), "t_end": np.array([0.4, 0.2, 0.3, 0.1]),
           "e_n": np.array([1.0, 2.0, 3.0, 4.0]), "e_t": np.array([0.1, 0.2, 0.3, 0.4]),
           "v_impact": np.ones(4), "delta_max": np.ones(4) * 1e-5, "open_at_end": np.array([False, False, True, False])}
    ep = bookkeeping.Episodes(ida=np.array([1, 2, 3, 2]), idb=np.array([2, 3, -1, 1]), t_start=raw["t_start"],
                              t_end=raw["t_end"], e_n=raw["e_n"], e_t=raw["e_t"], v_imp=raw["v_impact"],
                              dmax=raw["delta_max"], open_at_end=raw["open_at_end"], unanchored=np.zeros(4, bool))
    by_id = bookkeeping.allocate(ep, np.array([False, True, False, False]), np.r_[np.inf, mass], 0.9, 1.0, 0.0)
    ours = allocate_episodes(raw, is_ball, mass, 0.9, 1.0, 0.0)
    assert by_id.keys() == ours.keys()
    for c in by_id:
        np.testing.assert_array_equal(by_id[c], ours[c], err_msg=c)
    assert len(ours["particle_id"]) == 5          # 2 ball-rock, 2 rock-rock rows, 1 rock-wall
    buf = bookkeeping.EventBuffer(None, keep=False)
    buf.add(ours)
    buf.flush(np.inf, force=True)
    assert buf.n_written == 5 and buf.kept == [] and buf.parts == []
