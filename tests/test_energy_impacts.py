"""Acceptance: binary impacts in real LIGGGHTS, extracted in the default (sampled) mode.

A free binary collision removes exactly the energy its contact dissipates; for a normal impact that is
½ m* v² (1 - e²) with e the run's own rebound ratio (LIGGGHTS' velocity Verlet at dt = T_min/30 does
not give exactly the nominal e, so both are checked: measured within 2 %, nominal within 2.5 %).
"""
import numpy as np
import pytest

from pygrind.config import MillConfig
from pygrind.energy.impact import Impact, run_impact
from pygrind.energy.store import KIND_BALL, KIND_ROCK, KIND_WALL
from pygrind.engine.dumps import sample_every
from pygrind.quantities import mill_quantities

pytestmark = pytest.mark.liggghts

CFG = MillConfig()
D = mill_quantities(CFG)
EVERY = sample_every(CFG, D, D.dt)


@pytest.fixture(scope="module")
def normal_runs(tmp_path_factory):
    from conftest import require_liggghts
    require_liggghts()
    out = {}
    for partner in ("rock", "ball", "wall"):
        for v in (0.5, 1.0, 2.0, 4.0):
            out[partner, v] = run_impact(CFG, Impact(partner=partner, speed_m_s=v),
                                         tmp_path_factory.mktemp(f"{partner}{v}"), D)
    return out


def test_default_mode_samples_sparsely():
    # samples_per_contact = 6 per shortest contact of 30 steps: a frame every 5 steps
    assert EVERY == int(np.floor(30 / CFG.energy.samples_per_contact + 1e-9)) and EVERY > 1


@pytest.mark.parametrize("partner", ["rock", "ball", "wall"])
@pytest.mark.parametrize("v", [0.5, 1.0, 2.0, 4.0])
def test_normal_impact_energy(normal_runs, partner, v):
    r = normal_runs[partner, v]
    assert r.every == EVERY
    ev = r.events
    n_rows = {"rock": 2, "ball": 1, "wall": 1}[partner]
    assert len(ev["particle_id"]) == n_rows
    e_n = r.e_normal_J
    # the dissipated energy of the run itself (kinetic energy lost) and ½ m* v² (1 - e²)
    assert abs(e_n / r.ke_lost_J - 1) < 0.005
    assert abs(e_n / r.normal_reference_J(measured=True) - 1) < 0.02
    assert abs(e_n / r.normal_reference_J(measured=False) - 1) < 0.025
    # head-on: no tangential work
    assert r.e_tangential_J < 1e-9 * e_n
    # impact speed and peak overlap of the damped linear oscillator
    assert ev["v_impact_m_s"][0] == pytest.approx(v, rel=2e-3)
    ct = D.contacts
    tj = {"rock": 2, "ball": 1, "wall": ct.n_types}[partner]
    m, kn, cn = ct.m_star[1, tj - 1], ct.kn[1, tj - 1], ct.cn[1, tj - 1]
    a, w = cn / (2 * m), np.sqrt(kn / m - (cn / (2 * m)) ** 2)
    t_pk = np.arctan(w / a) / w
    d_pk = v / w * np.exp(-a * t_pk) * np.sin(w * t_pk)
    # (LIGGGHTS' own every-step peak is 1.6 % below the continuous one: the damping kick of the
    # first contact step; the sampled reconstruction must stay within 2.5 %)
    assert ev["delta_max_m"][0] == pytest.approx(d_pk, rel=0.025)
    assert ev["t_end_s"][0] - ev["t_start_s"][0] == pytest.approx(np.pi / w, rel=0.02)


