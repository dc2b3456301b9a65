"""The shell cylinder (mill.shell_wall = 'cylinder'): LIGGGHTS' primitive wall has no local compute, so
the extractor rebuilds its contact rows from the atoms dump (pygrind.energy.extract.rebuild.cylinder_rows).
Checked here against the real LIGGGHTS: particles of every size touch the turning cylinder (and nothing
else); at every step LIGGGHTS stores each particle's wall force (`store_force`), evaluated at the
step's half-step velocities, which follow exactly from the dumped end-of-step velocities and that
force (velocity Verlet, `fix nve/sphere`; no rolling friction here, so the wall's torque is the
tangential force's). The rebuilt rows, fed those half-step velocities, give LIGGGHTS' force to
rounding: the geometry, the wall's velocity (W_t x r at the particle's centre,
pygrind.engine.deck.cylinder_wall_omega), the lever arm, the shear history and the engine frame's
column order are all LIGGGHTS' own."""
from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from conftest import tiny_config

from pygrind.energy.extract import LawTable, Particles, frame_kinematics
from pygrind.energy.extract.kinematics import CylinderWall, Kinematics
from pygrind.energy.extract.rebuild import cylinder_rows
from pygrind.engine.contact_deck import PAIR_STYLE, property_lines
from pygrind.engine.deck import cylinder_lines, cylinder_wall_omega
from pygrind.engine.dumpfiles import BinaryCustomParser, read_custom
from pygrind.engine.dumps import CYLINDER_MESH, atom_dump_columns, contact_dump_lines
from pygrind.engine.frame import WORLD_OF_ENGINE, to_engine, world_columns
from pygrind.geometry import DRUM_AXIS, GRAVITY_M_S2
from pygrind.quantities import mill_quantities

pytestmark = pytest.mark.liggghts

#: agreement of the rebuilt and LIGGGHTS' wall forces, relative to the size of the law's terms
#: (k_n delta + |C_n v_n| + k_t |s| + |C_t v_t|, which cancel where a contact begins or ends). The
#: overlaps here are as small as 1e-9 m and are rebuilt from positions of 0.1 m, so their relative
#: rounding reaches 1e-8 (measured: the forces agree to 2e-7 at most). 1e-6 keeps a margin of 5 and is
#: still 3e4 below the slightest model difference tried (the wall's speed at the contact point instead
#: of the centre differs by r/R ~ 3 %)
FORCE_RTOL = 1e-6
N_STEPS = 1000
#: a spring below mu |F_n| by at most this fraction of mu times the terms' size is on the Coulomb
#: limit (slid in the step) to the rounding of F_n
SLIP_RTOL = 1e-6


def _deck(cfg, d, placed, run_dir):
    """A still-free bed of a few particles touching the turning cylinder (engine frame), dumping every
    step: the atoms (binary, as the mill deck's atoms dump) and every particle's stored wall force."""
    g = d.geometry
    R, L = g.radius_m, g.length_m
    n_types = d.contacts.n_types
    diam = d.type_diameter()
    E = [cfg.balls.youngs_modulus_MPa * 1e6] + [cfg.rock.youngs_modulus_MPa * 1e6] * len(d.rock_sizes) + \
        [cfg.balls.youngs_modulus_MPa * 1e6]
    nu = [cfg.balls.poisson] + [cfg.rock.poisson] * len(d.rock_sizes) + [cfg.balls.poisson]
    lo, hi = to_engine([-R - 0.02, -0.02, -R - 0.02]), to_engine([R + 0.02, L + 0.02, R + 0.02])
    cyl, _ = cylinder_lines(d, d.omega, torque=True)
    lines = ["atom_style granular", "atom_modify map array", "boundary f f f", "newton off",
             "communicate single vel yes", "units si", "hard_particles yes",
             f"region dom block {lo[0]:.6g} {hi[0]:.6g} {lo[1]:.6g} {hi[1]:.6g} {lo[2]:.6g} {hi[2]:.6g} units box",
             f"create_box {n_types} dom", "neighbor 0.002 bin", "neigh_modify delay 0",
             *property_lines(d.contacts, np.array(E), np.array(nu)), PAIR_STYLE, "pair_coeff * *",
             f"timestep {d.dt:.10g}",
             f"fix gravi all gravity 9.81 vector {' '.join(f'{c:.6g}' for c in to_engine(GRAVITY_M_S2) / 9.81)}"]
    for k, (t, x, v, w) in enumerate(placed, start=1):
        xe, ve, we = to_engine(x), to_engine(v), to_engine(w)
        rho = {1: cfg.balls.density_g_cm3, 0: cfg.rock.density_g_cm3}[int(t == 1)] * 1000
        lines += [f"create_atoms {t} single {xe[0]:.12g} {xe[1]:.12g} {xe[2]:.12g} units box",
                  f"set atom {k} diameter {diam[t - 1]:.12g} density {rho:.8g}",
                  f"set atom {k} vx {ve[0]:.12g} vy {ve[1]:.12g} vz {ve[2]:.12g}",
                  f"set atom {k} omegax {we[0]:.12g} omegay {we[1]:.12g} omegaz {we[2]:.12g}"]
    eng, _ = atom_dump_columns(True, n_types - 1)
    forces = [f"variable wf{a} atom " + "+".join(f"f_force_cyl{t}[{i + 1}]" for t in range(1, n_types))
              for i, a in enumerate("xyz")]
    world_force = " ".join(f"v_wf{'xyz'[k]}" for k in WORLD_OF_ENGINE)   # engine z, x, y = world x, y, z
    lines += [*cyl, "fix integr all nve/sphere", *forces,
              f"dump atoms all custom 1 atoms.bin {' '.join(eng)}",
              f"dump forces all custom 1 forces.dump id {world_force}", "dump_modify forces sort id",
              'dump_modify forces format "%d %.17g %.17g %.17g"',
              f"run {N_STEPS}"]
    (run_dir / "in.cyl").write_text("\n".join(lines) + "\n")


