"""Deck writer: MillConfig -> LIGGGHTS input deck + a column map of every dump it writes.

Writing the input is separate from executing the engine (`runner.py`) and reading its output
(`parsers.py`), as in ASE's GenericFileIO calculators. Every number that reaches the deck is formatted
here from validated config fields; no user text reaches the deck except the validated condition name
(in a comment) and paths built by pygrind.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from string import Template

import numpy as np

from ..config import MillConfig
from ..errors import UserError
from ..fileio import atomic_write_json, atomic_write_text
from ..geometry import DRUM_AXIS, GRAVITY_M_S2
from ..quantities import MillQuantities
from .contact_deck import PAIR_STYLE, WALL_MODEL, WALL_MODEL_KEYWORDS, property_lines
from .frame import snapshot_columns, snapshot_variable_lines, to_engine, vector_text
from .profile import LiggghtsProfile

#: the deck templates, package data (pygrind/data/liggghts_inputs; the repository's liggghts_inputs/
#: is a link to it)
TEMPLATE_FOLDER = ("data", "liggghts_inputs")

#: meaning of every column of the particle snapshots (dump custom and write_dump share it): the
#: positions and velocities in the world frame, as the atom-style variables v_x ... v_vz of the
#: decks (pygrind.engine.frame), which pygrind.engine.dumpfiles.read_custom names x ... vz
SNAPSHOT_COLUMNS = {"id": "atom id", "type": "atom type (1 ball, 2.. rock sizes)", "radius": "m",
                    "mass": "kg", "v_x": "x (m)", "v_y": "y (m, drum axis)", "v_z": "z (m, up)",
                    "v_vx": "vx (m/s)", "v_vy": "vy (m/s)", "v_vz": "vz (m/s)"}
#: the torques of the particles on the drum's walls about its axis (N m; the engine's x axis, the
#: world's y; positive opposing the rotation): the mesh fixes' torque component 4 (about x) and the
#: cylinder's, summed from its per-atom wall forces (`cylinder_lines`)
TORQUE_SOURCES = {"f_shell[4]": "the still mesh: end caps (shell_wall = 'cylinder') or shell + end caps ('facets')",
                  "f_lifters[4]": "the lifters",
                  "c_tq_cyl": "the shell cylinder (shell_wall = 'cylinder')"}
#: meaning of the thermo columns before the torques (the header names c_vball etc. are not self-explanatory)
THERMO_BASE_COLUMNS = {"Step": "time step", "Atoms": "atom count", "KinEng": "total kinetic energy (J)",
                       "c_vball": "mean ball speed (m/s)", "c_vrock": "mean rock speed (m/s)"}

#: the primitive wall fixes' id prefix (the shell cylinder, one fix per particle type)
CYLINDER_FIX = "cyl"
#: steps between the torque samples that post/torque.txt averages over each thermo interval: the
#: cylinder's torque is an atom-style variable summed over every atom, which LIGGGHTS evaluates at
#: the cost of ~40 % of a base-case step (callgrind); contacts last >= 30 steps, so samples 10 steps
#: apart give the interval's mean torque without bias
TORQUE_SAMPLE_EVERY = 10

_SAFE_PATH = re.compile(r"^[A-Za-z0-9_./\-]+\Z")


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
    decks: dict[str, str]            # file name -> text: settle.in, rotate.in (and stabilize.in)
    steps: dict[str, int]            # settle, rotate (the whole rotation), stabilize (its first part, if a stage)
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


def rotate_runs(cfg: MillConfig, dt: float, steps: dict[str, int], every: int | None) -> tuple[int, int]:
    """The rotate stage's two runs (steps): the first without contact dumps, up to the recording's
    first frame RECORD_LEAD_S before the end of the stabilisation (a multiple of `every`, the dump
    interval, on the step counter that continues from the settle stage), the second with them to the
    end. (0, all) when nothing is dumped (`every` None) or the lead reaches back to the start."""
    total = steps["rotate"]
    if every is None:
        return 0, total
    t_first = max(0.0, cfg.sim.stabilization_time_s - RECORD_LEAD_S)
    first = int(math.ceil((steps["settle"] + int(t_first / dt)) / every)) * every - steps["settle"]
    first = max(0, min(first, total - 1))
    return first, total - first


#: the contact dumps start this long before the end of the stabilisation (s): contacts open at the
#: first frame began earlier and are not counted (their start is before the stabilisation's end), and
#: every contact that starts from then on is followed from its first sample
RECORD_LEAD_S = 0.01


def _prime_seed(seed: int, k: int) -> int:
    """LIGGGHTS wants prime seeds > 10000."""
    n = 10007 + (seed * 7919 + k * 104729) % 5_000_000
    while any(n % p == 0 for p in range(2, int(math.isqrt(n)) + 1)):
        n += 1
    return n


def _processor_grid(n: int, length_m: float, cutoff_m: float) -> str:
    """MPI grid of the engine frame: split along the drum axis (world y, the engine's x) first, where
    the charge is uniform, keeping each slab at least two communication cutoffs (largest particle +
    skin) thick; the rest of the ranks split the world's x (the engine's z). (An x-only split leaves
    the ranks unbalanced: the charge lies on the rising side. z would be worse: the charge lies in
    the lower half.)"""
    n_axis = max(k for k in range(1, n + 1) if n % k == 0 and (k == 1 or length_m / k >= 2 * cutoff_m))
    return f"{n_axis} 1 {n // n_axis}"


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
    its core to the extractor holds up the other ones at every step's exchange; docs/energy.md.)
    Where the two differ, the stabilisation without contact dumps is a stage of its own on every
    rank ("stabilize"; docs/performance.md, the stabilisation on every rank)."""
    p = profile or LiggghtsProfile()
    n = p.n_ranks
    rot = n - 1 if (cfg.energy.mode != "off" and p.extractor_core and n >= 2) else n
    return {"settle": n, "stabilize": n, "rotate": rot}