def test_allocation_section_3_3(normal_runs):
    rr = normal_runs["rock", 1.0].events
    assert sorted(rr["particle_id"]) == [1, 2] and np.all(rr["share"] == 0.5)
    assert np.all(rr["partner_kind"] == KIND_ROCK)
    assert rr["energy_J"].sum() == pytest.approx(rr["e_normal_J"][0] + rr["e_tangential_J"][0])
    br = normal_runs["ball", 1.0].events
    assert br["share"][0] == CFG.energy.ball_share_rock == 0.9 and br["partner_kind"][0] == KIND_BALL
    rock = 1                                    # the rock is atom 1, the ball atom 2
    assert br["particle_id"][0] == rock and br["partner_id"][0] == 2
    wr = normal_runs["wall", 1.0].events
    assert wr["partner_kind"][0] == KIND_WALL and wr["partner_id"][0] == -1
    assert wr["share"][0] == CFG.energy.wall_share_rock
    m_rock = D.rock_masses[0]
    for ev in (rr, br, wr):
        np.testing.assert_allclose(ev["energy_J_per_kg"], ev["energy_J"] / m_rock, rtol=1e-4)


def test_energy_scales_with_v_squared(normal_runs):
    for partner in ("rock", "ball", "wall"):
        e = np.array([normal_runs[partner, v].e_normal_J for v in (0.5, 1.0, 2.0, 4.0)])
        np.testing.assert_allclose(e / e[1], np.array([0.25, 1, 4, 16]), rtol=5e-3)


def test_default_matches_every_step_reference(tmp_path, liggghts):
    for partner in ("rock", "wall"):
        ref = run_impact(CFG, Impact(partner=partner, speed_m_s=2.0, every=1), tmp_path / f"{partner}r", D)
        dfl = run_impact(CFG, Impact(partner=partner, speed_m_s=2.0), tmp_path / f"{partner}d", D)
        assert ref.every == 1 and dfl.every == EVERY
        assert dfl.e_normal_J == pytest.approx(ref.e_normal_J, rel=3e-3)
        assert dfl.events["t_start_s"][0] == pytest.approx(ref.events["t_start_s"][0], abs=0.5 * D.dt)


def test_oblique_impact_shows_friction_work(tmp_path, liggghts):
    # without rolling friction (not part of Eq. 3.4 and not in the dumps) the tangential work
    # accounts for the rest of the kinetic energy lost
    cfg = CFG.replace(contact={"rolling_friction": 0.0})
    d = mill_quantities(cfg)
    ref = run_impact(cfg, Impact(partner="wall", speed_m_s=1.0, angle_deg=30, every=1), tmp_path / "r", d)
    dfl = run_impact(cfg, Impact(partner="wall", speed_m_s=1.0, angle_deg=30), tmp_path / "d", d)
    for r in (ref, dfl):
        assert r.e_tangential_J > 0.05 * r.e_normal_J
        # the normal part is that of a head-on impact at v cos(30 deg)
        assert r.e_normal_J == pytest.approx(r.normal_reference_J(measured=False), rel=0.03)
        assert (r.e_normal_J + r.e_tangential_J) / r.ke_lost_J == pytest.approx(1.0, abs=0.03)
    assert dfl.e_tangential_J == pytest.approx(ref.e_tangential_J, rel=0.06)


@pytest.mark.parametrize("partner", ["rock", "wall"])
def test_oblique_impact_without_tangential_damping(tmp_path, liggghts, partner):
    """C_t = 0 (contact.ct_over_cn = 0): the force dump then hides v_t in stick as well (F_t = -k_t s
    exactly), so the speeds come from the atoms dump; every energy is finite, the tangential work
    is the friction work alone, and the books close on the kinetic energy lost as with damping."""
    cfg = CFG.replace(contact={"rolling_friction": 0.0, "ct_over_cn": 0.0})
    r = run_impact(cfg, Impact(partner=partner, speed_m_s=1.0, angle_deg=30), tmp_path / partner, mill_quantities(cfg))
    for c in ("e_normal_J", "e_tangential_J", "energy_J", "energy_J_per_kg"):
        assert np.isfinite(r.events[c]).all(), c
    assert r.e_tangential_J > 0.05 * r.e_normal_J           # a 30 deg impact slides
    assert (r.e_normal_J + r.e_tangential_J) / r.ke_lost_J == pytest.approx(1.0, abs=0.03)


OBLIQUE_CFG = CFG.replace(contact={"rolling_friction": 0.0})
OBLIQUE_D = mill_quantities(OBLIQUE_CFG)


