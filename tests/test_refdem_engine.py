"""The reference DEM's step machinery: near list and per-surface drum candidates, the wall search against
contact_rows, the batched lifter faces, the contact state across rebuilds, and (where the repository's
history is at hand) bit-for-bit agreement with the code before the step was restructured (64ccff9)."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pygrind.config import MillConfig
from pygrind.geometry import DrumGeometry
from pygrind.quantities import mill_quantities
from pygrind.refdem.run import build_engine, drum_motion_fn
from pygrind.refdem.walls import LIFTER0, AnalyticDrum

TINY = MillConfig().replace(
    name="tiny",
    mill={"diameter_mm": 80.0, "length_mm": 30.0, "n_lifters": 4, "lifter_height_mm": 5.0, "speed_fraction": 0.8},
    balls={"diameter_mm": 10.0, "filling_J": 0.15},
    rock={"top_size_mm": 3.0, "n_sizes": 2, "filling_U": 0.3},
    sim={"dt_fraction": 0.1, "settle_time_s": 0.05, "stabilization_time_s": 0.02, "record_time_s": 0.03})
REPO = Path(__file__).resolve().parent.parent
#: the code the restructured step must reproduce bit for bit
REFERENCE_REV = "64ccff9"


def _random_particles(n, seed):
    rng = np.random.default_rng(seed)
    ang, rho = rng.uniform(-np.pi, np.pi, n), rng.uniform(0.0, 0.1, n)
    x = np.c_[rho * np.cos(ang), rng.uniform(0.0, 0.16, n), rho * np.sin(ang)]
    return x, rng.uniform(0.002, 0.0127, n), rng


def test_touching_gives_contact_rows_numbers_bit_for_bit():
    """AnalyticDrum.touching on candidate lists (all particles, and lists taken at displaced positions
    with a margin, refined to a tighter one) finds exactly contact_rows' contacts, with the same bits."""
    drum = AnalyticDrum(DrumGeometry.from_config(MillConfig()))
    x, r, rng = _random_particles(4000, 5)
    x[0] = [0.0, 0.001, 0.0]                       # on the axis, touching the cap y = 0
    drum.set_max_radius(r.max())
    xt = np.ascontiguousarray(x.T)
    for rot in (0.0, 0.7, -2.3):
        every = drum.contacts(x, r, rot, 1.5)
        key0 = every.pid * drum.n_elem + every.elem
        assert (every.elem >= LIFTER0).sum() > 100 and (every.elem == 1).any() and (every.elem == 2).any()
        disp = rng.normal(size=x.shape)
        disp *= 0.001 / np.linalg.norm(disp, axis=1)[:, None]
        for sc in (drum.surface_candidates(x, r, 1.0, 0.0, rot),
                   drum.surface_candidates(x + disp, r, 0.0010001, 0.0, rot),
                   drum.refine(drum.surface_candidates(x + disp, r, 0.0030001, 0.0, rot), xt, 0.0020001, 0.0, rot)):
            key, rows = drum.touching(sc, xt, rot)
            assert np.array_equal(key, key0)
            assert rows[0].tobytes() == every.delta.tobytes()
            assert rows[1:4].tobytes() == np.ascontiguousarray(every.en.T).tobytes()
            assert rows[4:6].tobytes() == np.ascontiguousarray(every.point.T[0::2]).tobytes()
        # a candidate list taken without the margin misses contacts (the margin is what makes it complete)
        short = drum.surface_candidates(x + 3 * disp, r, 0.0, 0.0, rot)
        assert len(drum.touching(short, xt, rot)[0]) < len(key0)


def test_batched_lifter_faces_are_those_of_single_rotations():
    g = DrumGeometry.from_config(MillConfig())
    single, batched = AnalyticDrum(g), AnalyticDrum(g)
    rots = np.random.default_rng(1).uniform(-10, 10, 300)
    ref = np.array([single.lifter_segments(float(a)).copy() for a in rots])
    batched.prepare_segments(rots)
    got = np.array([batched.lifter_segments(float(a)).copy() for a in rots])
    assert got.tobytes() == ref.tobytes()
    # a rotation outside the prepared ones is computed as before
    np.testing.assert_array_equal(batched.lifter_segments(0.123), single.lifter_segments(0.123))
    np.testing.assert_allclose(batched.lifter_segments(0.3)[0:2, 0].T, g.lifter_polygons(0.3)[:, 0], atol=1e-15)


