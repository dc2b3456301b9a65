"""Benchmark: particle-steps per second of the reference numpy DEM / single-rank LIGGGHTS, same case.

    .venv/bin/python scripts/bench_refdem.py [CONFIG.toml] [--set section.key=value ...]
                                             [--steps N] [--numpy-steps N] [--out DIR]
    .venv/bin/python scripts/bench_refdem.py --numpy-only [--warmup N] [--rotate] ...

The target is the ratio numpy DEM / single-rank LIGGGHTS on the same case, goal >= 0.1, measured
in one invocation. The case is the cross-check condition (`pygrind crosscheck`'s coarse feed) unless
a CONFIG is given. Both engines turn the same settled bed: LIGGGHTS settles it (1 rank, energy off),
rotates `--steps` steps and reports its own loop time ("Loop time of ..." in log.rotate, which
leaves out start-up: reading the restart and meshes); the numpy DEM then starts from LIGGGHTS'
post/initial.dump at the same simulated time and is timed over `--numpy-steps` steps. The machine
may be shared: the two halves run one after the other, so read the ratio with the load in mind.

`--numpy-only` times the numpy half alone from its own lattice insertion (`--warmup` steps first,
not timed; `--rotate` turns the drum from t = 0).
"""
from __future__ import annotations

import argparse
import sys
import time

from pygrind.config import MillConfig, load_config
from pygrind.derived import derive
from pygrind.refdem.run import build_engine, drum_motion_fn


# ----------------------------------------------------------------------------------------------
# The function the LIGGGHTS-side benchmark calls.
# ----------------------------------------------------------------------------------------------
def numpy_particle_steps_per_s(cfg: MillConfig, n_steps: int, warmup_steps: int = 0,
                               rotate_from_start: bool = False) -> dict:
    """Time n_steps of the reference DEM on cfg; returns particle_steps_per_s and the details.

    Returns a dict: particle_steps_per_s, steps_per_s, n_particles, n_steps, warmup_steps, wall_s,
    dt_s, pair_contacts and wall_contacts at the end, neighbour_builds.
    """
    if n_steps < 1:
        raise ValueError(f"n_steps = {n_steps!r}; allowed [1, inf)")
    if warmup_steps < 0:
        raise ValueError(f"warmup_steps = {warmup_steps!r}; allowed [0, inf)")
    d = derive(cfg)
    eng = build_engine(cfg, d)
    if rotate_from_start:
        eng.drum_motion = drum_motion_fn(0.0, d.omega)
        eng.rot, eng.omega = eng.drum_motion(eng.t)
    if warmup_steps:
        eng.step(warmup_steps)
    builds0 = eng.n_builds
    t0 = time.perf_counter()
    eng.step(n_steps)
    wall = time.perf_counter() - t0
    npc, nwc = eng.n_contacts()
    return {"particle_steps_per_s": eng.p.n * n_steps / wall, "steps_per_s": n_steps / wall,
            "n_particles": eng.p.n, "n_steps": n_steps, "warmup_steps": warmup_steps, "wall_s": wall,
            "dt_s": d.dt, "pair_contacts": npc, "wall_contacts": nwc,
            "neighbour_builds": eng.n_builds - builds0}


def liggghts_particle_steps_per_s(cfg: MillConfig, out: Path, n_steps: int) -> dict:
    """Settle cfg with LIGGGHTS on 1 rank, rotate n_steps (energy off); its loop rate from log.rotate."""
    import re
    from pygrind.engine.profile import resolve_profile
    from pygrind.engine.runner import run_condition
    d = derive(cfg)
    cfg = cfg.replace(energy={"mode": "off"}, sim={"stabilization_time_s": 0.0, "record_time_s": n_steps * d.dt})
    run_condition(cfg, out, profile=resolve_profile(n_ranks=1, progress=False))
    m = re.search(r"Loop time of ([0-9.eE+-]+) on 1 procs for (\d+) steps with (\d+) atoms",
                  (out / "log.rotate").read_text())
    if m is None:
        raise RuntimeError(f"no 'Loop time' line in {out / 'log.rotate'}")
    loop_s, steps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3))
    return {"particle_steps_per_s": atoms * steps / loop_s, "steps_per_s": steps / loop_s, "wall_s": loop_s,
            "n_steps": steps, "n_particles": atoms, "run_dir": str(out), "cfg": cfg}