@pytest.fixture(scope="module")
def oblique_runs(tmp_path_factory):
    from conftest import require_liggghts
    require_liggghts()
    out = {}
    for partner in ("rock", "ball", "wall"):
        for ang in (20, 45, 70):
            for every in (EVERY, 2 * EVERY):
                out[partner, ang, every] = run_impact(
                    OBLIQUE_CFG, Impact(partner=partner, speed_m_s=1.0, angle_deg=ang, every=every),
                    tmp_path_factory.mktemp(f"obl_{partner}{ang}_{every}"), OBLIQUE_D)
    return out


@pytest.mark.parametrize("partner", ["rock", "ball", "wall"])
@pytest.mark.parametrize("ang", [20, 45, 70])
def test_oblique_impact_energy_balance(oblique_runs, partner, ang):
    """Normal plus tangential work = the kinetic energy (translation + rotation) the impact removed.

    From mostly sticking (20 deg: tangential ~5 % of the loss) to sliding over most of the contact
    (70 deg: ~75 %). Without rolling friction nothing else dissipates. Measured: every 5 steps
    (samples_per_contact = 6) within 2.1 %, every 10 (3, the main job) within 4.3 %, every step 1.6 %
    (with the atoms dump; without it 2.1, 5.4 and 3.2 %)."""
    for every, tol in ((EVERY, 0.03), (2 * EVERY, 0.065)):
        r = oblique_runs[partner, ang, every]
        assert r.every == every
        assert (r.e_normal_J + r.e_tangential_J) / r.ke_lost_J == pytest.approx(1.0, abs=tol)
    # the tangential share grows with the angle
    assert oblique_runs[partner, 70, EVERY].e_tangential_J > 0.5 * oblique_runs[partner, 70, EVERY].ke_lost_J


def test_stream_modes_extracts_one_trajectory_at_two_intervals(tmp_path, liggghts):
    """compare.stream_modes: one LIGGGHTS run from a settled tiny mill, the every-step reference and
    every 5 steps extracted from FIFOs side by side; the two see the same collisions. Every 5 steps is
    also extracted from the full pair layout: the short one (ids and shear, the rest rebuilt from the
    atoms dump) gives the same events to the 6 digits of the text dump."""
    from conftest import TINY_PROFILE, tiny_config

    from pygrind.energy.compare import compare_events, stream_modes
    from pygrind.energy.store import load_energy
    from pygrind.engine.runner import run_condition
    cfg = tiny_config(energy={"mode": "default"}, sim={"stabilization_time_s": 0.0, "record_time_s": 0.01})
    run_condition(cfg, tmp_path / "settled", profile=TINY_PROFILE)
    dirs = stream_modes(tmp_path / "settled", tmp_path / "s", 1500, [5], log=lambda m: None, full_pairs=True)
    ref, test = load_energy(dirs[1], require_complete=True), load_energy(dirs[5], require_complete=True)
    assert ref.attrs["sample_every_steps"] == 1 and test.attrs["sample_every_steps"] == 5
    assert len(ref.events) > 100 and not (tmp_path / "s" / "every1" / "post" / "contacts_pair.dump").exists()
    t0 = float(ref.events["t_start_s"].min()) + 20 * float(ref.attrs["dt_s"])
    t1 = float(ref.attrs["t_record_end_s"]) - 40 * float(ref.attrs["dt_s"])
    top = ref.particles["id"][ref.particles["size_class"] == 0].to_numpy()
    c = compare_events(ref.events, test.events, top, t0, t1)
    assert c["total_ratio"] == pytest.approx(1.0, abs=0.05)
    full = load_energy(dirs["5full"], require_complete=True)
    assert full.attrs["sample_every_steps"] == 5
    a, b = full.events, test.events
    assert len(a) == len(b) > 100
    assert np.array_equal(a["particle_id"].to_numpy(), b["particle_id"].to_numpy())
    for col in ("e_normal_J", "e_tangential_J", "energy_J"):
        x, y = a[col].to_numpy(), b[col].to_numpy()
        assert np.abs(y - x).max() <= 1e-4 * np.abs(x).max() and abs(y.sum() / x.sum() - 1) < 1e-4, col