def test_cylinder_rows_give_liggghts_wall_force(tmp_path, liggghts):
    cfg = tiny_config(contact={"rolling_friction": 0.0}, energy={"mode": "default"})
    d = mill_quantities(cfg)
    R = d.geometry.radius_m
    diam = d.type_diameter()
    rng = np.random.default_rng(7)
    placed = []
    for k, t in enumerate(range(1, len(diam) + 1)):        # every type, 20 deg apart on the lower shell
        a = math.radians(-140 + 20 * k)
        r = diam[t - 1] / 2
        x = np.array([(R - r) * math.cos(a), 0.03 + 0.02 * k, (R - r) * math.sin(a)])
        if k % 2:            # at rest on the turning wall: it slides
            v, w = rng.normal(0, 0.01, 3), rng.normal(0, 30, 3)
        else:                # turning with the drum: it sticks
            spin = d.omega * np.asarray(DRUM_AXIS)
            v, w = np.cross(spin, x) + rng.normal(0, 1e-4, 3), spin
        placed.append((t, x, v, w))
    _deck(cfg, d, placed, tmp_path)
    subprocess.run(["liggghts", "-in", "in.cyl", "-log", "log.cyl", "-screen", "screen.txt"], cwd=tmp_path,
                   check=True, timeout=120)
    eng, names = atom_dump_columns(True, len(diam))
    frames = BinaryCustomParser("atoms", len(eng)).feed((tmp_path / "atoms.bin").read_bytes())
    # the wall force in world order: world x, y, z = engine z, x, y
    stored = {fr.step: np.c_[fr.columns["v_wfz"], fr.columns["v_wfx"], fr.columns["v_wfy"]]
              for fr in read_custom(tmp_path / "forces.dump")}
    n = len(placed) + 1
    types = np.array([0] + [t for t, *_ in placed])
    mass = np.zeros(n)
    radius = np.zeros(n)
    for k, (t, *_) in enumerate(placed, start=1):
        radius[k] = diam[t - 1] / 2
        mass[k] = d.type_mass()[t - 1]
    parts = Particles(np.arange(1, n), types[1:], radius[1:], mass[1:], types, mass, radius)
    kin = frame_kinematics(frames, parts)
    laws = LawTable.build(d, d.dt, 1)
    spec = contact_dump_lines(cfg, d, d.dt, {"settle": 0, "rotate": N_STEPS})["spec"]
    cyl = CylinderWall.from_spec(spec["cylinder"], DRUM_AXIS)
    hist_cols = [[names.index(c) for c in cols] for cols in spec["cylinder"]["history_columns"]]
    g = np.asarray(GRAVITY_M_S2)
    checked, worst, slid, n_band = 0, 0.0, 0, 0
    for k, fr in enumerate(frames):
        if fr.step == 0:                                   # the run's set-up: no step was integrated
            continue
        f_s = stored[fr.step]                               # LIGGGHTS: wall force on each particle (id order)
        ids = fr.data[:, 0].astype(int)
        F = np.zeros((n, 3))
        F[ids] = f_s
        # the half-step state the force was evaluated at: v - dt/2 a, w - dt/2 T/I, T = (R - delta/2) e x F_t
        x = kin.x[k]
        r_vec = cyl.radial(x)
        rho = np.linalg.norm(r_vec, axis=1)
        e = np.where(rho[:, None] > 0, r_vec / np.maximum(rho, 1e-300)[:, None], 0.0)
        delta = radius + rho - R
        f_t = F - (F * e).sum(axis=1)[:, None] * e
        torque = (radius - 0.5 * np.maximum(delta, 0))[:, None] * np.cross(e, f_t)
        inertia = np.where(mass > 0, 0.4 * mass * radius ** 2, 1.0)
        v_half = kin.v[k] - 0.5 * d.dt * np.where(mass[:, None] > 0, F / np.maximum(mass, 1e-300)[:, None] + g, 0)
        w_half = kin.omega[k] - 0.5 * d.dt * torque / inertia[:, None]
        half = Kinematics(kin.steps[k:k + 1], kin.x[k:k + 1], v_half[None], w_half[None])
        history = np.zeros((n, 3))
        history[ids] = sum(fr.data[:, cols] for cols in hist_cols)
        rows, _ = cylinder_rows(half, history[None], parts, laws, cyl, d.type_wall, spec["wall_omega_rad_s"] *
                                np.asarray(DRUM_AXIS))
        touching = np.nonzero(np.linalg.norm(F, axis=1) > 0)[0]
        assert sorted(rows[:, 1].astype(int)) == sorted(touching.tolist()), fr.step
        if not len(rows):
            continue
        assert np.all(rows[:, 0] == CYLINDER_MESH)
        # a contact that slid in the step keeps the spring at the Coulomb limit, s = -F_t / k_t, and
        # LIGGGHTS applied -k_t s; the law re-evaluated from that history sits on the limit to rounding.
        # Errors are measured against the size of the law's terms (k_n delta, C_n v_n, k_t s, C_t v_t),
        # which cancel where a contact begins or ends
        law = laws.pair_index(types[rows[:, 1].astype(int)], d.type_wall)
        fn_mag = np.linalg.norm(rows[:, 2:5], axis=1)
        spring = laws.kt[law] * np.linalg.norm(rows[:, 8:11], axis=1)
        terms = 2 * laws.kn[law] * rows[:, 11] + fn_mag + spring + np.linalg.norm(rows[:, 5:8], axis=1)
        limit = laws.mu[law] * fn_mag
        on_limit = spring >= limit - SLIP_RTOL * laws.mu[law] * terms
        f_t = np.where(on_limit[:, None], -laws.kt[law][:, None] * rows[:, 8:11], rows[:, 5:8])
        want = F[rows[:, 1].astype(int)]
        rel = np.linalg.norm(rows[:, 2:5] + f_t - want, axis=1) / terms
        worst = max(worst, float(rel.max()))
        slid += int(on_limit.sum())
        n_band += int((on_limit & (spring < limit)).sum())
        checked += len(rows)
    assert checked > 3 * N_STEPS and 0.2 * checked < slid < 0.8 * checked    # sticking and sliding contacts
    assert worst < FORCE_RTOL, worst
    print(f'checked {checked} rows, {slid} on the Coulomb limit ({n_band} by the rounding band), worst difference '
          f'{worst:.3g} of the terms')


