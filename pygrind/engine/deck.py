"""Deck writer: MillConfig -> LIGGGHTS input deck + a column map of every dump it writes.

Writing the input is separate from executing the engine (`runner.py`) and reading its output
(`parsers.py`), as in ASE's GenericFileIO calculators. Every number that reaches the deck is formatted
here from validated config fields; no user text reaches the deck except the validated condition name
(in a comment) and paths built by pygrind.
"""
from __future__ import annotations

import json
import math
import re
from importlib import resources
from dataclasses import dataclass, field
from pathlib import Path
from string import Template

import numpy as np

from ..config import MillConfig
from ..errors import UserError
from ..fileio import atomic_write_json, atomic_write_text
from ..derived import Derived, derive
from ..geometry import DRUM_AXIS_DECK, GRAVITY_M_S2, DrumGeometry
from .contactlaw import PAIR_STYLE, WALL_MODEL, WALL_MODEL_KEYWORDS, property_lines
from .profile import LiggghtsProfile

#: the deck templates, package data (pygrind/data/liggghts_inputs; the repository's liggghts_inputs/
#: is a link to it)
TEMPLATE_FOLDER = ("data", "liggghts_inputs")

#: meaning of every column of the particle snapshots (dump custom and write_dump share it)
SNAPSHOT_COLUMNS = {"id": "atom id", "type": "atom type (1 ball, 2.. rock sizes)", "radius": "m",
                    "mass": "kg", "x": "m", "y": "m (drum axis)", "z": "m (up)",
                    "vx": "m/s", "vy": "m/s", "vz": "m/s"}
#: meaning of the thermo columns (the header names c_vball etc. are not self-explanatory)
THERMO_COLUMNS = {"Step": "time step", "Atoms": "atom count", "KinEng": "total kinetic energy (J)",
                  "c_vball": "mean ball speed (m/s)", "c_vrock": "mean rock speed (m/s)",
                  "f_shell[5]": "torque of the particles on shell + end caps about the y axis (N m)",
                  "f_lifters[5]": "torque of the particles on the lifters about the y axis (N m)"}

#: meaning of the columns of post/torque.txt (fix ave/time of the rotate deck): the torques averaged
#: over every step of each thermo interval. The thermo columns are single-step values, which scatter
#: strongly because ball impacts on the lifters are spikes.
TORQUE_COLUMNS = {"TimeStep": "last step of the averaging interval",
                  "f_shell[5]": "torque on shell + end caps about y, mean over the thermo interval's steps (N m)",
                  "f_lifters[5]": "torque on the lifters about y, mean over the thermo interval's steps (N m)"}

_SAFE_PATH = re.compile(r"^[A-Za-z0-9_./\-]+$")


def gravity_line(gravity_m_s2=GRAVITY_M_S2) -> str:
    """`fix gravity` for the acceleration vector (m/s²); the extractor's spec records the same vector."""
    g = np.asarray(gravity_m_s2, float)
    mag = float(np.linalg.norm(g))
    return f"fix             gravi all gravity {mag:.6g} vector {' '.join(f'{c / mag:.6g}' for c in g)}"


def _safe_path(p: str | Path) -> str:
    s = str(p)
    if not _SAFE_PATH.match(s):
        raise ValueError(f"path {s!r} has characters LIGGGHTS decks cannot take safely; "
                         f"allowed [A-Za-z0-9_./-]")
    return s


def _template(name: str) -> Template:
    p = resources.files("pygrind").joinpath(*TEMPLATE_FOLDER).joinpath(name)
    if not p.is_file():
        raise FileNotFoundError(f"deck template {name} not found in the pygrind package ({p}); "
                                f"the installation is incomplete, reinstall pygrind")
    return Template(p.read_text())


@dataclass
class Deck:
    """The two stage decks of one run and what they will produce."""
    decks: dict[str, str]            # file name -> text: settle.in, rotate.in
    steps: dict[str, int]            # settle, rotate
    dt: float
    files: dict[str, str]            # role -> path relative to the run folder
    columns: dict[str, dict]         # file role -> {column: meaning}
    energy: dict = field(default_factory=dict)  # contact-dump spec (empty if energy.mode == off)
    inserted: dict[int, int] = field(default_factory=dict)  # atom type -> count `fix ins<type>` must place

    def write(self, run_dir: Path) -> list[Path]:
        run_dir = Path(run_dir)
        (run_dir / "post").mkdir(parents=True, exist_ok=True)
        out = []
        for name, text in self.decks.items():
            p = run_dir / name
            atomic_write_text(p, text)
            out.append(p)
        atomic_write_json(run_dir / "deck_columns.json",
                          {"dt_s": self.dt, "steps": self.steps, "files": self.files, "columns": self.columns,
                           "energy": self.energy})
        return out


