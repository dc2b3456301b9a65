"""Extractor without the engine: synthetic dumps of LIGGGHTS' own time stepping (velocity Verlet with
the hooke/stiffness absolute-damping law), streaming from files and FIFOs, truncation, the run
folder entry point and the `pygrind energy` CLI."""
from __future__ import annotations

import argparse
import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from pygrind.cli.energy import register
from pygrind.config import MillConfig, dump_toml
from pygrind.energy.analysis import energy_spectrum, particle_mean_energy, summary
from pygrind.energy.extract import EventBuffer, Particles, extract_run, extract_streams
from pygrind.energy.reconstruct import (Law, discrete_end, hermite_peak, interval_energy, interval_form,
                                        interval_form_discrete, spring_steps)
from pygrind.energy.store import load_energy
from pygrind.engine.dumps import contact_dump_lines
from pygrind.quantities import mill_quantities

#: the synthetic dump streams below have no atoms dump, which the shell cylinder's rows need: the
#: faceted shell's deck (mill.shell_wall = 'facets'), whose wall rows all come from the wall dump
CFG = MillConfig().replace(mill={"shell_wall": "facets"})
D = mill_quantities(CFG)
CT = D.contacts


def leapfrog_contact(m, kn, cn, v0, dt, n_pre=3):
    """LIGGGHTS' stepping of a free normal contact: returns per-step (step, delta, u_full) while in
    contact, and the kinetic energy lost ½ m (v0² - v_out²)."""
    d = -v0 * dt * (n_pre + 0.37)    # start a little apart
    w = v0                            # half-step speed
    rows = []
    step = 0
    F = 0.0
    while True:
        step += 1
        w = w - dt * F / m            # kick (both halves of the previous/this step's force)
        d = d + dt * w                # drift
        F = kn * d + cn * w if d > 0 else 0.0
        u = w - 0.5 * dt * F / m      # full-step speed the dump shows
        if d > 0:
            rows.append((step, d, u))
        elif rows:
            break
    return rows, 0.5 * m * (v0 ** 2 - w ** 2)


def frames_text(rows_by_step, n_steps, every, kind="pair", ids=(1, 2)):
    """dump local text (12 columns of pygrind.engine.dumps) for a normal contact along z."""
    out = []
    for s in range(0, n_steps + 1, every):
        out.append(f"ITEM: TIMESTEP\n{s}\nITEM: NUMBER OF ENTRIES\n")
        r = rows_by_step.get(s)
        out.append(f"{0 if r is None else 1}\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\nITEM: ENTRIES "
                   + " ".join(f"c_x[{k}]" for k in range(1, 13)) + " \n")
        if r is not None:
            F, d = r
            a, b = (0, ids[1]) if kind == "wall" else ids
            out.append(f"{a} {b} 0 0 {F:.6g} 0 0 0 0 0 0 {d:.6g} \n")
    return "".join(out)


def write_initial(path, types, radii, masses):
    lines = ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ATOMS", str(len(types)), "ITEM: BOX BOUNDS ff ff ff",
             "0 1", "0 1", "0 1", "ITEM: ATOMS id type radius mass x y z vx vy vz"]
    for k, (t, r, m) in enumerate(zip(types, radii, masses)):
        lines.append(f"{k + 1} {t} {r:.8g} {m:.8g} 0 0 0 0 0 0")
    Path(path).write_text("\n".join(lines) + "\n")


def _parts(tmp_path, types=(2, 2)):
    diam, mass = D.type_diameter(), D.type_mass()
    p = tmp_path / "initial.dump"
    write_initial(p, types, [diam[t - 1] / 2 for t in types], [mass[t - 1] for t in types])
    return Particles.from_dump(p)


def _spec(every, last_step, wall=False):
    e = contact_dump_lines(CFG, D, D.dt, {"settle": 0, "rotate": last_step}, every=every, fifo=False, wall=wall,
                           pair_layout="full")   # the synthetic rows below are of the full layout
    return e["spec"]


# ---------------------------------------------------------------------------------------------
# reconstruction primitives
# ---------------------------------------------------------------------------------------------

