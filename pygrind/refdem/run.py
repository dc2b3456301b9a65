"""Staged reference-DEM run of one condition, written as a run folder like the LIGGGHTS runs (§3.3).

Stages (config ``sim``): all particles are inserted without overlap on a jittered lattice in the lower
part of the drum (inside the lifter-top circle), fall and settle for ``settle_time_s`` with the drum
still, then the drum turns at ``mill_quantities(cfg).omega`` (rotation angle omega (t - settle)).  Events whose
contact starts at or after ``settle + stabilization`` are flagged ``stabilized``; the run ends at
``settle + stabilization + record_time``.  Times in every output are simulation time from 0.

Run folder::

    energy.h5            pygrind.energy.store schema, engine = "refdem", mode = "exact" (not written
                         when energy.mode = "off"; "default" and "reference" both mean exact here)
    series.csv           t_s, stage (settle/rotate), mean_ball_speed_m_s, mean_rock_speed_m_s, torque_Nm,
                         power_W, kinetic_energy_J, atoms (as the LIGGGHTS runs' series.csv; speeds at t_s; torque = mean over the interval ending at t_s of the torque of all
                         particle forces on the drum about its axis, positive opposing rotation; power =
                         torque * omega)
    post/particles.dump  LIGGGHTS `dump custom` text, every snapshot_interval_s
                         (ITEM: ATOMS id type radius mass x y z vx vy vz)
    summary.json         engine, counts, dt, steps, wall time, mean power after stabilization, energy totals
"""
from __future__ import annotations

import math
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree
from tqdm import tqdm

from ..config import MillConfig, dump_toml
from ..energy.bookkeeping import EventBuffer
from ..energy.store import ENERGY_FILE, EnergyWriter, size_class_of
from ..engine.dumpfiles import last_frame
from ..engine.profile import resolve_profile
from ..errors import EngineError, UserError
from ..fileio import atomic_write_text, regular_file, safe_open_for_write
from ..geometry import DrumGeometry
from ..provenance import code_version
from ..quantities import MillQuantities, mill_quantities
from ..runfolder import RunSummary, claim_run_dir, release_run_dir
from .energy import allocate_episodes, refdem_balance
from .engine import G_VEC, Particles, RefDEM
from .walls import AnalyticDrum, shell_facet_deviation_m

SERIES_COLUMNS = ("t_s", "stage", "mean_ball_speed_m_s", "mean_rock_speed_m_s", "torque_Nm", "power_W",
                  "kinetic_energy_J", "atoms")   # the LIGGGHTS runs' series.csv columns


@dataclass
class Schedule:
    """Stage times (s, from t = 0) and step counts of one run."""
    dt_s: float
    t_settle_s: float
    t_record_start_s: float
    t_end_s: float
    n_steps: int
    thermo_every: int
    snap_every: int

    @classmethod
    def from_config(cls, cfg: MillConfig, d: MillQuantities) -> "Schedule":
        s = cfg.sim
        t_rec = s.settle_time_s + s.stabilization_time_s
        t_end = t_rec + s.record_time_s
        return cls(d.dt, s.settle_time_s, t_rec, t_end, int(math.ceil(t_end / d.dt - 1e-9)),
                   max(1, int(round(s.thermo_interval_s / d.dt))),
                   max(1, int(round(s.snapshot_interval_s / d.dt))))