def stage_steps(cfg: MillConfig, dt: float) -> dict[str, int]:
    """Step counts of the two stages; the step counter continues across the restart."""
    s = cfg.sim
    return {"settle": max(1, int(round(s.settle_time_s / dt))),
            "rotate": max(1, int(round((s.stabilization_time_s + s.record_time_s) / dt)))}


def _prime_seed(seed: int, k: int) -> int:
    """LIGGGHTS wants prime seeds > 10000."""
    n = 10007 + (seed * 7919 + k * 104729) % 5_000_000
    while any(n % p == 0 for p in range(2, int(math.isqrt(n)) + 1)):
        n += 1
    return n


def _processor_grid(n: int, length_m: float, cutoff_m: float) -> str:
    """MPI grid "nx ny 1": split along the drum axis y first, where the charge is uniform, keeping each
    slab at least two communication cutoffs (largest particle + skin) thick; the rest of the ranks
    split x. (An x-only split leaves the ranks unbalanced: the charge lies on the rising side. z would
    be worse: the charge lies in the lower half.)"""
    ny = max(k for k in range(1, n + 1) if n % k == 0 and (k == 1 or length_m / k >= 2 * cutoff_m))
    return f"{n // ny} {ny} 1"


#: soft start of the settle stage: `fix nve/limit` caps every particle's step at SOFT_START_SPEED_M_S
#: x dt for the first SOFT_START_S (translation only), then `nve/sphere`. A rock that insert/pack placed
#: inside a ball (its overlap check misses particles much larger than the one inserted: 13 of 761 grind
#: rocks down to 2 mm left the drum at 60-200 m/s within 20 steps) is pushed out at that speed
SOFT_START_S = 0.01
SOFT_START_SPEED_M_S = 1.0


def ball_lattice_positions(n: int, d_m: float, r_clear_m: float, ylo_m: float, yhi_m: float,
                           seed: int) -> np.ndarray:
    """n ball centres (m) on a face-centred cubic lattice of nearest-neighbour distance 1.02 d inside
    the insertion cylinder (axis y, radius r_clear_m, ylo_m..yhi_m, whole balls inside), a seeded
    random choice among the lattice sites. Raises UserError if the lattice has fewer than n sites
    (the ball charge does not fit the drum)."""
    if n <= 0:
        return np.zeros((0, 3))
    a = 1.02 * d_m * math.sqrt(2.0)            # cubic cell of the FCC lattice
    r_c, y0, y1 = r_clear_m - d_m / 2, ylo_m + d_m / 2, yhi_m - d_m / 2
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    kx = np.arange(-math.ceil(r_c / a) - 1, math.ceil(r_c / a) + 2)
    ky = np.arange(0, math.ceil((y1 - y0) / a) + 2)
    cells = np.stack(np.meshgrid(kx, ky, kx, indexing="ij"), -1).reshape(-1, 3) * a
    pts = (cells[:, None, :] + basis[None, :, :]).reshape(-1, 3) + np.array([0.0, y0, 0.0])
    ok = (np.hypot(pts[:, 0], pts[:, 2]) <= r_c) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
    pts = pts[ok]
    if len(pts) < n:
        raise UserError(f"balls: {n} balls of {d_m * 1e3:.4g} mm do not fit the drum's clear cylinder "
                        f"({len(pts)} lattice places); lower balls.filling_J or the ball size")
    rng = np.random.default_rng(seed)
    return pts[np.sort(rng.choice(len(pts), n, replace=False))]


def stage_ranks(cfg: MillConfig, profile: LiggghtsProfile | None = None) -> dict[str, int]:
    """MPI ranks per stage: the profile's n_ranks (default profile: LiggghtsProfile()), except the
    rotate stage with energy extraction (profile.extractor_core): n_ranks - 1, so that LIGGGHTS'
    ranks, which busy-wait on each other, do not share cores with the extractor. (A rank that loses
    its core to the extractor holds up the other ones at every step's exchange; docs/energy.md.)"""
    p = profile or LiggghtsProfile()
    n = p.n_ranks
    rot = n - 1 if (cfg.energy.mode != "off" and p.extractor_core and n >= 2) else n
    return {"settle": n, "rotate": rot}


