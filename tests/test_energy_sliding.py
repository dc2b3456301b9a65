"""Tangential dissipation of long-lasting contacts in real LIGGGHTS: sliding vs. stick near the limit.

One top-size rock (type 2) rests under gravity on the flat wall mesh of pygrind.energy.impact (same
contact-law lines as the mill), translation only (`fix nve`, no rotation), held in y.

* Steady slide: the wall moves at v (`move/mesh linear`), the rock is held in x (`setforce`), so it
  slides for ~60 contact durations at relative speed v under N = m g: the friction work is mu N v t,
  and LIGGGHTS' own wall work (the force setforce removes, times v) agrees to 1e-8.
* Stick near the Coulomb limit: a tangential load of 0.90 (0.95) mu m g is ramped in over 1000 steps,
  plus an oscillating 0.02 mu m g (period 2 ms), so the contact stays in stick (k_t|s| <= 0.92
  (0.97) mu|F_n| at every step) with a small oscillating v_t. The exact dissipation is the viscous
  work sum C_t |v_t|^2 dt of the every-step dump (stick branch: v_t exact); mu|F_n||v_t| would be
  ~70 x that. (The wall stays still: a wiggling wall's velocity enters the dumped v_t at another
  time than the spring's update, an offset of the order of v_t itself at these tiny speeds.)

Slip vs stick is decided by k_t|s| = mu|F_n,dyn| (LIGGGHTS clipped the spring in the step) with
F_n,dyn the normal force at the step's half-step velocities. These tests pin the two things that
make that decision sharp: the in-step force from the particles' accelerations summed from the dumps
(`extract.frame_accelerations`) is exact to the dump's 6 digits, where the binary-contact estimate is
~2 % off for a resting contact (which is why a 5 % slip band was once needed, and charged near-limit
stick contacts the friction power: 1.6-5.6 x overcount here).
"""

import numpy as np
import pytest

from pygrind.config import MillConfig
from pygrind.energy import extract as X, reconstruct as RC
from pygrind.energy.extract import episodes as tracker_module
from pygrind.energy.impact import Impact, run_liggghts, write_impact_deck
from pygrind.quantities import mill_quantities

pytestmark = pytest.mark.liggghts

CFG = MillConfig()
D = mill_quantities(CFG)
TW = D.contacts.n_types
KT, CT, MU, KN = (float(getattr(D.contacts, k)[1, TW - 1]) for k in ("kt", "ct", "friction", "kn"))
R_ROCK = float(D.type_diameter()[1] / 2)
M_ROCK = float(D.type_mass()[1])
G = 9.81


def _deck(run_dir, every, n_steps, extra):
    """The impact deck of a wall contact, turned into a resting rock with `extra` fixes."""
    e = write_impact_deck(CFG, Impact(partner="wall", speed_m_s=0.1, every=every), run_dir, D, n_steps=n_steps)
    d0 = M_ROCK * G / KN           # static overlap under gravity
    out = []
    for ln in (run_dir / "in.impact").read_text().splitlines():
        if ln.startswith("create_atoms 2 single"):      # inside one triangle, at rest on the plate
            ln = f"create_atoms 2 single 0.03 0.01 {R_ROCK - d0:.12g} units box"
        elif ln.startswith("velocity a1 set"):
            ln = "velocity a1 set 0 0 0 units box"
        elif ln.startswith("fix integr"):
            out += ["fix grav all gravity 9.81 vector 0 0 -1", *extra, "fix integr all nve",
                    "thermo 1", "thermo_style custom step f_hold[1] f_hold[2] f_hold[3]", "thermo_modify norm no"]
            continue
        out.append(ln)
    (run_dir / "in.impact").write_text("\n".join(out) + "\n")
    run_liggghts(run_dir, timeout_s=120)
    e["spec"]["gravity_m_s2"] = [0.0, 0.0, -G]     # the deck's `fix grav` (the extractor's accelerations)
    e["spec"]["rotation"] = False                   # and its `fix nve`
    return e


def _run_extractor(run_dir, e, spec):
    parts = X.Particles.from_dump(run_dir / "post" / "initial.dump")
    return X.extract_streams({k: run_dir / f for k, f in e["files"].items()}, spec, CFG, parts, None, D)


def _extract(run_dir, e):
    res = _run_extractor(run_dir, e, dict(e["spec"]))
    assert len(res.events["e_tangential_J"]) == 1          # one uninterrupted wall contact
    return float(res.events["e_tangential_J"][0]), float(res.events["e_normal_J"][0])


def _local_rows(path):
    rows = []
    for ln in path.read_text().splitlines():
        p = ln.split()
        if len(p) == 12 and not ln.startswith("ITEM"):
            rows.append([float(x) for x in p])
    return np.array(rows)


def _thermo_hold_x(log):
    out = {}
    for ln in log.read_text().splitlines():
        p = ln.split()
        if len(p) == 4 and p[0].isdigit():
            try:
                out[int(p[0])] = float(p[1])
            except ValueError:
                pass
    return np.array([out[k] for k in sorted(out)])


V_WALL, N_SLIDE = 0.5, 4000


@pytest.fixture(scope="module")
def slide_runs(tmp_path_factory):
    from conftest import require_liggghts
    require_liggghts()
    out = {}
    for every in (1, 5, 10):
        rd = tmp_path_factory.mktemp(f"slide{every}")
        e = _deck(rd, every, N_SLIDE, [f"fix mv all move/mesh mesh wallmesh linear {V_WALL} 0 0",
                                       "fix hold a1 setforce 0.0 0.0 NULL"])
        e["spec"]["wall_velocity_m_s"] = [V_WALL, 0.0, 0.0]   # the moving plate, for the measured v_t
        out[every] = (rd, e)
    return out


