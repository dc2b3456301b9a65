"""Same contact law as LIGGGHTS: two-body impacts run in both engines from identical states must agree.

Each case runs LIGGGHTS (hooke/stiffness + tangential history + rolling cdt, absolute damping, the
property tables pygrind's deck writes) and the reference DEM for the same number of steps of the same dt,
and compares the final positions, velocities and spins.  Covers normal spring-dashpot, the tangential
spring with Coulomb sliding, CDT rolling friction and the wall branch (a primitive plane in LIGGGHTS,
the analytic drum's end cap y = 0 here).  Needs LIGGGHTS (conftest.require_liggghts).
"""
import math
import subprocess

import numpy as np
import pytest
from conftest import TINY_PROFILE, require_liggghts

from pygrind.config import MillConfig
from pygrind.engine.contact_deck import PAIR_STYLE, WALL_MODEL, WALL_MODEL_KEYWORDS, property_lines
from pygrind.geometry import DrumGeometry
from pygrind.quantities import mill_quantities
from pygrind.refdem.engine import Particles, RefDEM
from pygrind.refdem.walls import AnalyticDrum

pytestmark = pytest.mark.liggghts


@pytest.fixture(autouse=True)
def _engine():
    require_liggghts()

CFG = MillConfig()
N_STEPS = 600


def _deck(d, atoms, wall: bool, dump: str) -> str:
    tb = d.contacts
    n = tb.n_types
    E = [CFG.balls.youngs_modulus_MPa * 1e6] + [CFG.rock.youngs_modulus_MPa * 1e6] * (n - 2) + \
        [CFG.balls.youngs_modulus_MPa * 1e6]
    nu = [CFG.balls.poisson] + [CFG.rock.poisson] * (n - 2) + [CFG.balls.poisson]
    lines = ["atom_style granular", "atom_modify map array", "boundary f f f", "newton off",
             "communicate single vel yes", "units si", "hard_particles yes",
             "region domain block -0.06 0.06 -0.01 0.11 -0.06 0.06 units box", f"create_box {n} domain",
             "neighbor 0.002 bin", "neigh_modify delay 0",
             *property_lines(tb, np.array(E), np.array(nu)), PAIR_STYLE, "pair_coeff * *",
             f"timestep {d.dt:.17g}"]
    if wall:
        lines.append(f"fix plane all wall/gran {WALL_MODEL} primitive type {n} yplane 0.0 {WALL_MODEL_KEYWORDS}")
    for k, a in enumerate(atoms, start=1):
        lines.append(f"create_atoms 1 single {a['x'][0]:.17g} {a['x'][1]:.17g} {a['x'][2]:.17g} units box")
        lines.append(f"set atom {k} type {a['type']} diameter {2 * a['r']:.17g} density {a['rho']:.17g} "
                     f"vx {a['v'][0]:.17g} vy {a['v'][1]:.17g} vz {a['v'][2]:.17g} "
                     f"omegax {a['w'][0]:.17g} omegay {a['w'][1]:.17g} omegaz {a['w'][2]:.17g}")
    lines += ["fix integr all nve/sphere", "thermo 100000", f"run {N_STEPS}",
              f"write_dump all custom {dump} id x y z vx vy vz omegax omegay omegaz modify sort id "
              f"format \"%d{' %.17g' * 9}\""]
    return "\n".join(lines) + "\n"


def _run_liggghts(tmp_path, d, atoms, wall):
    deck = tmp_path / "in.impact"
    deck.write_text(_deck(d, atoms, wall, "final.dump"))
    cmd = TINY_PROFILE.command(deck.name, "log.impact", serial=True) + ["-echo", "none"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    rows = (tmp_path / "final.dump").read_text().splitlines()[9:]
    return np.array([[float(v) for v in row.split()] for row in rows])[:, 1:]


def _run_refdem(d, atoms, wall):
    rho = np.array([a["rho"] for a in atoms])
    r = np.array([a["r"] for a in atoms])
    p = Particles.make([a["x"] for a in atoms], r, rho * 4.0 / 3.0 * math.pi * r ** 3,
                       [a["type"] for a in atoms], v=[a["v"] for a in atoms], w=[a["w"] for a in atoms])
    drum = AnalyticDrum(DrumGeometry.from_config(CFG)) if wall else None
    e = RefDEM(p, d.contacts, d.dt, drum=drum, gravity=(0, 0, 0))
    e.step(N_STEPS)
    assert e.totals.e_normal > 0
    return np.hstack([p.x, p.v, p.w]), e


CASES = {
    "rock-rock oblique, spin": (False, lambda d: [
        dict(type=2, r=d.rock_sizes[0] / 2, rho=d.rho_rock, x=[-d.rock_sizes[0] / 2 - 2e-5, 0.05, 1e-3],
             v=[0.8, 0.1, 0.6], w=[0, 40.0, -10.0]),
        dict(type=2, r=d.rock_sizes[0] / 2, rho=d.rho_rock, x=[d.rock_sizes[0] / 2 + 2e-5, 0.05, -1e-3],
             v=[-0.8, 0.0, -0.6], w=[5.0, 0, 0])]),
    "ball-rock grazing": (False, lambda d: [
        dict(type=1, r=d.d_ball / 2, rho=d.rho_ball, x=[-d.d_ball / 2 - 3e-5, 0.05, 0.004],
             v=[1.0, 0, 0.0], w=[0, 0, 0]),
        dict(type=4, r=d.rock_sizes[2] / 2, rho=d.rho_rock, x=[d.rock_sizes[2] / 2 + 3e-5, 0.05, -0.002],
             v=[-1.0, 0, 0.2], w=[0, 0, 30.0])]),
    "rock-wall oblique, spin": (True, lambda d: [
        dict(type=3, r=d.rock_sizes[1] / 2, rho=d.rho_rock, x=[0.0, d.rock_sizes[1] / 2 + 2e-5, 0.0],
             v=[0.7, -1.0, 0.1], w=[20.0, 3.0, 0.0])]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_same_trajectory_as_liggghts(tmp_path, case):
    wall, make = CASES[case]
    d = mill_quantities(CFG)
    atoms = make(d)
    if all(a["type"] != 1 for a in atoms):    # LIGGGHTS wants atom type 1 present: a ball at rest, far away
        atoms.append(dict(type=1, r=d.d_ball / 2, rho=d.rho_ball, x=[0.04, 0.09, 0.04], v=[0, 0, 0], w=[0, 0, 0]))
    lig = _run_liggghts(tmp_path, d, atoms, wall)
    ref, eng = _run_refdem(d, atoms, wall)
    assert lig.shape == ref.shape
    # positions to 1e-10 m, velocities and spins to 1e-7 of their scale
    np.testing.assert_allclose(ref[:, :3], lig[:, :3], atol=1e-10)
    vscale = np.abs(lig[:, 3:6]).max()
    wscale = max(np.abs(lig[:, 6:9]).max(), 1.0)
    np.testing.assert_allclose(ref[:, 3:6], lig[:, 3:6], atol=1e-7 * vscale)
    np.testing.assert_allclose(ref[:, 6:9], lig[:, 6:9], atol=1e-7 * wscale)
    # the impact really happened, with tangential work, Coulomb sliding and rolling friction
    v0 = np.array([a["v"] for a in atoms])
    assert np.abs(lig[:, 3:6] - v0).max() > 0.1
    tot = eng.totals
    assert tot.e_tangential > 0.01 * tot.e_normal and tot.e_rolling > 0 and tot.sliding_contact_steps > 0