def test_cylinder_wall_omega_gives_the_drum_speed_at_the_contact():
    """W_t (R - r_t) = omega R: LIGGGHTS moves the wall at W_t times the centre's radius."""
    d = mill_quantities(tiny_config())
    R = d.geometry.radius_m
    r = d.type_diameter() / 2
    w = cylinder_wall_omega(d.omega, R, r)
    assert np.allclose(w * (R - r), d.omega * R, rtol=1e-14)
    assert world_columns("v") == ["vz", "vx", "vy"]


def test_frame_kinematics_table_and_history_at_rows():
    """frame_kinematics scatters each frame's rows by atom id (an absent atom stays zero) and reads the
    cylinder's shear history at the rows asked for: the bits of summing every atom's per-type columns
    (0 + h_1 + h_2 + ...) as the dump has them; a reused workspace gives the same as a fresh table."""
    from pygrind.energy.extract.kinematics import frame_kinematics
    from pygrind.engine.dumpfiles import LocalFrame
    rng = np.random.default_rng(2)
    n_ids, n_types = 9, 3
    parts = Particles(*(np.zeros(0),) * 4, np.zeros(n_ids, np.int64), np.ones(n_ids), np.ones(n_ids))
    groups = [[10 + 3 * t, 11 + 3 * t, 12 + 3 * t] for t in range(n_types)]
    frames = []
    for k in range(4):
        ids = rng.permutation(np.arange(1, n_ids))[: n_ids - 1 - (k == 2)]     # frame 2 lacks an atom
        data = rng.standard_normal((len(ids), 10 + 3 * n_types))
        data[:, 0] = ids
        data[rng.random(data.shape) < 0.3] = -0.0
        frames.append(LocalFrame(10 * k, data))
    workspace = {}
    frame_kinematics(frames, parts, groups, workspace)           # fills the workspace once
    kin = frame_kinematics(frames, parts, groups, workspace)
    fresh = frame_kinematics(frames, parts, groups)
    want_x = np.zeros((4, n_ids, 3))
    want_h = np.zeros((4, n_ids, 3))
    for k, f in enumerate(frames):
        ids = f.data[:, 0].astype(np.int64)
        want_x[k, ids] = f.data[:, 1:4]
        want_h[k, ids] = sum(f.data[:, cols] for cols in groups)
    for got in (kin, fresh):
        assert got.x.tobytes() == want_x.tobytes() and got.x.flags["C_CONTIGUOUS"]
        assert got.history.tobytes() == want_h.tobytes()
    frame, ids = np.array([2, 0, 2, 3]), np.array([5, 1, 8, 8])
    assert kin.history_at(frame, ids).tobytes() == want_h[frame, ids].tobytes()