def _brute_force_contacts(eng):
    """Keys of all pair contacts (i * n + j) and all drum contacts (particle * n_elem + surface) now."""
    x, r = np.asarray(eng.p.x), eng.p.radius
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    i, j = np.nonzero(np.triu(r[:, None] + r[None, :] - d > 0, 1))
    wc = eng.drum.contacts(x, r, eng.rot, eng.omega)
    return set((i * eng.p.n + j).tolist()), set((wc.pid * eng.n_elem + wc.elem).tolist())


def test_near_list_and_drum_candidates_find_every_contact_through_rebuilds():
    """Over a settling and a turning stretch (Verlet and near lists rebuilt many times, lifter candidates
    taken again as the drum turns), the contacts the engine handles each step are all the touching
    pairs and drum contacts, no more."""
    d = mill_quantities(TINY)
    eng = build_engine(TINY, d)
    eng.step(3500)                                 # (the lattice falls onto the drum's bottom)
    checked = 0
    for k in range(5000):
        if k == 2500:
            eng.drum_motion = drum_motion_fn(eng.t, 3 * d.omega)      # turn fast: lifter candidates go stale
        eng.step()
        if k % 7 == 0 or k > 4900:
            pairs, walls = _brute_force_contacts(eng)
            st = eng.state
            keys = st.pair_keys[st.active[:st.n_pair]]
            assert set(keys.tolist()) == pairs
            assert set(np.nonzero(st.active[st.n_pair:])[0].tolist()) == walls
            checked += 1
    assert eng.n_builds > 3 and eng.n_near_builds > 20 and eng.n_lifter_builds + eng.n_builds > 3
    assert checked > 700 and sum(eng.n_contacts()) > 20


def _pair_state(eng):
    """{pair key: (t_start, v_impact)} of the pair contacts on."""
    st = eng.state
    on = st.active[:st.n_pair]
    return dict(zip(st.pair_keys[on].tolist(), zip(st.vals[3, :st.n_pair][on].tolist(),
                                                    st.vals[6, :st.n_pair][on].tolist())))


def test_contact_state_survives_rebuilds_and_restarts_after_flush():
    """A pair contact that goes on through a Verlet-list rebuild (entries renumbered) keeps its episode
    (start time, impact speed); flush_active ends every contact, and those still touching start anew."""
    eng = build_engine(TINY, mill_quantities(TINY))
    eng.step(5000)
    kept = 0
    for _ in range(3000):
        before, builds = _pair_state(eng), eng.n_builds
        eng.step()
        if eng.n_builds > builds:
            after = _pair_state(eng)
            both = set(before) & set(after)
            assert all(after[k] == before[k] for k in both)
            kept += len(both)
            if kept > 50:
                break
    assert kept > 50
    on = sum(eng.n_contacts())
    eng.pop_episodes()
    eng.flush_active()
    ep = eng.pop_episodes()
    assert on > 20 and len(ep["i"]) == on and ep["open_at_end"].all() and np.all(ep["t_end"] == eng.t)
    assert eng.n_contacts() == (0, 0) and eng.active_t_start_min() == np.inf
    eng.step()
    st = eng.state
    assert st.active.sum() > 20 and np.all(st.vals[3, st.active] == eng.t)   # every contact starts now


def test_particle_arrays_given_later_and_a_new_drum_motion_are_taken_over():
    d = mill_quantities(TINY)
    eng = build_engine(TINY, d)
    eng.step(50)
    p = eng.p
    p.v = np.zeros((p.n, 3))                       # a new array, not the engine's table
    p.w = np.zeros((p.n, 3))
    eng.step(1)
    # one step from rest: |v| is at most (g + contact accelerations) dt; and p.v is the engine's table again
    assert np.abs(p.v).max() < 0.05 and p.v.base is not None
    eng.drum_motion = lambda t: (0.25, 2.0)
    eng.step(3)
    assert (eng.rot, eng.omega) == (0.25, 2.0)