def _lattice(g: DrumGeometry, r: float, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Lattice points (lowest first) where a sphere of radius r fits inside the lifter-top circle."""
    rc = g.inner_clear_radius_m() - r - 0.02 * spacing
    ys = np.arange(r + 0.5 * spacing, g.length_m - r - 0.25 * spacing, spacing)
    xs = np.arange(-rc, rc + 1e-12, spacing)
    X, Y, Z = np.meshgrid(xs, ys, xs, indexing="ij")
    pts = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    pts = pts[np.hypot(pts[:, 0], pts[:, 2]) < rc]
    jit = 0.02 * spacing
    pts = pts + rng.uniform(-jit, jit, pts.shape)
    order = np.lexsort((pts[:, 1], pts[:, 0], pts[:, 2]))
    return pts[order]


def insert_particles(cfg: MillConfig, d: MillQuantities) -> Particles:
    """Balls (type 1), then rocks (types 2.., largest first, shuffled over the slots), no overlaps;
    d: mill_quantities(cfg) (counts, sizes, the drum geometry)."""
    g = d.geometry
    rng = np.random.default_rng(cfg.sim.seed)
    rb = d.d_ball / 2
    slots_b = _lattice(g, rb, 1.06 * d.d_ball, rng)
    if len(slots_b) < d.n_balls:
        raise UserError(f"cannot insert {d.n_balls} balls of {d.d_ball * 1e3:.4g} mm in the drum "
                        f"({len(slots_b)} places); lower balls.filling_J")
    xb = slots_b[:d.n_balls]
    rmax = d.rock_sizes.max() / 2
    slots_r = _lattice(g, rmax, 2.12 * rmax, rng)
    if len(xb):
        dist, _ = cKDTree(xb).query(slots_r)
        slots_r = slots_r[dist > rb + rmax * 1.06]
    n_r = d.n_rocks
    if len(slots_r) < n_r:
        raise UserError(f"cannot insert {n_r} rocks of top size {d.rock_sizes.max() * 1e3:.4g} mm next to the "
                        f"balls ({len(slots_r)} places); lower rock.filling_U")
    xr = slots_r[:n_r]
    rtype = np.repeat(d.rock_types, d.rock_counts)
    rtype = rtype[rng.permutation(n_r)]
    radius = np.concatenate([np.full(d.n_balls, rb), d.rock_sizes[rtype - 2] / 2])
    mass = np.concatenate([np.full(d.n_balls, d.ball_mass), d.rock_masses[rtype - 2]])
    ptype = np.concatenate([np.ones(d.n_balls, int), rtype])
    return Particles.make(np.vstack([xb, xr]), radius, mass, ptype)


def drum_motion_fn(t_settle_s: float, omega_rad_s: float):
    """Drum still until t_settle, then rotation angle omega (t - t_settle) at constant omega."""
    def motion(t: float) -> tuple[float, float]:
        if t <= t_settle_s:
            return 0.0, 0.0
        return omega_rad_s * (t - t_settle_s), omega_rad_s
    return motion


def build_engine(cfg: MillConfig, d: MillQuantities, particles: Particles | None = None,
                 t0_s: float = 0.0) -> RefDEM:
    """The numpy DEM of a condition (d = mill_quantities(cfg): contact laws, time step, geometry),
    with the given particles or freshly inserted ones (`insert_particles`), its clock at t0_s."""
    g = d.geometry
    p = particles if particles is not None else insert_particles(cfg, d)
    return RefDEM(p, d.contacts, d.dt, drum=AnalyticDrum(g),
                  drum_motion=drum_motion_fn(cfg.sim.settle_time_s, d.omega), gravity=G_VEC,
                  skin_m=0.5 * d.rock_sizes.min(), t0_s=t0_s)


#: largest dump read as a settled bed (a run's post/initial.dump is one frame: kB to a few MB)
MAX_SETTLED_BYTES = 1 << 30


def particles_from_dump(path: str | Path) -> Particles:
    """The state of a LIGGGHTS `dump custom` snapshot (last frame; id type radius mass x y z vx vy vz,
    angular velocities zero) as reference-DEM particles, in id order: e.g. the settled bed that a
    LIGGGHTS run hands to its rotation stage (post/initial.dump)."""
    regular_file(path, "settled bed", MAX_SETTLED_BYTES)
    c = last_frame(path, ("type", "radius", "mass", "x", "y", "z", "vx", "vy", "vz"), UserError)
    return Particles.make(np.c_[c["x"], c["y"], c["z"]], c["radius"], c["mass"],
                          c["type"].astype(int), v=np.c_[c["vx"], c["vy"], c["vz"]])


def write_dump_frame(fh, step: int, p: Particles, bounds: np.ndarray) -> None:
    """One LIGGGHTS `dump custom` frame."""
    fh.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{p.n}\nITEM: BOX BOUNDS ff ff ff\n")
    for lo, hi in bounds:
        fh.write(f"{lo:.10g} {hi:.10g}\n")
    fh.write("ITEM: ATOMS id type radius mass x y z vx vy vz\n")
    data = np.column_stack([np.arange(1, p.n + 1), p.ptype, p.radius, p.mass, p.x, p.v])
    np.savetxt(fh, data, fmt=["%d", "%d"] + ["%.9g"] * 8)


def check_inside(p: Particles, g: DrumGeometry, t_s: float) -> None:
    """Raise EngineError if a particle centre has left the drum (a blown-up run)."""
    out = (np.hypot(p.x[:, 0], p.x[:, 2]) > g.radius_m) | (p.x[:, 1] < 0) | (p.x[:, 1] > g.length_m) | \
        ~np.isfinite(p.x).all(axis=1)
    if out.any():
        k = int(np.nonzero(out)[0][0])
        raise EngineError(f"refdem: {int(out.sum())} particle(s) left the drum at t = {t_s:.6g} s "
                          f"(first: id {k + 1} at {p.x[k].tolist()} m); the time step is too large "
                          f"for the contact stiffness (sim.dt_fraction)")


def particle_table(p: Particles, top_size_m: float) -> dict[str, np.ndarray]:
    """energy.h5 /particles columns; size_class is the sqrt(2) class below the feed top size."""
    ball = p.ptype == 1
    return {"id": np.arange(1, p.n + 1), "type": p.ptype, "kind": ball.astype(np.int8),
            "size_class": np.where(ball, -1, size_class_of(2 * p.radius, top_size_m)),
            "diameter_m": 2 * p.radius, "mass_kg": p.mass}


def run_refdem(cfg: MillConfig, run_dir: str | Path, progress: bool | None = None,
               max_steps: int | None = None, settled: Particles | None = None) -> RunSummary:
    """Run the staged reference DEM of cfg into run_dir; returns its RunSummary (summary.json).

    progress: show a progress bar (None: the user's LIGGGHTS profile's `progress`).
    max_steps (optional) stops early (the outputs then cover what was simulated; energy.h5 is still
    complete for that span, t_record_end_s = the time reached). `settled` (optional) is a settled
    bed to start the rotation from at t = settle_time_s (e.g. the LIGGGHTS run's, `particles_from_dump`),
    instead of inserting and settling here: both engines then turn the same bed.
    """
    cfg.validate()
    d = mill_quantities(cfg)
    if settled is not None:
        n_types = d.contacts.n_types - 1          # the last type of the contact table is the wall
        if settled.ptype.min() < 1 or settled.ptype.max() > n_types:
            raise UserError(f"settled bed: atom types {settled.ptype.min()}-{settled.ptype.max()}, but this "
                            f"condition has types 1-{n_types}: give the dump of a run of this condition")
    sch = Schedule.from_config(cfg, d)
    run_dir = Path(run_dir)
    t0 = sch.t_settle_s if settled is not None else 0.0
    k0 = int(round(t0 / d.dt))
    eng = build_engine(cfg, d, particles=settled, t0_s=k0 * d.dt)
    p = eng.p
    g = eng.drum.g
    is_ball = p.ptype == 1
    bounds = np.array([[-g.radius_m, g.radius_m], [0.0, g.length_m], [-g.radius_m, g.radius_m]])
    attrs = {"engine": "refdem", "mode": "exact", "t_stabilization_s": sch.t_record_start_s,
             "t_record_start_s": sch.t_record_start_s, "t_record_end_s": sch.t_end_s, "dt_s": d.dt,
             "sample_every_steps": 1, "config_toml": dump_toml(cfg), "n_frames": 0, "truncated_frames": 0,
             "notes": "reference numpy DEM: exact per-contact dissipation (dashpot and tangential work "
                      "with central velocities every step), analytic drum"}
    claim_run_dir(run_dir)
    (run_dir / "post").mkdir(exist_ok=True)
    # energy.mode = "off": no energy.h5, as in the LIGGGHTS runs; any other mode is exact here
    writer = EnergyWriter(run_dir / ENERGY_FILE, particle_table(p, cfg.rock.top_size_mm * 1e-3), attrs) if cfg.energy.mode != "off" else None
    buf = EventBuffer(writer, keep=False)     # energy.mode 'off': the rows are only counted
    n_steps = sch.n_steps - k0 if max_steps is None else min(sch.n_steps - k0, int(max_steps))
    if progress is None:
        progress = resolve_profile().progress
    show = progress
    bar = None
    if show:
        bar = tqdm(total=n_steps, unit="step", desc=f"refdem {cfg.name}", mininterval=2.0)
    wall0 = time.perf_counter()
    series = []
    torque_acc, n_acc = 0.0, 0
    complete = False
    # energy books at the recording window's ends (the whole run if it starts inside the window)
    books = {"start": eng.energy_books() if eng.t >= sch.t_record_start_s - 0.5 * d.dt else None, "end": None}
    try:
        with safe_open_for_write(run_dir / "post" / "particles.dump") as dump:
            write_dump_frame(dump, k0, p, bounds)
            for k in range(1, n_steps + 1):
                eng.step()
                if books["start"] is None and eng.t >= sch.t_record_start_s - 0.5 * d.dt:
                    books["start"] = eng.energy_books()
                torque_acc += eng.torque_drum
                n_acc += 1
                if k % sch.thermo_every == 0 or k == n_steps:
                    check_inside(p, g, eng.t)
                    sp = np.linalg.norm(p.v, axis=1)
                    tq = torque_acc / n_acc
                    series.append((eng.t, "rotate" if eng.t > sch.t_settle_s else "settle",
                                   float(sp[is_ball].mean()) if is_ball.any() else 0.0,
                                   float(sp[~is_ball].mean()) if (~is_ball).any() else 0.0, tq,
                                   tq * eng.omega, eng.kinetic_energy(), p.n))
                    torque_acc, n_acc = 0.0, 0
                    buf.add(allocate_episodes(eng.pop_episodes(), is_ball, p.mass, cfg.energy.ball_share_rock,
                                              cfg.energy.wall_share_rock, sch.t_record_start_s))
                    buf.flush(eng.active_t_start_min())
                    if bar is not None:
                        bar.update(sch.thermo_every)
                if k % sch.snap_every == 0:
                    write_dump_frame(dump, k0 + k, p, bounds)
        if books["start"] is not None:
            books["end"] = eng.energy_books()
        eng.flush_active()
        buf.add(allocate_episodes(eng.pop_episodes(), is_ball, p.mass, cfg.energy.ball_share_rock,
                                  cfg.energy.wall_share_rock, sch.t_record_start_s))
        buf.flush(np.inf, force=True)
        buf.merge_late()
        complete = True
    finally:
        if bar is not None:
            bar.close()
        wall = time.perf_counter() - wall0
        ser = pd.DataFrame(series, columns=list(SERIES_COLUMNS))
        atomic_write_text(run_dir / "series.csv", ser.to_csv(index=False, float_format="%.10g"))
        rot = ser[ser["t_s"] >= sch.t_record_start_s]
        tot = eng.totals

        def after(col):
            return float(rot[col].mean()) if len(rot) else None
        summary = RunSummary(
            engine={"name": "refdem",
                    "geometry": "analytic drum (circle R, planes y=0 and y=L, trapezoid lifter prisms)",
                    "initial_state": "given settled bed, rotation from t_settle" if settled is not None else
                                     "inserted on a lattice and settled here",
                    # how far LIGGGHTS' shell lies inside this circle: none for its cylinder, the facets' sagitta
                    "shell_facet_deviation_m": (shell_facet_deviation_m(g.radius_m, cfg.mill.mesh_max_edge_mm * 1e-3)
                                                if cfg.mill.shell_wall == "facets" else 0.0),
                    "neighbour_builds": eng.n_builds, "particle_steps_per_s": p.n * eng.nstep / max(wall, 1e-9)},
            status="complete" if complete else "interrupted", condition=cfg.to_dict(),
            counts={"n_balls_expected": d.n_balls, "n_rocks_expected": d.n_rocks,
                    "rock_counts_expected": [int(c) for c in d.rock_counts],
                    "n_balls": int(is_ball.sum()), "n_rocks": int((~is_ball).sum())},
            critical_speed_rpm=d.critical_rpm, speed_rpm=d.rpm, omega_rad_s=d.omega, dt_s=d.dt,
            steps={"total": eng.nstep, "settle": int(round(sch.t_settle_s / d.dt))},
            durations_s={"settle": sch.t_settle_s, "stabilization": cfg.sim.stabilization_time_s,
                         "record": cfg.sim.record_time_s, "energies_counted_from": sch.t_record_start_s},
            wall_time_s={"run": wall},
            mean_power_W_after_stabilization=after("power_W"), mean_torque_Nm_after_stabilization=after("torque_Nm"),
            mean_ball_speed_m_s_after_stabilization=after("mean_ball_speed_m_s"),
            mean_rock_speed_m_s_after_stabilization=after("mean_rock_speed_m_s"),
            energy=({"events": buf.n_written, "complete": complete, "mode": "exact"} if writer is not None else None),
            energy_balance=refdem_balance(books["start"], books["end"]) if books["end"] is not None else None,
            files={"series": "series.csv", "snapshots": "post/particles.dump",
                   **({"energy": ENERGY_FILE} if writer is not None else {})},
            code=code_version("refdem"), host=platform.node(), finished_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            extra={"t_end_s": eng.t, "energy_totals_J": {"normal_damping": tot.e_normal, "tangential": tot.e_tangential,
                                                         "rolling": tot.e_rolling, "drum_work": tot.drum_work}})
        if writer is not None:
            writer.close(complete=complete, t_record_end_s=min(sch.t_end_s, eng.t), n_frames=eng.nstep)
        summary.write(run_dir)
        release_run_dir(run_dir)
    return summary