def test_interval_form_exact_for_free_oscillator():
    law = Law(kn=CT.kn[1, 1], cn=CT.cn[1, 1], m_star=CT.m_star[1, 1])
    a, w = law.decay_rate, law.omega_d
    h = 7 * D.dt
    t = np.linspace(0, h, 20001)
    x = np.exp(-a * t) * np.sin(w * t) / w
    v = np.exp(-a * t) * (np.cos(w * t) - a / w * np.sin(w * t))
    exact = np.trapezoid(v ** 2, t)
    d = [x[0]], [v[0]], [x[-1]], [v[-1]]
    got = interval_energy(interval_form(law, h), 1.0, *(np.array(z) for z in d))[0]
    assert got == pytest.approx(exact, rel=1e-6)
    # a constant load (gravity) is in the span too: x + g/k
    got2 = interval_energy(interval_form(law, h), 1.0, np.array([x[0] + 1e-6]), np.array([v[0]]),
                           np.array([x[-1] + 1e-6]), np.array([v[-1]]))[0]
    assert got2 == pytest.approx(exact, rel=1e-6)


def test_interval_energy_has_the_bits_of_the_einsum_form():
    """interval_energy writes the quadratic form out term by term: the same bits as the einsum it
    replaced, for one Q, a Q per interval and a Q table indexed per interval (`law`)."""
    rng = np.random.default_rng(11)
    laws = [Law(kn=CT.kn[i, j], cn=CT.cn[i, j], m_star=CT.m_star[i, j]) for i, j in ((1, 1), (1, 0), (0, 0))]
    table = np.stack([interval_form_discrete(law, D.dt, 10) for law in laws])
    for n in (1, 7, 3000):
        law = rng.integers(0, len(laws), n)
        d = [rng.standard_normal(n) * 10.0 ** rng.integers(-9, 2, n) for _ in range(4)]
        d[0][:1] = -0.0
        cn = rng.random(n)
        stacked = np.stack(d, axis=-1)
        for Q, kw in ((table[0], {}), (table[law], {}), (table, {"law": law})):
            want = cn * (np.einsum("ni,ij,nj->n", stacked, Q, stacked) if Q.ndim == 2 else
                         np.einsum("ni,nij,nj->n", stacked, table[law], stacked))
            got = interval_energy(Q, cn, *d, **kw)
            assert got.tobytes() == want.tobytes()


def _spring_steps_by_rows(x, v, k, c, m, dt, nsteps, backward):
    """spring_steps as it was written on (n, 3) rows with (n, 1) constants (the reference for its bits)."""
    x, v = np.array(x, float, ndmin=2), np.array(v, float, ndmin=2)
    k, c, m = (np.asarray(q, float)[:, None] for q in (k, c, m))
    w = (v + dt * k * x / (2 * m)) / (1 - c * dt / (2 * m))
    E = np.zeros(len(x))
    xk, wk = x.copy(), w.copy()
    for step in range(int(np.max(nsteps, initial=0))):
        on = (step < nsteps)[:, None]
        if backward:
            xp = xk - dt * wk
            wp = (wk + dt * k * xp / m) / (1 - c * dt / m)
            e = (c * wp * 0.5 * (wp + wk)).sum(axis=1) * dt
        else:
            wn = wk - dt * (k * xk + c * wk) / m
            xp = xk + dt * wn
            wn2 = wn - dt * (k * xp + c * wn) / m
            e = (c * wn * 0.5 * (wn + wn2)).sum(axis=1) * dt
            wp = wn
        E += np.where(on[:, 0], e, 0.0)
        xk = np.where(on, xp, xk)
        wk = np.where(on, wp, wk)
    return E, xk


@pytest.mark.parametrize("backward", [True, False])
def test_spring_steps_keep_the_bits_of_the_row_form(backward):
    """spring_steps runs component-major: the same bits as the (n, 3) form, energies and end points."""
    rng = np.random.default_rng(5)
    n = 500
    x, v = rng.standard_normal((n, 3)) * 1e-5, rng.standard_normal((n, 3)) * 1e-2
    x[0] = -0.0
    k, c, m = CT.kt[1, 1] * rng.uniform(0.5, 2, n), CT.ct[1, 1] * rng.uniform(0.5, 2, n), \
        CT.m_star[1, 1] * rng.uniform(0.5, 2, n)
    nsteps = rng.integers(0, 12, n)
    got = spring_steps(x, v, k, c, m, D.dt, nsteps, backward)
    want = _spring_steps_by_rows(x, v, k, c, m, D.dt, nsteps, backward)
    assert got[0].tobytes() == want[0].tobytes() and got[1].tobytes() == want[1].tobytes()
    assert got[1].flags["C_CONTIGUOUS"]