def _run_tiny(root: Path, out: Path) -> None:
    """Run the TINY bed with the pygrind under root: fall and settle 5600 steps, turn 3400, flush every
    contact at step 7400; save positions, velocities, spins, forces, totals, by_kind_J and every episode."""
    code = (
        "import sys, numpy as np\n"
        "from pygrind.config import MillConfig\n"
        "try:\n    from pygrind.quantities import mill_quantities\n"
        "except ImportError:\n    from pygrind.derived import derive as mill_quantities   # the reference revision\n"
        "from pygrind.refdem.run import build_engine, drum_motion_fn\n"
        "cfg = MillConfig().replace(name='tiny', mill={'diameter_mm': 80.0, 'length_mm': 30.0, 'n_lifters': 4,"
        " 'lifter_height_mm': 5.0, 'speed_fraction': 0.8}, balls={'diameter_mm': 10.0, 'filling_J': 0.15},"
        " rock={'top_size_mm': 3.0, 'n_sizes': 2, 'filling_U': 0.3}, sim={'dt_fraction': 0.1,"
        " 'settle_time_s': 0.05, 'stabilization_time_s': 0.02, 'record_time_s': 0.03})\n"
        "d = mill_quantities(cfg)\n"
        "eng = build_engine(cfg, d)\n"
        "eng.drum_motion = drum_motion_fn(1e9, d.omega)\n"
        "eps = []\n"
        "for k in range(45):\n"
        "    if k == 28:\n"
        "        eng.drum_motion = drum_motion_fn(eng.t, d.omega)\n"
        "    eng.step(200)\n"
        "    if k == 36:\n"
        "        eng.flush_active()\n"
        "    eps.append(eng.pop_episodes())\n"
        "tot = eng.totals\n"
        "res = dict(x=np.array(eng.p.x), v=np.array(eng.p.v), w=np.array(eng.p.w), f=np.array(eng.f),"
        " tq=np.array(eng.tq), tot=np.array([tot.e_normal, tot.e_tangential, tot.e_rolling, tot.drum_work,"
        " tot.sliding_contact_steps, eng.torque_drum, eng.t]), by_kind=np.array(tot.by_kind_J),"
        " elastic=np.array([eng.elastic_energy()]))\n"
        "for key in eps[0]:\n"
        "    res['ep_' + key] = np.concatenate([e[key] for e in eps])\n"
        "np.savez(sys.argv[1], **res)\n")
    env = dict(os.environ, PYTHONPATH=str(root))
    subprocess.run([sys.executable, "-c", code, str(out)], env=env, cwd=str(root), check=True, timeout=600)


def test_same_trajectory_and_episodes_as_before_the_restructured_step_bit_for_bit(tmp_path):
    """The restructured step does the law's operations in the same order on the same contacts in the
    same order, so a settling and turning TINY run (with a flush of every contact in between) gives
    the trajectory, forces, energy totals, by_kind_J and episodes of REFERENCE_REV, bit for bit."""
    try:
        subprocess.run(["git", "-C", str(REPO), "cat-file", "-e", REFERENCE_REV + "^{commit}"], check=True,
                       capture_output=True)
        arch = subprocess.run(["git", "-C", str(REPO), "archive", REFERENCE_REV, "pygrind"], check=True,
                              capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"the repository's history (commit {REFERENCE_REV}) is not available")
    old = tmp_path / "old"
    old.mkdir()
    subprocess.run(["tar", "-x", "-C", str(old)], input=arch, check=True)
    _run_tiny(old, tmp_path / "old.npz")
    _run_tiny(REPO, tmp_path / "new.npz")
    a, b = np.load(tmp_path / "old.npz"), np.load(tmp_path / "new.npz")
    assert set(a.files) == set(b.files)
    assert len(a["ep_i"]) > 500 and a["ep_open_at_end"].any()
    for k in a.files:
        if k == "elastic":      # a diagnostic sum, computed in another order (rounding level)
            np.testing.assert_allclose(b[k], a[k], rtol=1e-12)
            continue
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert a[k].tobytes() == b[k].tobytes(), k