def build_deck(cfg: MillConfig, energy_lines=None, derived: Derived | None = None,
               has_lifters: bool | None = None, ranks: dict[str, int] | None = None) -> Deck:
    """Both stage decks. `energy_lines(cfg, derived, dt, steps)` -> dict with keys compute_lines,
    dump_lines, files, columns, spec (see pygrind.energy.dumps); None writes no contact dumps.
    ranks: MPI ranks per stage ({"settle": n, "rotate": m}, the processor grids; the engine must run
    each stage on that many), default stage_ranks(cfg) of the default profile."""
    d = derived or derive(cfg)
    g = d.geometry
    ct = d.contacts
    dt = d.dt
    steps = stage_steps(cfg, dt)
    R, L = g.radius_m, g.length_m
    margin = 0.01 + 0.05 * R
    n_types = ct.n_types
    last_rock = 1 + len(d.rock_sizes)
    if has_lifters is None:
        has_lifters = g.n_lifters > 0 and g.lifter_height_m > 0
    nr = len(d.rock_sizes)
    youngs = [cfg.balls.youngs_modulus_MPa * 1e6] + [cfg.rock.youngs_modulus_MPa * 1e6] * nr + \
             [cfg.balls.youngs_modulus_MPa * 1e6]
    poisson = [cfg.balls.poisson] + [cfg.rock.poisson] * nr + [cfg.balls.poisson]
    templates, inserts = [], []
    diam = d.type_diameter()
    rho = [d.rho_ball] + [d.rho_rock] * nr
    counts = [d.n_balls] + [int(c) for c in d.rock_counts]
    ins_radius = g.inner_clear_radius_m() - 1e-3
    # balls first, on a lattice (ball_lattice_positions): insert/pack's random placement jams before
    # J = 0.4 fits (115 of 141 balls) and only warns. Then the rocks from large to small with
    # insert/pack; its overlap check sizes its search to the particles being inserted, so a rock much
    # smaller than a ball can land inside one: the settle deck's soft start (SOFT_START_*) pushes such
    # pairs apart slowly instead of shooting the rock out of the drum
    balls = ball_lattice_positions(counts[0], diam[0], ins_radius, 5e-4, L - 5e-4, cfg.sim.seed)
    inserts += [f"create_atoms 1 single {x:.8g} {y:.8g} {z:.8g} units box" for x, y, z in balls]
    inserts += [f"set type 1 diameter {diam[0]:.8g} density {rho[0]:.6g}"] if len(balls) else []
    cum = counts[0]
    inserted = {}
    for k in range(1, len(diam)):
        t = k + 1
        inserted[t] = counts[k]
        templates.append(f"fix pts{t} all particletemplate/sphere {_prime_seed(cfg.sim.seed, 2 * t)} atom_type {t} "
                         f"density constant {rho[k]:.6g} radius constant {diam[k] / 2:.8g}")
        templates.append(f"fix pdd{t} all particledistribution/discrete {_prime_seed(cfg.sim.seed, 2 * t + 1)} "
                         f"1 pts{t} 1.0")
        cum += counts[k]
        # particles_in_region counts every particle already in the region (LIGGGHTS-NOTES): cumulative
        inserts += [f"fix ins{t} all insert/pack seed {_prime_seed(cfg.sim.seed, 100 + t)} distributiontemplate "
                    f"pdd{t} insert_every once overlapcheck yes all_in yes particles_in_region {cum} "
                    f"region insreg",
                    "run 1", f"unfix ins{t}"]
    soft_steps = min(steps["settle"] // 2, int(round(SOFT_START_S / dt)))
    thermo_every = max(1, int(round(cfg.sim.thermo_interval_s / dt)))
    snap_every = max(1, int(round(cfg.sim.snapshot_interval_s / dt)))
    files = {"shell_mesh": "meshes/shell.stl", "snapshots_settle": "post/settle.dump",
             "snapshots": "post/particles.dump", "initial": "post/initial.dump",
             "restart": "post/settled.restart", "final_restart": "post/final.restart",
             "log_settle": "log.settle", "log_rotate": "log.rotate", "drum_mesh": "meshes/drum.stl",
             "torque": "post/torque.txt"}
    if has_lifters:
        files["lifter_mesh"] = "meshes/lifters.stl"
    columns = {"snapshots": SNAPSHOT_COLUMNS, "snapshots_settle": SNAPSHOT_COLUMNS,
               "initial": SNAPSHOT_COLUMNS, "thermo": THERMO_COLUMNS if has_lifters else
               {k: v for k, v in THERMO_COLUMNS.items() if k != "f_lifters[5]"},
               "torque": {k: v for k, v in TORQUE_COLUMNS.items() if has_lifters or k != "f_lifters[5]"}}
    energy = {}
    compute_lines, dump_lines = "", ""
    if energy_lines is not None:
        e = energy_lines(cfg, d, dt, steps)
        compute_lines = "\n".join(e["compute_lines"])
        dump_lines = "\n".join(e["dump_lines"])
        files.update(e["files"])
        columns.update(e["columns"])
        energy = e.get("spec", {})
    torque_cols = "f_shell[5] f_lifters[5]" if has_lifters else "f_shell[5]"
    thermo_lines = "\n".join([
        "group           balls type 1",
        f"group           rocks type 2:{last_rock}",
        "variable        spd atom sqrt(vx*vx+vy*vy+vz*vz)",
        "compute         vball balls reduce ave v_spd",
        "compute         vrock rocks reduce ave v_spd",
        f"thermo_style    custom step atoms ke c_vball c_vrock {torque_cols}",
        "thermo_modify   lost ignore norm no flush yes",   # the log is current when a run is stopped
        f"thermo          {thermo_every}"])
    common = "\n".join([
        f"neighbor        {0.5 * d.rock_sizes.min():.6g} bin",  # skin (m); also in the processor grid's cutoff
        "neigh_modify    delay 0",
        "# contact law (§2.2): linear spring-dashpot, kn = 0.094 E* R* (Eq. 2.41), C_n from e (Eq. 2.44)",
        *property_lines(ct, np.array(youngs), np.array(poisson)),
        PAIR_STYLE, "pair_coeff      * *", f"timestep        {dt:.8g}",
        gravity_line()])
    ranks = ranks or stage_ranks(cfg)
    cutoff = 0.5 * float(d.rock_sizes.min()) + max(d.d_ball, float(d.rock_sizes.max()))  # skin + largest
    grid = {k: _processor_grid(n, L + 2 * margin, cutoff) for k, n in ranks.items()}
    subs = dict(
        name=cfg.name, last_rock_type=last_rock, wall_type=n_types, n_types=n_types,
        xlo=f"{-R - margin:.6g}", xhi=f"{R + margin:.6g}", ylo=f"{-margin:.6g}", yhi=f"{L + margin:.6g}",
        zlo=f"{-R - margin:.6g}", zhi=f"{R + margin:.6g}", common_lines=common,
        shell_file=_safe_path(files["shell_mesh"]),
        lifter_mesh_line=(f"fix             lifters all mesh/surface/stress file {_safe_path(files['lifter_mesh'])} "
                          f"type {n_types} reference_point 0.0 0.0 0.0") if has_lifters else "",
        n_meshes=2 if has_lifters else 1, mesh_ids="shell lifters" if has_lifters else "shell",
        wall_model=WALL_MODEL, wall_keywords=WALL_MODEL_KEYWORDS,
        template_lines="\n".join(templates), insert_lines="\n".join(inserts),
        ins_radius=f"{ins_radius:.6g}", ins_ylo="0.0005", ins_yhi=f"{L - 5e-4:.6g}",
        thermo_lines=thermo_lines, snap_every=snap_every,
        torque_line=(f"fix             torq all ave/time 1 {thermo_every} {thermo_every} {torque_cols} "
                     f"file {_safe_path(files['torque'])}"),
        restart_file=_safe_path(files["restart"]), final_restart_file=_safe_path(files["final_restart"]),
        initial_file=_safe_path(files["initial"]),
        soft_steps=soft_steps, soft_xmax=f"{SOFT_START_SPEED_M_S * dt:.6g}",
        settle_steps=steps["settle"] - soft_steps,
        compute_lines=compute_lines, dump_lines=dump_lines,
        rotate_line=(f"fix             rot all move/mesh mesh lifters rotate origin 0.0 0.0 0.0 axis {DRUM_AXIS_DECK} "
                     f"period {d.period:.10g}") if has_lifters else "",
        drum_axis=DRUM_AXIS_DECK, rotate_steps=steps["rotate"], omega=f"{d.omega:.10g}", rpm=f"{d.rpm:.4g}",
        speed_fraction=f"{cfg.mill.speed_fraction:.4g}",
    )
    decks = {
        "settle.in": _template("settle.in.template").substitute(subs, processors=grid["settle"], snapshot_file=_safe_path(files["snapshots_settle"])),
        "rotate.in": _template("rotate.in.template").substitute(subs, processors=grid["rotate"], snapshot_file=_safe_path(files["snapshots"])),
    }
    return Deck(decks=decks, steps=steps, dt=dt, files=files, columns=columns, energy=energy,
                inserted=inserted)