@pytest.mark.parametrize("pair", [(1, 1), (1, 0), (1, -1)])
@pytest.mark.parametrize("k", [1, 5, 10])
def test_discrete_form_and_ends_reproduce_leapfrog(pair, k):
    i, j = pair
    m, kn, cn = CT.m_star[i, j], CT.kn[i, j], CT.cn[i, j]
    dt = D.dt
    rows, ke_lost = leapfrog_contact(m, kn, cn, 1.3, dt)
    st = np.array([r[0] for r in rows])
    dl = np.array([r[1] for r in rows])
    u = np.array([r[2] for r in rows])
    # samples every k steps; the first/last contact steps are generally not sampled
    sel = np.nonzero(st % k == 0)[0]
    f, l = sel[0], sel[-1]
    from pygrind.energy.reconstruct import step_dissipation
    law = Law(kn, cn, m)
    Q = interval_form_discrete(law, dt, k)
    e = interval_energy(Q, cn, dl[sel[:-1]], u[sel[:-1]], dl[sel[1:]], u[sel[1:]]).sum()
    e += step_dissipation(dl[f], u[f], kn, cn, m, dt)
    nb, eb, w_touch, _ = discrete_end(dl[f:f + 1], u[f:f + 1], kn, cn, m, dt, k + 1, backward=True)
    nf, ef, _, _ = discrete_end(dl[l:l + 1], u[l:l + 1], kn, cn, m, dt, k + 1, backward=False)
    assert nb[0] == f and nf[0] == len(st) - 1 - l      # the unsampled contact steps at both ends
    assert w_touch[0] == pytest.approx(1.3, rel=1e-9)   # the approach speed is recovered exactly
    # (the spring's discrete boundary work, < 0.3 %, is not damping)
    assert (e + eb[0] + ef[0]) == pytest.approx(ke_lost, rel=3e-3)


def _verlet_spring(x0, w0, m, k, c, dt, n):
    """Reference: LIGGGHTS' velocity Verlet on m x'' = -k x - c w, as a plain loop. At step i the
    force uses the position x_i and the half-step velocity w_i; the dumped full-step velocity is
    v_i = w_i + dt F_i / 2m; the damping force of step i works over the drift (w_i + w_{i+1}) dt / 2.
    Returns the samples (x_i, v_i) and each step's damping work."""
    xs, vs, D = [], [], []
    x, w = x0, w0
    for _ in range(n):
        F = -k * x - c * w
        w_next = w + dt * F / m
        xs.append(x)
        vs.append(w + 0.5 * dt * F / m)
        D.append(c * w * 0.5 * (w + w_next) * dt)
        w = w_next
        x = x + dt * w
    return np.array(xs), np.array(vs), np.array(D)


@pytest.mark.parametrize("c", [0.5, 20.0])          # under- and overdamped (tangential stick can be)
def test_spring_steps_and_hermite_peak(c):
    m, k, dt = 1e-3, 1e4, 1e-5
    xs, vs, D = _verlet_spring(0.0, 0.7, m, k, c, dt, 40)      # touch at step 0: x = 0
    j, n = 12, 9
    # forward from sample j over n steps: the work of steps j+1 .. j+n and the state there
    E, x_end = spring_steps(np.array([[xs[j], 0, 0]]), np.array([[vs[j], 0, 0]]), np.array([k]), np.array([c]),
                            np.array([m]), dt, np.array([n]), backward=False)
    assert E[0] == pytest.approx(D[j + 1:j + n + 1].sum(), rel=1e-9)
    assert x_end[0, 0] == pytest.approx(xs[j + n], rel=1e-9)
    # backward from sample j over j steps: the work of steps 0 .. j-1, back to x = 0 at the touch
    Eb, x0 = spring_steps(np.array([[xs[j], 0, 0]]), np.array([[vs[j], 0, 0]]), np.array([k]), np.array([c]),
                          np.array([m]), dt, np.array([j]), backward=True)
    assert Eb[0] == pytest.approx(D[:j].sum(), rel=1e-9)
    assert abs(x0[0, 0] - xs[0]) < 1e-9 * abs(xs[j])
    # peak of a parabola-like arc between two samples
    h = 1.0
    pk = hermite_peak(np.array([0.0]), np.array([1.0]), np.array([0.0]), np.array([-1.0]), h)
    assert pk[0] == pytest.approx(0.25)