def numpy_from_settled(cfg: MillConfig, run_dir: Path, n_steps: int) -> dict:
    """Time n_steps of the numpy DEM turning the settled bed of a LIGGGHTS run folder."""
    from pygrind.engine.deck import stage_steps
    from pygrind.refdem.run import particles_from_dump
    d = derive(cfg)
    k0 = stage_steps(cfg, d.dt)["settle"]
    eng = build_engine(cfg, d, particles=particles_from_dump(run_dir / "post" / "initial.dump"), t0_s=k0 * d.dt)
    t0 = time.perf_counter()
    eng.step(n_steps)
    wall = time.perf_counter() - t0
    return {"particle_steps_per_s": eng.p.n * n_steps / wall, "steps_per_s": n_steps / wall, "wall_s": wall,
            "n_steps": n_steps, "n_particles": eng.p.n}


def main(argv=None) -> int:
    import tempfile
    from pathlib import Path
    from pygrind.refdem.crosscheck import crosscheck_config
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?", help="condition TOML (default: the cross-check condition)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--steps", type=int, default=20000, help="LIGGGHTS rotation steps (default 20000)")
    ap.add_argument("--numpy-steps", type=int, default=2000, help="numpy DEM steps timed (default 2000)")
    ap.add_argument("--out", help="folder for the LIGGGHTS run (default: a temporary folder)")
    ap.add_argument("--numpy-only", action="store_true", help="time only the numpy DEM from its own insertion")
    ap.add_argument("--warmup", type=int, default=0, help="--numpy-only: untimed steps first (default 0)")
    ap.add_argument("--rotate", action="store_true", help="--numpy-only: turn the drum from t = 0")
    a = ap.parse_args(argv)
    if a.numpy_only:
        cfg = load_config(a.config, a.set)
        r = numpy_particle_steps_per_s(cfg, a.numpy_steps, a.warmup, a.rotate)
        print(f"refdem  condition {cfg.name}: {r['n_particles']} particles, dt = {r['dt_s']:.4g} s, "
              f"{r['warmup_steps']} warm-up + {r['n_steps']} timed steps")
        print(f"refdem  wall {r['wall_s']:.2f} s  ->  {r['steps_per_s']:.1f} steps/s, "
              f"{r['particle_steps_per_s']:.4g} particle-steps/s")
        print(f"refdem  contacts at end: {r['pair_contacts']} pair, {r['wall_contacts']} wall; "
              f"{r['neighbour_builds']} neighbour-list builds")
        return 0
    cfg = crosscheck_config(a.config, a.set)
    with tempfile.TemporaryDirectory(prefix="bench_refdem_") as tmp:
        out = Path(a.out) if a.out else Path(tmp) / "liggghts"
        lg = liggghts_particle_steps_per_s(cfg, out, a.steps)
        print(f"LIGGGHTS 1 rank: {lg['n_particles']} particles, {lg['n_steps']} rotation steps in "
              f"{lg['wall_s']:.2f} s loop time -> {lg['particle_steps_per_s']:.4g} particle-steps/s")
        nd = numpy_from_settled(lg["cfg"], out, a.numpy_steps)
        print(f"numpy DEM      : {nd['n_particles']} particles, {nd['n_steps']} steps from the same settled "
              f"bed in {nd['wall_s']:.2f} s -> {nd['particle_steps_per_s']:.4g} particle-steps/s")
    print(f"ratio numpy / LIGGGHTS (particle-steps per second): "
          f"{nd['particle_steps_per_s'] / lg['particle_steps_per_s']:.3f}   (goal >= 0.1)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
