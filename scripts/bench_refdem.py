"""Benchmark: particle-steps per second of the reference numpy DEM on a given condition.

    .venv/bin/python scripts/bench_refdem.py [CONFIG.toml] [--set section.key=value ...]
                                             [--steps N] [--warmup N] [--rotate]

Issue 6 asks for the ratio numpy DEM / single-rank LIGGGHTS on the same case, goal >= 0.1.  This script
measures the numpy half: `numpy_particle_steps_per_s(cfg, n_steps)`; the LIGGGHTS half (and the ratio)
is added by the cross-check tooling, which calls that function.

Steps are timed from insertion (the same start LIGGGHTS has); `--warmup` steps are run first and not
timed (use it to time a formed bed: about 0.1 s of simulated time lets the charge land), `--rotate`
turns the drum from t = 0 instead of after the settling stage.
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", help="condition TOML (default: thesis base case)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--steps", type=int, default=2000, help="timed steps (default 2000)")
    ap.add_argument("--warmup", type=int, default=0, help="untimed steps first (default 0)")
    ap.add_argument("--rotate", action="store_true", help="turn the drum from t = 0")
    a = ap.parse_args(argv)
    cfg = load_config(a.config, a.set)
    r = numpy_particle_steps_per_s(cfg, a.steps, a.warmup, a.rotate)
    print(f"refdem  condition {cfg.name}: {r['n_particles']} particles, dt = {r['dt_s']:.4g} s, "
          f"{r['warmup_steps']} warm-up + {r['n_steps']} timed steps")
    print(f"refdem  wall {r['wall_s']:.2f} s  ->  {r['steps_per_s']:.1f} steps/s, "
          f"{r['particle_steps_per_s']:.4g} particle-steps/s")
    print(f"refdem  contacts at end: {r['pair_contacts']} pair, {r['wall_contacts']} wall; "
          f"{r['neighbour_builds']} neighbour-list builds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