# ---------------------------------------------------------------------------------------------
# stream extraction from synthetic dumps
# ---------------------------------------------------------------------------------------------

def _pair_run(tmp_path, every, v0=1.0, cut_bytes=None, types=(2, 2)):
    i, j = types[0] - 1, types[1] - 1
    m, kn, cn = CT.m_star[i, j], CT.kn[i, j], CT.cn[i, j]
    rows, ke = leapfrog_contact(m, kn, cn, v0, D.dt)
    by_step = {s: (kn * d + cn * u, d) for s, d, u in rows}
    n = rows[-1][0] + 4 * every
    txt = frames_text(by_step, n, every).encode()
    if cut_bytes:
        txt = txt[:cut_bytes]
    p = tmp_path / f"pair{every}.dump"
    p.write_bytes(txt)
    return p, ke, n, rows


@pytest.mark.parametrize("every", [1, 5, 12])
def test_stream_extraction_binary(tmp_path, every):
    parts = _parts(tmp_path)
    p, ke, n, rows = _pair_run(tmp_path, every, v0=2.0)
    res = extract_streams({"contacts_pair": p}, _spec(every, n), CFG, parts, None, D)
    ev = res.events
    assert res.complete and res.truncated_frames == 0
    assert len(ev["particle_id"]) == 2 and set(ev["particle_id"]) == {1, 2}
    assert ev["e_normal_J"][0] == pytest.approx(ke, rel=2e-3)
    assert ev["v_impact_m_s"][0] == pytest.approx(2.0, rel=1e-4)
    assert ev["t_start_s"][0] == pytest.approx((rows[0][0] - 0.5) * D.dt, abs=0.6 * D.dt)
    assert ev["t_end_s"][0] == pytest.approx((rows[-1][0] + 0.5) * D.dt, abs=0.6 * D.dt)
    assert not ev["open_at_end"].any()
    assert np.allclose(ev["energy_J"], 0.5 * ev["e_normal_J"])


def test_truncated_stream_keeps_complete_frames_and_flags_open(tmp_path):
    parts = _parts(tmp_path)
    p, ke, n, rows = _pair_run(tmp_path, 1)
    raw = p.read_bytes()
    # cut in the middle of the contact: frame of the 10th contact step is incomplete
    s_cut = rows[10][0]
    pos = raw.index(f"ITEM: TIMESTEP\n{s_cut}\n".encode()) + 60
    p.write_bytes(raw[:pos])
    res = extract_streams({"contacts_pair": p}, _spec(1, n), CFG, parts, None, D)
    assert not res.complete and res.truncated_frames == 1
    assert res.last_step == s_cut - 1
    ev = res.events
    assert len(ev["particle_id"]) == 2 and ev["open_at_end"].all()
    assert ev["t_end_s"][0] == pytest.approx((s_cut - 1) * D.dt)
    assert 0 < ev["e_normal_J"][0] < ke