@pytest.mark.parametrize("every", [1, 5, 10])
def test_steady_slide_friction_work(slide_runs, every):
    rd, e = slide_runs[every]
    exact = MU * M_ROCK * G * V_WALL * N_SLIDE * D.dt           # mu N v t
    fx = _thermo_hold_x(rd / "log.liggghts")                    # x force removed from the rock, per step
    w_wall = fx[1:].sum() * V_WALL * D.dt                       # work of the wall (rock at rest in x)
    assert w_wall == pytest.approx(exact, rel=1e-6)
    e_t, e_n = _extract(rd, e)
    assert e_t == pytest.approx(w_wall, rel=0.01)
    assert e_n < 1e-5 * e_t


LOADS = (0.90, 0.95)
N_STICK = 3000


@pytest.fixture(scope="module")
def stick_runs(tmp_path_factory):
    from conftest import require_liggghts
    require_liggghts()
    out = {}
    for load in LOADS:
        F = load * MU * M_ROCK * G
        for every in (1, 5):
            rd = tmp_path_factory.mktemp(f"stick{load}_{every}")
            A = 0.02 * MU * M_ROCK * G
            e = _deck(rd, every, N_STICK, [
                f"variable fx equal {F:.10g}*(step<1000)*step/1000+{F:.10g}*(step>=1000)"
                f"+{A:.10g}*sin(2*PI*step/400)",
                "fix af a1 addforce v_fx 0 0", "fix hold a1 setforce NULL 0.0 NULL"])
            # addforce and setforce are not contacts: the particle accelerations cannot be summed
            # from the dumps, so the extractor takes them from the sampled velocities
            e["spec"].pop("gravity_m_s2")
            out[load, every] = (rd, e)
        # exact: the every-step dump, all rows in stick -> sum C_t |v_t|^2 dt
        A = _local_rows(out[load, 1][0] / "post" / "contacts_wall.dump")
        fn = np.linalg.norm(A[:, 2:5], axis=1)
        ft, sh = A[:, 5:8], A[:, 8:11]
        v = np.linalg.norm(ft + KT * sh, axis=1) / CT
        out[load, "exact"] = float((CT * v ** 2).sum() * D.dt)
        out[load, "ratio_max"] = float((KT * np.linalg.norm(sh, axis=1) / (MU * fn)).max())
        out[load, "fric_power_sum"] = float((MU * fn * v).sum() * D.dt)
    return out


def test_stick_near_limit_is_stick(stick_runs):
    # both loads stay inside the Coulomb cone at every step (pure stick), the 0.95 case within 3 %
    assert stick_runs[0.90, "ratio_max"] < 0.95
    assert 0.95 < stick_runs[0.95, "ratio_max"] < 0.99
    # and mu|F_n||v_t| would be far more than the true (viscous) dissipation of these slow contacts
    for load in LOADS:
        assert stick_runs[load, "fric_power_sum"] > 20 * stick_runs[load, "exact"]


@pytest.mark.parametrize("load", LOADS)
@pytest.mark.parametrize("every", [1, 5])
def test_stick_near_limit_viscous_work(stick_runs, load, every):
    """Near-limit stick is charged the viscous C_t v_t^2 (measured 1.000-1.001 x exact), not the
    friction power (the former 5 % slip band charged 1.6-5.6 x)."""
    rd, e = stick_runs[load, every]
    e_t, _ = _extract(rd, e)
    assert e_t == pytest.approx(stick_runs[load, "exact"], rel=0.01, abs=0)


def _limit_ratios(rd, e, monkeypatch, accelerations=True):
    """k_t|s| / (mu |F_n,dyn|) of every row the extractor classifies."""
    seen = []
    orig = RC.tangential_state

    def spy(fn_dump, fn_dyn, ft, shear, kt, ct, mu, **kw):
        seen.append(np.asarray(kt) * np.linalg.norm(shear, axis=1) / (np.asarray(mu) * np.abs(fn_dyn)))
        return orig(fn_dump, fn_dyn, ft, shear, kt, ct, mu, **kw)

    monkeypatch.setattr(tracker_module, "tangential_state", spy)
    spec = dict(e["spec"])
    if not accelerations:
        spec.pop("gravity_m_s2")
    _run_extractor(rd, e, spec)
    return np.concatenate(seen)


@pytest.mark.parametrize("every", [1, 5])
def test_in_step_normal_force_exact_while_sliding(slide_runs, every, monkeypatch):
    """Sliding rows sit exactly on the Coulomb limit of the reconstructed in-step normal force."""
    rd, e = slide_runs[every]
    r = _limit_ratios(rd, e, monkeypatch)[1:]   # row 0: step 0, the spring not yet stretched
    # every row, plus the open contact's last row carried into each following batch of BATCH_FRAMES
    n = N_SLIDE // every
    assert len(r) == n + n // X.BATCH_FRAMES      # n + 1 frames from step 0: n // B + 1 batches
    assert np.abs(r - 1).max() < 1e-5            # dump precision (%g, 6 digits)
    rb = _limit_ratios(rd, e, monkeypatch, accelerations=False)[1:]
    assert np.median(np.abs(rb - 1)) > 0.01      # the binary estimate misses the resting load
