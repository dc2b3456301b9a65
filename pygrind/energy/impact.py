"""Binary-impact LIGGGHTS decks: two spheres, or one sphere and a flat wall mesh, with the mill's law.

Used by the acceptance tests of the energy extraction (a collision whose exact dissipation is known
from the kinetic energy it removes, ½ m* v² (1 - e²) for a normal impact) and to make the small
real-run fixtures of the dump parsers. The contact law lines are those of the mill deck
(:mod:`pygrind.engine.contact_deck`) for the same `MillConfig`, so kn, C_n, kt, C_t and mu are the
mill's per type pair. No gravity: the impact is free, so the kinetic energy lost is the dissipation.

Atom types are the mill's (1 ball, 2.. rock sizes, last = wall).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..config import MillConfig
from ..engine.contact_deck import PAIR_STYLE, WALL_MODEL, WALL_MODEL_KEYWORDS, property_lines
from ..engine.dumpfiles import last_frame
from ..engine.dumps import contact_dump_lines
from ..engine.launch import run_engine
from ..engine.profile import LiggghtsProfile, resolve_profile
from ..errors import EngineError
from ..quantities import MillQuantities
from .extract import Particles, extract_streams


@dataclass
class Impact:
    """One binary impact. Speeds in m/s; angle_deg = 0 is head-on (normal), > 0 oblique."""
    partner: str = "rock"           # 'rock', 'ball' or 'wall'
    speed_m_s: float = 1.0           # relative approach speed
    angle_deg: float = 0.0           # angle between relative velocity and the line of centres
    rock_type: int = 2               # atom type of the rock (2 = top size)
    every: int | None = None         # dump every N steps; None = the default mode's (engine.dumps.sample_every)

    def __post_init__(self):
        if self.partner not in ("rock", "ball", "wall"):
            raise ValueError(f"partner = {self.partner!r}; allowed 'rock', 'ball', 'wall'")
        if not 0 < self.speed_m_s <= 100:
            raise ValueError(f"speed_m_s = {self.speed_m_s}; allowed (0, 100]")
        if not 0 <= self.angle_deg < 90:
            raise ValueError(f"angle_deg = {self.angle_deg}; allowed [0, 90)")
        if self.every is not None and self.every < 1:
            raise ValueError(f"every = {self.every}; allowed >= 1 or None")


def _wall_stl(path: Path, half: float) -> None:
    """A flat square plate z = 0 (normal +z) of side 2*half, as ASCII STL (trimesh)."""
    n = 4
    xs = np.linspace(-half, half, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    f = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
            f += [[a, b, c], [a, c, d]]
    trimesh.Trimesh(v, np.array(f), process=False).export(str(path), file_type="stl_ascii")


def write_impact_deck(cfg: MillConfig, imp: Impact, run_dir: str | Path, derived: MillQuantities,
                      n_steps: int | None = None) -> dict:
    """Write in.impact (+ wall.stl) into run_dir; returns the contact-dump dict (contact_dump_lines).

    The two bodies start 0.5 contact durations of travel apart, so the impact is complete after
    about 2 contact durations; n_steps defaults to that plus margin.
    """
    d = derived
    run_dir = Path(run_dir)
    (run_dir / "post").mkdir(parents=True, exist_ok=True)
    ct = d.contacts
    tw = ct.n_types
    diam = d.type_diameter()
    mass = d.type_mass()
    ti = imp.rock_type
    tj = {"rock": imp.rock_type, "ball": 1, "wall": tw}[imp.partner]
    ri = diam[ti - 1] / 2
    rj = 0.0 if imp.partner == "wall" else diam[tj - 1] / 2
    T = ct.duration[ti - 1, tj - 1]
    dt = d.dt
    gap = 0.25 * T * imp.speed_m_s      # travel 0.25 T before touching
    if n_steps is None:
        n_steps = int(math.ceil(3.0 * T / dt)) + 10
    th = math.radians(imp.angle_deg)
    # relative velocity of i w.r.t. j: (-v sin th, 0, -v cos th) ; line of centres along z
    vrel = np.array([imp.speed_m_s * math.sin(th), 0.0, -imp.speed_m_s * math.cos(th)])
    if imp.partner == "wall":
        vi, vj = vrel, np.zeros(3)
    else:
        mi, mj = mass[ti - 1], mass[tj - 1]
        vi = vrel * mj / (mi + mj)
        vj = -vrel * mi / (mi + mj)
    zi = ri + rj + gap
    L = 4 * max(diam)
    E = [cfg.balls.youngs_modulus_MPa * 1e6] + [cfg.rock.youngs_modulus_MPa * 1e6] * len(d.rock_sizes) + \
        [cfg.balls.youngs_modulus_MPa * 1e6]
    nu = [cfg.balls.poisson] + [cfg.rock.poisson] * len(d.rock_sizes) + [cfg.balls.poisson]
    rho = [d.rho_ball] + [d.rho_rock] * len(d.rock_sizes)
    e = contact_dump_lines(cfg, d, dt, {"settle": 0, "rotate": n_steps}, every=imp.every,
                           fifo=False, wall=imp.partner == "wall", gravity_m_s2=(0.0, 0.0, 0.0),
                           wall_omega_rad_s=0.0, shell=False, engine_frame=False)
    lines = [
        "# pygrind binary impact (generated by pygrind.energy.impact)",
        "atom_style granular", "atom_modify map array", "boundary f f f", "newton off",
        "communicate single vel yes", "units si", "hard_particles yes",
        f"region dom block {-L:.6g} {L:.6g} {-L:.6g} {L:.6g} {-L:.6g} {L:.6g} units box",
        f"create_box {tw} dom", f"neighbor {0.2 * min(diam):.6g} bin", "neigh_modify delay 0",
        *property_lines(ct, np.array(E), np.array(nu)),
        PAIR_STYLE, "pair_coeff * *", f"timestep {dt:.10g}",
    ]
    if imp.partner == "wall":
        _wall_stl(run_dir / "wall.stl", 0.9 * L)
        lines += [f"fix wallmesh all mesh/surface file wall.stl type {tw}",
                  f"fix walls all wall/gran {WALL_MODEL} mesh n_meshes 1 meshes wallmesh {WALL_MODEL_KEYWORDS}"]
    lines += [f"create_atoms {ti} single 0 0 {zi:.10g} units box",
              f"set atom 1 diameter {2 * ri:.10g} density {rho[ti - 1]:.8g}"]
    if imp.partner != "wall":
        lines += [f"create_atoms {tj} single 0 0 0 units box",
                  f"set atom 2 diameter {2 * rj:.10g} density {rho[tj - 1]:.8g}"]
    # LIGGGHTS wants atom type 1 present ("Atom types must start from 1"): a resting ball far away
    if ti != 1 and tj != 1:
        lines += [f"create_atoms 1 single {-0.8 * L:.6g} {-0.8 * L:.6g} {0.8 * L:.6g} units box",
                  f"set type 1 diameter {diam[0]:.10g} density {rho[0]:.8g}"]
    lines += ["group a1 id 1", f"velocity a1 set {vi[0]:.10g} {vi[1]:.10g} {vi[2]:.10g} units box"]
    if imp.partner != "wall":
        lines += ["group a2 id 2", f"velocity a2 set {vj[0]:.10g} {vj[1]:.10g} {vj[2]:.10g} units box"]
    lines += e["compute_lines"]   # after the atoms: the wall compute's group is static
    lines += ["fix integr all nve/sphere",
              "write_dump all custom post/initial.dump id type radius mass x y z vx vy vz modify sort id",
              *e["dump_lines"],
              f"run {n_steps}",
              "write_dump all custom post/final.dump id type radius mass x y z vx vy vz omegax omegay omegaz "
              "modify sort id"]
    (run_dir / "in.impact").write_text("\n".join(lines) + "\n")
    return e


def run_liggghts(run_dir: str | Path, deck: str = "in.impact", np_: int = 1, timeout_s: float = 120,
                 profile: LiggghtsProfile | None = None) -> Path:
    """Run LIGGGHTS on a deck in run_dir (cwd = run_dir) with the profile's executable (None:
    resolve_profile()): alone on 1 rank, through its launcher on np_ > 1; raises EngineError with
    the ERROR line."""
    profile = profile or resolve_profile()
    run_dir = Path(run_dir)
    rc = run_engine(profile, run_dir, deck, "log.liggghts", np_, serial=np_ == 1, timeout_s=timeout_s)
    log = run_dir / "log.liggghts"
    if rc != 0:
        txt = log.read_text(errors="replace") if log.exists() else (run_dir / "screen.txt").read_text(errors="replace")
        err = [ln for ln in txt.splitlines() if "ERROR" in ln]
        raise EngineError(f"LIGGGHTS failed in {run_dir}: {err[-1] if err else txt[-400:]} (log {log})")
    return log


def read_snapshot(path: str | Path) -> dict[str, np.ndarray]:
    """A write_dump custom file -> {column: array}, rows in id order."""
    return last_frame(path, error=EngineError)


@dataclass
class ImpactResult:
    """Outcome of one binary impact: the extracted events and the exact reference from kinetics."""
    events: dict                 # energy.h5 event columns (pygrind.energy.extract.allocate)
    ke_lost_J: float             # translational + rotational kinetic energy lost (exact dissipation)
    m_star_kg: float
    restitution_nominal: float   # e of the type pair (config)
    restitution_measured: float  # rebound / approach normal speed from the final velocities
    v_normal_m_s: float          # normal approach speed
    every: int
    stats: dict

    @property
    def e_normal_J(self) -> float:
        return float(self.events["e_normal_J"][0])

    @property
    def e_tangential_J(self) -> float:
        return float(self.events["e_tangential_J"][0])

    def normal_reference_J(self, measured: bool = True) -> float:
        """½ m* v_n² (1 - e²), with the measured (default) or nominal restitution."""
        e = self.restitution_measured if measured else self.restitution_nominal
        return 0.5 * self.m_star_kg * self.v_normal_m_s ** 2 * (1 - e ** 2)


def run_impact(cfg: MillConfig, imp: Impact, run_dir: str | Path, derived: MillQuantities,
               profile: LiggghtsProfile | None = None) -> ImpactResult:
    """Write, run (1 rank, the profile's executable) and extract one binary impact; the contact dumps
    are plain files here."""
    d = derived
    run_dir = Path(run_dir)
    e = write_impact_deck(cfg, imp, run_dir, d)
    run_liggghts(run_dir, profile=profile)
    parts = Particles.from_dump(run_dir / "post" / "initial.dump")
    spec = dict(e["spec"])
    res = extract_streams({r: run_dir / f for r, f in e["files"].items()}, spec, cfg, parts, None, d)
    ini, fin = read_snapshot(run_dir / "post" / "initial.dump"), read_snapshot(run_dir / "post" / "final.dump")
    m, r = ini["mass"], ini["radius"]
    ke0 = 0.5 * (m * (ini["vx"] ** 2 + ini["vy"] ** 2 + ini["vz"] ** 2)).sum()
    ke1 = 0.5 * (m * (fin["vx"] ** 2 + fin["vy"] ** 2 + fin["vz"] ** 2)).sum() + \
        0.5 * (0.4 * m * r ** 2 * (fin["omegax"] ** 2 + fin["omegay"] ** 2 + fin["omegaz"] ** 2)).sum()
    ti = imp.rock_type
    tj = {"rock": imp.rock_type, "ball": 1, "wall": d.contacts.n_types}[imp.partner]
    # normal rebound: relative z velocity of atom 1 w.r.t. atom 2 (or the wall), before and after
    vz0 = ini["vz"][0] - (0.0 if imp.partner == "wall" else ini["vz"][1])
    vz1 = fin["vz"][0] - (0.0 if imp.partner == "wall" else fin["vz"][1])
    return ImpactResult(res.events, float(ke0 - ke1), float(d.contacts.m_star[ti - 1, tj - 1]),
                        float(d.contacts.restitution[ti - 1, tj - 1]), float(abs(vz1 / vz0)),
                        imp.speed_m_s * math.cos(math.radians(imp.angle_deg)), int(spec["every"]), res.stats)