def cylinder_wall_omega(omega_rad_s: float, radius_m: float, type_radius_m) -> np.ndarray:
    """Per particle type, the angular speed (rad/s) to give LIGGGHTS' cylinder wall so that its
    surface moves at omega R where a particle of that type touches it. `fix wall/gran primitive
    xcylinder ... shear` moves the wall at W x r with r the radial vector of the particle's centre
    (fix_wall_gran.cpp, post_force_primitive), |r| = R - r_p + delta, so W = omega R / (R - r_p)
    makes it omega R (1 + delta / (R - r_p)), within 1e-4 for the overlaps of this law; the
    extractor and the reference DEM use the same wall velocity."""
    r = np.asarray(type_radius_m, float)
    return omega_rad_s * radius_m / (radius_m - r)


def cylinder_lines(d: MillQuantities, omega_rad_s: float, torque: bool) -> tuple[list[str], str | None]:
    """The shell cylinder as LIGGGHTS' primitive wall (engine axis x, radius R), one `fix wall/gran`
    per particle type (`cylinder_wall_omega`; group wall_tK = type K), turning about the drum axis at
    omega_rad_s (0: still). torque: also store each fix's wall force per atom and sum the torque of
    the particles on the cylinder about the axis into `compute tq_cyl` (N m, positive opposing the
    rotation, as the meshes' torque). Returns (lines, the torque compute's thermo name or None)."""
    R = d.geometry.radius_m
    diam = d.type_diameter()
    w = cylinder_wall_omega(omega_rad_s, R, diam / 2) * float(np.dot(DRUM_AXIS, (0.0, 1.0, 0.0)))
    lines = []
    for t in range(1, len(diam) + 1):
        shear = f" shear y {w[t - 1]:.10g}" if omega_rad_s else ""
        store = " store_force yes" if torque else ""
        lines += [f"group           wall_t{t} type {t}",
                  f"fix             {CYLINDER_FIX}{t} wall_t{t} wall/gran {WALL_MODEL} primitive type {d.contacts.n_types} "
                  f"xcylinder {R:.10g} 0.0 0.0{shear}{store} {WALL_MODEL_KEYWORDS}"]
    if not torque:
        return lines, None
    # the particles' force on the wall is minus the stored wall force F on the particle, applied at
    # the contact point R (y, z)/rho: its torque about x is -(R/rho) (y F_z - z F_y)
    fy = "+".join(f"f_force_{CYLINDER_FIX}{t}[2]" for t in range(1, len(diam) + 1))
    fz = "+".join(f"f_force_{CYLINDER_FIX}{t}[3]" for t in range(1, len(diam) + 1))
    lines += [f"variable        tq_cyl atom -(y*({fz})-z*({fy}))*{R:.10g}/sqrt(y*y+z*z+1e-300)",
              "compute         tq_cyl all reduce sum v_tq_cyl"]
    return lines, "c_tq_cyl"