def test_two_fifos_do_not_block_each_other(tmp_path):
    """The writer fills the wall FIFO first, then the pair FIFO (a reader that waited for the pair
    stream first would deadlock once the wall FIFO's pipe buffer is full)."""
    parts = _parts(tmp_path, types=(2, 2))
    every = 5
    i = 1
    m, kn, cn = CT.m_star[i, i], CT.kn[i, i], CT.cn[i, i]
    rows, ke = leapfrog_contact(m, kn, cn, 1.0, D.dt)
    n = 200_000          # many empty frames: > 64 kB per stream
    pair_txt = frames_text({s: (kn * d + cn * u, d) for s, d, u in rows}, n, every).encode()
    mw, knw, cnw = CT.m_star[i, -1], CT.kn[i, -1], CT.cn[i, -1]
    rows_w, ke_w = leapfrog_contact(mw, knw, cnw, 1.0, D.dt)
    wall_txt = frames_text({s + 1000: (knw * d + cnw * u, d) for s, d, u in rows_w}, n, every, kind="wall").encode()
    assert len(wall_txt) > 1 << 17
    fp, fw = tmp_path / "p.fifo", tmp_path / "w.fifo"
    os.mkfifo(fp)
    os.mkfifo(fw)

    def writer():
        # open both like LIGGGHTS does (at dump definition), then write all of wall, then pair
        with open(fp, "wb") as a, open(fw, "wb") as b:
            b.write(wall_txt)
            b.flush()
            a.write(pair_txt)

    th = threading.Thread(target=writer, daemon=True)
    th.start()
    res = extract_streams({"contacts_pair": fp, "contacts_wall": fw}, _spec(every, n, wall=True), CFG, parts,
                          None, D)
    th.join(timeout=30)
    assert not th.is_alive()
    ev = res.events
    assert res.complete
    kinds = sorted(ev["partner_kind"])
    assert kinds == [0, 0, 2]
    w = ev["partner_kind"] == 2
    assert ev["e_normal_J"][w][0] == pytest.approx(ke_w, rel=2e-3)
    assert np.all(np.diff(ev["t_start_s"]) >= 0)          # time-ordered across both streams


def test_event_buffer_orders_and_bounds_memory():
    buf = EventBuffer(None, max_rows=50)
    rng = np.random.default_rng(0)
    t_open = 0.0
    for b in range(40):
        t = np.sort(rng.uniform(b, b + 2, 10))
        buf.add({"particle_id": np.arange(10), "t_start_s": t})
        t_open = b + 1.0          # an open contact started at t_open
        buf.flush(t_open, force=False)
        assert buf.n <= 50 + 10
    buf.flush(np.inf, force=True)
    t_all = np.concatenate([k["t_start_s"] for k in buf.kept])
    assert len(t_all) == 400
    assert buf.out_of_order == bool(np.any(np.diff(t_all) < 0))


#: the particles the events of _events name (ids 1-49): a reader checks every event's particle
_PARTICLES = {"id": np.arange(1, 50), "type": np.ones(49), "kind": np.ones(49), "size_class": np.zeros(49),
              "diameter_m": np.ones(49), "mass_kg": np.ones(49)}


def _events(t, rng):
    n = len(t)
    return {"particle_id": rng.integers(1, 50, n), "partner_id": rng.integers(1, 50, n),
            "partner_kind": np.zeros(n, np.int8), "t_start_s": t, "t_end_s": t + 1e-3,
            "e_normal_J": rng.random(n), "e_tangential_J": rng.random(n), "share": np.ones(n),
            "energy_J": rng.random(n), "energy_J_per_kg": rng.random(n), "v_impact_m_s": rng.random(n),
            "delta_max_m": rng.random(n), "stabilized": np.ones(n, bool)}


@pytest.mark.parametrize("chunk", [7, 64, 100000])
@pytest.mark.parametrize("where", ["inside", "before_all", "empty_table"])
def test_merge_late_events_keeps_the_table_time_ordered(tmp_path, chunk, where):
    from pygrind.energy.store import EVENT_COLUMNS, EnergyWriter, merge_late_events
    rng = np.random.default_rng(3)
    w = EnergyWriter(tmp_path / "energy.h5", _PARTICLES, {})
    blocks = [] if where == "empty_table" else [_events(np.sort(rng.uniform(k, k + 1, 40)), rng) for k in range(5)]
    for bl in blocks:
        w.append(bl)
    lo = -1.0 if where == "before_all" else 0.5
    late = _events(rng.uniform(lo, 4.0, 23), rng)          # any order, some ties below
    late["t_start_s"][:3] = blocks[2]["t_start_s"][5] if blocks else 1.0
    assert merge_late_events(w.f, late, chunk=chunk) == 23
    w.n_events += 23         # (EnergyWriter.merge_late does this, with the default chunk)
    path = w.close()
    allr = {c: np.concatenate([bl[c] for bl in blocks] + [late[c]]) for c in EVENT_COLUMNS}
    order = np.argsort(allr["t_start_s"], kind="stable")
    got = load_energy(path).events
    assert len(got) == len(order)
    assert np.all(np.diff(got["t_start_s"].to_numpy()) >= 0)
    for c in ("t_start_s", "energy_J", "particle_id"):
        # the same multiset of rows: compare sorted by (t_start, energy) to be tie-order independent
        key = np.lexsort((allr["energy_J"], allr["t_start_s"]))
        gk = np.lexsort((got["energy_J"].to_numpy(), got["t_start_s"].to_numpy()))
        assert np.array_equal(got[c].to_numpy()[gk], np.asarray(allr[c])[key])