def build_deck(cfg: MillConfig, derived: MillQuantities, energy_lines=None, has_lifters: bool | None = None,
               ranks: dict[str, int] | None = None) -> Deck:
    """Both stage decks, in LIGGGHTS' engine frame (pygrind.engine.frame), of the condition and its
    derived quantities. `energy_lines(cfg, derived, dt, steps)` -> dict with keys compute_lines,
    dump_lines, files, columns, spec (pygrind.engine.dumps.contact_dump_lines); None writes no
    contact dumps. ranks: MPI ranks per stage ({"settle": n, "stabilize": n, "rotate": m}, the processor
    grids; the engine must run each stage on that many), default stage_ranks(cfg) of the default
    profile. Where the stabilisation gets more ranks than the recording, it is a deck of its own,
    stabilize.in (steps["stabilize"]); rotate.in then records from its restart."""
    d = derived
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
    cylinder = cfg.mill.shell_wall == "cylinder"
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
    balls = to_engine(ball_lattice_positions(counts[0], diam[0], ins_radius, 5e-4, L - 5e-4, cfg.sim.seed))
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
    # the torque file's means sample every TORQUE_SAMPLE_EVERY steps, so the thermo interval is a multiple
    thermo_every = TORQUE_SAMPLE_EVERY * max(1, int(round(cfg.sim.thermo_interval_s / dt / TORQUE_SAMPLE_EVERY)))
    snap_every = max(1, int(round(cfg.sim.snapshot_interval_s / dt)))
    files = {"shell_mesh": "meshes/shell.stl", "snapshots_settle": "post/settle.dump",
             "snapshots": "post/particles.dump", "initial": "post/initial.dump",
             "restart": "post/settled.restart", "final_restart": "post/final.restart",
             "log_settle": "log.settle", "log_rotate": "log.rotate", "drum_mesh": "meshes/drum.stl",
             "torque": "post/torque.txt"}
    if has_lifters:
        files["lifter_mesh"] = "meshes/lifters.stl"
    energy = {}
    compute_lines, dump_lines = "", ""
    if energy_lines is not None:
        e = energy_lines(cfg, d, dt, steps)
        compute_lines = "\n".join(e["compute_lines"])
        dump_lines = "\n".join(e["dump_lines"])
        files.update(e["files"])
        energy = e.get("spec", {})
    settle_cyl, _ = cylinder_lines(d, 0.0, torque=False) if cylinder else ([], None)
    rotate_cyl, cyl_torque = cylinder_lines(d, d.omega, torque=True) if cylinder else ([], None)
    torque_names = ["f_shell[4]"] + (["f_lifters[4]"] if has_lifters else []) + ([cyl_torque] if cyl_torque else [])
    columns = {"snapshots": SNAPSHOT_COLUMNS, "snapshots_settle": SNAPSHOT_COLUMNS,
               "initial": SNAPSHOT_COLUMNS,
               "thermo": {**THERMO_BASE_COLUMNS,
                          **{c: f"torque of the particles on {TORQUE_SOURCES[c]} about the drum axis, single step "
                                "(N m)" for c in torque_names}},
               "torque": {"TimeStep": "last step of the averaging interval",
                          **{c: f"torque on {TORQUE_SOURCES[c]} about the drum axis, mean over the thermo "
                                "interval's steps (N m)" for c in torque_names}}}
    if energy_lines is not None:
        columns.update(e["columns"])
    torque_cols = " ".join(torque_names)
    thermo_lines = "\n".join([
        "group           balls type 1",
        f"group           rocks type 2:{last_rock}",
        "variable        spd atom sqrt(vx*vx+vy*vy+vz*vz)",
        "compute         vball balls reduce ave v_spd",
        "compute         vrock rocks reduce ave v_spd",
        "thermo_style    custom step atoms ke c_vball c_vrock {torque}",
        "thermo_modify   lost ignore norm no flush yes",   # the log is current when a run is stopped
        f"thermo          {thermo_every}"])
    common = "\n".join([
        f"neighbor        {0.5 * d.rock_sizes.min():.6g} bin",  # skin (m); also in the processor grid's cutoff
        # page: LIGGGHTS clears a page of every mesh's contact history each step (its default, 100000
        # entries, costs ~7 % of a step); 20000 is the least it takes with one = 2000, its default
        "neigh_modify    delay 0 page 20000 one 2000",
        "# contact law (§2.2): linear spring-dashpot, kn = 0.094 E* R* (Eq. 2.41), C_n from e (Eq. 2.44)",
        *property_lines(ct, np.array(youngs), np.array(poisson)),
        PAIR_STYLE, "pair_coeff      * *", f"timestep        {dt:.8g}",
        gravity_line(to_engine(GRAVITY_M_S2))])
    ranks = ranks or stage_ranks(cfg)

    def torque_line(path: str) -> str:
        return (f"fix             torq all ave/time {TORQUE_SAMPLE_EVERY} {thermo_every // TORQUE_SAMPLE_EVERY} "
                f"{thermo_every} {torque_cols} file {_safe_path(path)}")
    cutoff = 0.5 * float(d.rock_sizes.min()) + max(d.d_ball, float(d.rock_sizes.max()))  # skin + largest
    grid = {k: _processor_grid(n, L + 2 * margin, cutoff) for k, n in ranks.items()}
    lo_world = np.array([-R - margin, -margin, -R - margin])
    hi_world = np.array([R + margin, L + margin, R + margin])
    lo, hi = to_engine(lo_world), to_engine(hi_world)
    first, record = rotate_runs(cfg, dt, steps, energy.get("every") if energy else None)
    if energy:
        energy["first_step"] = steps["settle"] + first
    # the stabilisation as a stage of its own, on more ranks than the recording beside the extractor
    split = first > 0 and ranks.get("stabilize", ranks["rotate"]) != ranks["rotate"]
    if split:
        files.update(log_stabilize="log.stabilize", stabilized_restart="post/stabilized.restart",
                     torque_stabilize="post/torque_stabilize.txt")
        steps = {**steps, "stabilize": first}
    subs = dict(
        name=cfg.name, last_rock_type=last_rock, wall_type=n_types, n_types=n_types,
        xlo=f"{lo[0]:.6g}", xhi=f"{hi[0]:.6g}", ylo=f"{lo[1]:.6g}", yhi=f"{hi[1]:.6g}",
        zlo=f"{lo[2]:.6g}", zhi=f"{hi[2]:.6g}", common_lines=common,
        shell_file=_safe_path(files["shell_mesh"]),
        shell_comment=("The shell is LIGGGHTS' primitive cylinder, turning; the end caps (a mesh, surfaces of "
                       "revolution) stay still and carry the drum's surface angular velocity." if cylinder else
                       "The shell (with end caps) is a surface of revolution: it stays still and carries the "
                       "drum's surface angular velocity."),
        lifter_mesh_line=(f"fix             lifters all mesh/surface/stress file {_safe_path(files['lifter_mesh'])} "
                          f"type {n_types} reference_point 0.0 0.0 0.0") if has_lifters else "",
        n_meshes=2 if has_lifters else 1, mesh_ids="shell lifters" if has_lifters else "shell",
        wall_model=WALL_MODEL, wall_keywords=WALL_MODEL_KEYWORDS,
        template_lines="\n".join(templates), insert_lines="\n".join(inserts),
        ins_radius=f"{ins_radius:.6g}", ins_ylo="0.0005", ins_yhi=f"{L - 5e-4:.6g}",
        snap_every=snap_every, snapshot_variables="\n".join(snapshot_variable_lines()),
        snapshot_columns=snapshot_columns(),
        torque_line=torque_line(files["torque"]),
        restart_file=_safe_path(files["restart"]), final_restart_file=_safe_path(files["final_restart"]),
        initial_file=_safe_path(files["initial"]),
        soft_steps=soft_steps, soft_xmax=f"{SOFT_START_SPEED_M_S * dt:.6g}",
        settle_steps=steps["settle"] - soft_steps,
        compute_lines=compute_lines, dump_lines=dump_lines,
        rotate_line=(f"fix             rot all move/mesh mesh lifters rotate origin 0.0 0.0 0.0 axis "
                     f"{vector_text(DRUM_AXIS)} period {d.period:.10g}") if has_lifters else "",
        drum_axis=vector_text(DRUM_AXIS), omega=f"{d.omega:.10g}", rpm=f"{d.rpm:.4g}",
        speed_fraction=f"{cfg.mill.speed_fraction:.4g}",
        stabilization_run=f"run             {first}" if first and not split else "", record_steps=record,
        snapshot_modify="sort id",
    )
    decks = {
        "settle.in": _template("settle.in.template").substitute(
            subs, processors=grid["settle"], snapshot_file=_safe_path(files["snapshots_settle"]),
            cylinder_lines="\n".join(settle_cyl),
            # a group's atoms are those of its type when it is defined: the inserted ones join here
            cylinder_groups="\n".join(ln for ln in settle_cyl if ln.startswith("group")),
            thermo_lines=thermo_lines.replace(
                "{torque}", " ".join(c for c in torque_names if c != cyl_torque))),
        "rotate.in": _template("rotate.in.template").substitute(
            subs, processors=grid["rotate"], snapshot_file=_safe_path(files["snapshots"]),
            cylinder_lines="\n".join(rotate_cyl), thermo_lines=thermo_lines.replace("{torque}", torque_cols),
            **({"restart_file": _safe_path(files["stabilized_restart"]), "snapshot_modify": "sort id append yes"}
               if split else {})),
    }
    if split:
        # the same deck up to the first contact dump, from the settled bed to a restart there; the
        # rotate deck continues from it (the step counter, the lifters' angle and the contact
        # histories come with the restart), appending to the same snapshot file
        decks["stabilize.in"] = _template("rotate.in.template").substitute(
            subs, processors=grid["stabilize"], snapshot_file=_safe_path(files["snapshots"]),
            cylinder_lines="\n".join(rotate_cyl), thermo_lines=thermo_lines.replace("{torque}", torque_cols),
            compute_lines="", dump_lines="", record_steps=first, torque_line=torque_line(files["torque_stabilize"]),
            final_restart_file=_safe_path(files["stabilized_restart"])).replace(
            "# pygrind stage 2 deck: rotate the drum and record contacts",
            "# pygrind stage 2a deck: rotate the drum through the stabilisation (rotate.in records)", 1)
    return Deck(decks=decks, steps=steps, dt=dt, files=files, columns=columns, energy=energy,
                inserted=inserted)