def test_event_buffer_sets_late_events_aside_and_merges_them(tmp_path):
    from pygrind.energy.store import EnergyWriter
    rng = np.random.default_rng(1)
    w = EnergyWriter(tmp_path / "energy.h5", _PARTICLES, {})
    buf = EventBuffer(w, max_rows=50)
    sent = []
    for b in range(40):
        ev = _events(np.sort(rng.uniform(b, b + 2, 10)), rng)
        if b % 7 == 6:               # a long contact closes: its start is far back
            ev["t_start_s"][0] = b - 5.5
            ev = {c: v[np.argsort(ev["t_start_s"], kind="stable")] for c, v in ev.items()}
        sent.append(ev["t_start_s"])
        buf.add(ev)
        buf.flush(b + 1.0)            # an open contact started at b + 1
        assert buf.n <= 50 + 10
    buf.flush(np.inf, force=True)
    assert buf.n_late > 0 and buf.merge_late() == buf.n_late
    assert w.n_events == 400
    got = load_energy(w.close()).events["t_start_s"].to_numpy()
    assert len(got) == 400 and np.array_equal(got, np.sort(np.concatenate(sent)))


# ---------------------------------------------------------------------------------------------
# run folder, energy.h5, CLI
# ---------------------------------------------------------------------------------------------

def _run_folder(tmp_path, cfg=CFG):
    rd = tmp_path / "run"
    (rd / "post").mkdir(parents=True)
    e = contact_dump_lines(cfg, D, D.dt, {"settle": 0, "rotate": 0}, every=5, fifo=False, wall=False, kinematics=False)
    i = 1
    m, kn, cn = CT.m_star[i, i], CT.kn[i, i], CT.cn[i, i]
    # several collisions of the same pair at 1, 2, 4 m/s, the first before stabilization
    by_step, ke = {}, []
    s0 = 0
    for v in (1.0, 2.0, 4.0, 0.5):
        rows, k = leapfrog_contact(m, kn, cn, v, D.dt)
        by_step.update({s + s0: (kn * d + cn * u, d) for s, d, u in rows})
        ke.append(k)
        s0 += 400
    n = s0
    (rd / e["files"]["contacts_pair"]).write_text(frames_text(by_step, n, 5))
    spec = dict(e["spec"])
    spec["last_step"] = n
    spec["t_stabilization_s"] = 300 * D.dt
    spec["t_record_end_s"] = n * D.dt
    (rd / "deck_columns.json").write_text(json.dumps({"energy": spec}))
    (rd / "config.toml").write_text(dump_toml(cfg))
    diam, mass = D.type_diameter(), D.type_mass()
    write_initial(rd / "post" / "initial.dump", (2, 2, 1), [diam[1] / 2, diam[1] / 2, diam[0] / 2],
                  [mass[1], mass[1], mass[0]])
    return rd, ke


def test_extract_run_writes_energy_h5(tmp_path):
    rd, ke = _run_folder(tmp_path)
    res = extract_run(rd)
    assert res.complete and (rd / "energy.h5").exists() and not (rd / "energy.h5.part").exists()
    data = load_energy(rd, require_complete=True)
    a = data.attrs
    for k in ("engine", "mode", "config_toml", "t_stabilization_s", "t_record_start_s", "t_record_end_s",
              "dt_s", "sample_every_steps", "n_frames", "truncated_frames", "complete", "units"):
        assert k in a
    assert a["engine"] == "liggghts" and a["sample_every_steps"] == 5 and a["truncated_frames"] == 0
    assert len(data.particles) == 3 and list(data.particles["kind"]) == [0, 0, 1]
    ev = data.events
    assert len(ev) == 8 and np.all(np.diff(ev["t_start_s"]) >= 0)
    e_contact = ev["e_normal_J"].to_numpy()[::2]
    np.testing.assert_allclose(e_contact, ke, rtol=3e-3)
    assert list(ev["stabilized"]) == [False] * 2 + [True] * 6
    # CLI: summary and figures
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    register(sub)
    args = ap.parse_args(["energy", str(rd)])
    assert args.func(args) == 0
    assert (rd / "figures" / "energy_spectrum.png").stat().st_size > 1000
    assert (rd / "figures" / "particle_mean_energy.png").stat().st_size > 1000
    s = json.loads((rd / "figures" / "energy_summary.json").read_text())
    assert s["n_events_recorded"] == 6 and s["by_partner"]["rock"]["n_events"] == 6


def test_analysis_numbers(tmp_path):
    rd, ke = _run_folder(tmp_path)
    extract_run(rd)
    data = load_energy(rd)
    sp = energy_spectrum(data, size_class=0)
    dur = data.attrs["t_record_end_s"] - data.attrs["t_record_start_s"]
    assert sp.counts.sum() == 6
    assert sp.frequency_per_particle_s.sum() == pytest.approx(6 / (2 * dur))
    pm = particle_mean_energy(data)
    m_rock = D.rock_masses[0]
    assert pm.loc[1, "mean_J_per_kg"] == pytest.approx(np.mean(ke[1:]) * 0.5 / m_rock, rel=3e-3)
    s = summary(data)
    assert s["by_partner"]["rock"]["p50_J_per_kg"] == pytest.approx(np.median(ke[1:]) * 0.5 / m_rock, rel=3e-3)
    with pytest.raises(ValueError, match="size_class = 3"):
        energy_spectrum(data, size_class=3)


def test_missing_pieces_are_named(tmp_path):
    from pygrind.energy.extract import ExtractError
    with pytest.raises(ExtractError, match="deck_columns.json does not exist"):
        extract_run(tmp_path)
    (tmp_path / "deck_columns.json").write_text(json.dumps({"energy": {}}))
    with pytest.raises(ExtractError, match="energy.mode = 'off'"):
        extract_run(tmp_path)


def test_reader_pieces_follow_the_wanted_size(tmp_path):
    """Each dump is read in pieces of its own size (chunk_bytes: CHUNK_FRAMES frames), so that a dump
    of small frames does not run ahead of one of large frames by many frames per piece."""
    import queue

    from pygrind.energy.extract import CHUNK_FRAMES, MIN_READ_BYTES, READ_BYTES, _reader, chunk_bytes
    f = tmp_path / "d.dump"
    f.write_bytes(bytes(range(256)) * 1000)
    q = queue.Queue()
    _reader(f, "pair", q, threading.Event(), {"pair": 70000})
    items = []
    while True:
        role, b = q.get()
        if b is None:
            break
        items.append(b)
    assert b"".join(items) == f.read_bytes() and [len(b) for b in items[:-1]] == [70000] * (len(items) - 1)
    assert chunk_bytes(15e3) == CHUNK_FRAMES * 15000 and chunk_bytes(1.0) == MIN_READ_BYTES
    assert chunk_bytes(1e9) == READ_BYTES


def test_dump_spec_types_the_deck_columns_entry():
    """DumpSpec reads the spec contact_dump_lines writes, with the old run folders' defaults, and
    names a missing required key."""
    from pygrind.energy.extract import DumpSpec, ExtractError
    raw = _spec(5, 1000, wall=True)
    spec = DumpSpec.from_dict(raw)
    assert (spec.every, spec.dt_s, spec.last_step, spec.pair_layout) == (5, raw["dt_s"], 1000, "full")
    assert spec.gravity_m_s2 == tuple(raw["gravity_m_s2"]) and spec.shell == raw["shell"]
    np.testing.assert_array_equal(spec.wall_omega_vector, raw["wall_omega_rad_s"] * np.asarray(raw["wall_axis"]))
    assert spec.n_columns_of("contacts_wall") == 12 and spec.atom_column("vx") == raw["columns"]["atoms"].index("vx")
    assert spec.atom_column("no such column") is None
    old = DumpSpec.from_dict({"every": 2, "dt_s": 1e-6, "t_stabilization_s": 0.0})
    assert (old.first_step, old.gravity_m_s2, old.rotation, old.last_step) == (0, None, True, None)
    assert not old.short_pairs and not np.any(old.wall_omega_vector)
    with pytest.raises(ExtractError, match="lacks dt_s"):
        DumpSpec.from_dict({"every": 2, "t_stabilization_s": 0.0})
