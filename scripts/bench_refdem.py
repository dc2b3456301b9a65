"""Benchmark: particle-steps per second of the reference numpy DEM / single-rank LIGGGHTS, same case;
or of two versions of the numpy DEM side by side.

    .venv/bin/python scripts/bench_refdem.py [CONFIG.toml] [--set section.key=value ...]
                                             [--steps N] [--numpy-steps N] [--out DIR]
    .venv/bin/python scripts/bench_refdem.py --numpy-only [--warmup N] [--rotate] ...
    .venv/bin/python scripts/bench_refdem.py --against GITREV [--base] [--rounds N] [--chunk N]
                                             [--state FILE.npz | --settle-steps N --spin-up-steps N]
                                             [--save-state FILE.npz] [--check] [--nice N] ...

The target is the ratio numpy DEM / single-rank LIGGGHTS on the same case, goal >= 0.1, measured
in one invocation. The case is the cross-check condition (`pygrind crosscheck`'s coarse feed) unless
a CONFIG is given. Both engines turn the same settled bed: LIGGGHTS settles it (1 rank, energy off),
rotates `--steps` steps and reports its own loop time ("Loop time of ..." in log.rotate, which
leaves out start-up: reading the restart and meshes); the numpy DEM then starts from LIGGGHTS'
post/initial.dump at the same simulated time and is timed over `--numpy-steps` steps. The machine
may be shared: the two halves run one after the other, so read the ratio with the load in mind.

`--numpy-only` times the numpy half alone from its own lattice insertion (`--warmup` steps first,
not timed; `--rotate` turns the drum from t = 0).

`--against GITREV` times the numpy DEM of this tree (the `pygrind` this script imports) against the
one at GITREV (extracted with `git archive` into a temporary folder, removed afterwards), side by
side: each version runs in its own child process, both start from the same particle state, and they
alternate `--chunk`-step chunks for `--rounds` rounds (which one goes first alternates too); each
chunk's CPU time is the child's own (time.process_time), so other load on the machine counts less than
in wall time.  It prints both versions' steps and particle-steps per CPU-second (median and range
over the rounds) and the median of the per-round ratios this tree / GITREV.  The state is a rotating
bed: the cross-check condition (`--base`: the base mill, or CONFIG) inserted, settled with the drum
still for `--settle-steps` and turned for `--spin-up-steps` by this tree's engine, or read from
`--state` (an .npz written by `--save-state`), or the bed of a LIGGGHTS run's post/initial.dump
(`--from-dump`: what `pygrind crosscheck` turns) turned for `--spin-up-steps`; `--still` keeps the
drum still from that state on.  `--check` compares the two versions' final states,
forces, energy totals and episodes, and says whether they are bitwise identical.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import pygrind
from pygrind.config import MillConfig, load_config
from pygrind.engine.deck import stage_steps
from pygrind.engine.profile import resolve_profile
from pygrind.engine.runner import run_condition
from pygrind.quantities import mill_quantities
from pygrind.refdem.crosscheck import crosscheck_config
from pygrind.refdem.engine import Particles
from pygrind.refdem.run import build_engine, drum_motion_fn, particles_from_dump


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
    d = mill_quantities(cfg)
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
    d = mill_quantities(cfg)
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
    d = mill_quantities(cfg)
    k0 = stage_steps(cfg, d.dt)["settle"]
    eng = build_engine(cfg, d, particles=particles_from_dump(run_dir / "post" / "initial.dump"), t0_s=k0 * d.dt)
    t0 = time.perf_counter()
    eng.step(n_steps)
    wall = time.perf_counter() - t0
    return {"particle_steps_per_s": eng.p.n * n_steps / wall, "steps_per_s": n_steps / wall, "wall_s": wall,
            "n_steps": n_steps, "n_particles": eng.p.n}


# ----------------------------------------------------------------------------------------------
# Two versions side by side (--against).
# ----------------------------------------------------------------------------------------------
STATE_FIELDS = ("x", "v", "w", "radius", "mass", "ptype", "t", "t_settle")


def make_state(cfg: MillConfig, settle_steps: int, spin_up_steps: int, path: Path) -> dict:
    """Insert cfg's charge, settle it with the drum still for settle_steps, turn the drum from then on
    for spin_up_steps; save the particle state (STATE_FIELDS) to path (.npz)."""
    d = mill_quantities(cfg)
    eng = build_engine(cfg, d)                   # the drum is still at t = 0 ...
    eng.drum_motion = drum_motion_fn(math.inf, d.omega)      # ... and stays still while the bed settles
    eng.step(settle_steps)
    t_settle = eng.t
    eng.drum_motion = drum_motion_fn(t_settle, d.omega)      # (the drum's angle is 0 at t_settle: no jump)
    eng.step(spin_up_steps)
    p = eng.p
    np.savez(path, x=np.array(p.x), v=np.array(p.v), w=np.array(p.w), radius=p.radius, mass=p.mass,
             ptype=p.ptype, t=eng.t, t_settle=t_settle)
    return {"n_particles": p.n, "t_s": eng.t, "t_settle_s": t_settle, "contacts": eng.n_contacts()}


def state_from_dump(cfg: MillConfig, dump: Path, spin_up_steps: int, path: Path) -> dict:
    """The cross-check's start: the bed of a LIGGGHTS run's post/initial.dump at the end of cfg's settling,
    the drum turning from then on, turned for spin_up_steps by this tree's engine; saved to path."""
    d = mill_quantities(cfg)
    t_settle = stage_steps(cfg, d.dt)["settle"] * d.dt
    eng = build_engine(cfg, d, particles=particles_from_dump(dump), t0_s=t_settle)
    eng.step(spin_up_steps)
    p = eng.p
    np.savez(path, x=np.array(p.x), v=np.array(p.v), w=np.array(p.w), radius=p.radius, mass=p.mass,
             ptype=p.ptype, t=eng.t, t_settle=t_settle)
    return {"n_particles": p.n, "t_s": eng.t, "t_settle_s": t_settle, "contacts": eng.n_contacts()}


def _engine_from_state(cfg: MillConfig, path: str, still: bool = False):
    """The engine of cfg on the particle state saved at path, the drum turning since t_settle (still:
    the drum stays still)."""
    z = np.load(path)
    t_settle = 60.0 if still else float(z["t_settle"])     # (60 s: the longest settling a config allows)
    cfg = cfg.replace(sim={"settle_time_s": t_settle})      # the engine's first forces at the right angle
    p = Particles.make(z["x"], z["radius"], z["mass"], z["ptype"], v=z["v"], w=z["w"])
    return build_engine(cfg, mill_quantities(cfg), particles=p, t0_s=float(z["t"]))


def worker() -> int:
    """Child process of --against: JSON commands on stdin, one JSON answer per line on stdout.

    {"cmd": "load", "config": ..., "set": [...], "base": bool, "still": bool, "state": path};
    {"cmd": "run", "steps": N}
    -> {"cpu_s", "wall_s"} of eng.step(N) alone (episodes are collected afterwards, untimed);
    {"cmd": "dump", "path": ...} saves the final state, totals and episodes (pickle); {"cmd": "quit"}."""
    eng, episodes = None, []
    for line in sys.stdin:
        req = json.loads(line)
        if req["cmd"] == "load":
            cfg = _condition(req["config"], req["set"], req["base"])
            eng = _engine_from_state(cfg, req["state"], req.get("still", False))
            out = {"pygrind": pygrind.__file__, "n_particles": eng.p.n}
        elif req["cmd"] == "run":
            c0, w0 = time.process_time(), time.perf_counter()
            eng.step(req["steps"])
            out = {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - w0}
            episodes.append(eng.pop_episodes())
            out["contacts"] = eng.n_contacts()
        elif req["cmd"] == "dump":
            tot = eng.totals
            books = eng.energy_books()
            eng.flush_active()
            episodes.append(eng.pop_episodes())
            res = {"x": np.array(eng.p.x), "v": np.array(eng.p.v), "w": np.array(eng.p.w), "f": np.array(eng.f),
                   "tq": np.array(eng.tq), "t": eng.t, "torque_drum": eng.torque_drum,
                   "totals": np.array([tot.e_normal, tot.e_tangential, tot.e_rolling, tot.drum_work,
                                       tot.sliding_contact_steps]), "by_kind_J": tot.by_kind_J.copy(),
                   "books": books, "episodes": {k: np.concatenate([e[k] for e in episodes]) for k in episodes[0]},
                   "n_steps": eng.nstep}
            with open(req["path"], "wb") as fh:
                pickle.dump(res, fh)
            out = {"ok": True}
        else:
            return 0
        print(json.dumps(out), flush=True)
    return 0


def _condition(config: str | None, overrides: list[str], base: bool) -> MillConfig:
    return load_config(config, overrides) if base else crosscheck_config(config, overrides)


class _Child:
    """A worker process running the numpy DEM of the pygrind package under `root`."""

    def __init__(self, root: Path, nice: int):
        env = dict(os.environ, PYTHONPATH=str(root))
        cmd = [sys.executable, os.path.abspath(__file__), "--worker"]
        pre = (lambda: os.nice(nice)) if nice else None
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, text=True,
                                     preexec_fn=pre, cwd=str(root))

    def ask(self, **req) -> dict:
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"benchmark worker exited (code {self.proc.wait()})")
        return json.loads(line)

    def close(self) -> None:
        try:
            self.ask(cmd="quit") if self.proc.poll() is None else None
        except (RuntimeError, BrokenPipeError, OSError):
            pass
        self.proc.wait()


def compare_dumps(a: dict, b: dict) -> list[str]:
    """Fields of two worker dumps that are not bitwise identical, with their largest relative difference."""
    out = []

    def cmp(name, x, y):
        x, y = np.asarray(x), np.asarray(y)
        if x.shape == y.shape and x.dtype == y.dtype and x.tobytes() == y.tobytes():
            return
        if x.shape == y.shape and x.dtype.kind == "f":
            scale = max(float(np.abs(y).max()), 1e-300)
            out.append(f"{name}: max |diff| {float(np.abs(x - y).max()):.3g} ({float(np.abs(x - y).max()) / scale:.3g} "
                       f"of its largest value)")
        else:
            out.append(f"{name}: shapes {x.shape} / {y.shape}")
    for k in ("x", "v", "w", "f", "tq", "t", "torque_drum", "totals", "by_kind_J", "n_steps"):
        cmp(k, a[k], b[k])
    for k in a["books"]:
        cmp(f"energy_books.{k}", a["books"][k], b["books"][k])
    for k in a["episodes"]:
        cmp(f"episodes.{k}", a["episodes"][k], b["episodes"][k])
    return out


def side_by_side(cfg_args: dict, rev: str, rounds: int, chunk: int, state: Path, check: bool, nice: int) -> dict:
    """Alternate chunk-step runs of this tree's engine and GITREV's from the same state (see the module
    docstring); returns per-round CPU times and the ratio statistics."""
    here = Path(pygrind.__file__).resolve().parent.parent
    tmp = Path(tempfile.mkdtemp(prefix="bench_refdem_against_"))
    kids = {}
    try:
        other = tmp / "tree"
        other.mkdir()
        arch = subprocess.run(["git", "-C", str(here), "archive", rev, "pygrind"], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(other)], input=arch.stdout, check=True)
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "--short", rev], capture_output=True, text=True,
                             check=True).stdout.strip()
        kids = {"this": _Child(here, nice), "other": _Child(other, nice)}
        for name, k in kids.items():
            info = k.ask(cmd="load", state=str(state), **cfg_args)
            print(f"  {name:5s}: {info['pygrind']}")
            n = info["n_particles"]
        cpu = {"this": [], "other": []}
        wall = {"this": [], "other": []}
        for r in range(rounds):
            for name in (("this", "other") if r % 2 == 0 else ("other", "this")):
                res = kids[name].ask(cmd="run", steps=chunk)
                cpu[name].append(res["cpu_s"])
                wall[name].append(res["wall_s"])
            print(f"  round {r + 1:3d}/{rounds}: steps per CPU-second this {chunk / cpu['this'][-1]:8.1f}, "
                  f"{sha} {chunk / cpu['other'][-1]:8.1f}, ratio {cpu['other'][-1] / cpu['this'][-1]:.3f}", flush=True)
        diffs = None
        if check:
            dumps = {}
            for name, k in kids.items():
                k.ask(cmd="dump", path=str(tmp / f"{name}.pkl"))
                import pickle
                with open(tmp / f"{name}.pkl", "rb") as fh:
                    dumps[name] = pickle.load(fh)
            diffs = compare_dumps(dumps["this"], dumps["other"])
            n_ep = len(dumps["this"]["episodes"]["i"])
    finally:
        for k in kids.values():
            k.close()
        shutil.rmtree(tmp, ignore_errors=True)
    ratio = np.array(cpu["other"]) / np.array(cpu["this"])
    sps = {k: chunk / np.array(v) for k, v in cpu.items()}
    out = {"rev": sha, "n_particles": n, "rounds": rounds, "chunk": chunk, "ratio_median": float(np.median(ratio)),
           "ratio_q": [float(q) for q in np.percentile(ratio, [0, 25, 75, 100])],
           "wall_ratio_median": float(np.median(np.array(wall["other"]) / np.array(wall["this"]))),
           "steps_per_cpu_s": {k: float(np.median(v)) for k, v in sps.items()},
           "steps_per_cpu_s_range": {k: [float(v.min()), float(v.max())] for k, v in sps.items()},
           "cpu_s": cpu, "wall_s": wall, "diffs": diffs}
    if check:
        out["n_episodes"] = n_ep
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?", help="condition TOML (default: the cross-check condition)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--steps", type=int, default=20000, help="LIGGGHTS rotation steps (default 20000)")
    ap.add_argument("--numpy-steps", type=int, default=2000, help="numpy DEM steps timed (default 2000)")
    ap.add_argument("--out", help="folder for the LIGGGHTS run (default: a temporary folder)")
    ap.add_argument("--numpy-only", action="store_true", help="time only the numpy DEM from its own insertion")
    ap.add_argument("--warmup", type=int, default=0, help="--numpy-only: untimed steps first (default 0)")
    ap.add_argument("--rotate", action="store_true", help="--numpy-only: turn the drum from t = 0")
    ap.add_argument("--against", metavar="GITREV", help="time this tree's numpy DEM against GITREV's, side by side")
    ap.add_argument("--base", action="store_true", help="--against: the base mill (or CONFIG), not the cross-check")
    ap.add_argument("--rounds", type=int, default=20, help="--against: rounds (default 20)")
    ap.add_argument("--chunk", type=int, default=300, help="--against: steps per chunk (default 300)")
    ap.add_argument("--state", help="--against: start from this particle state (.npz of --save-state)")
    ap.add_argument("--settle-steps", type=int, default=40000,
                    help="--against without --state: steps of settling with the drum still (default 40000)")
    ap.add_argument("--spin-up-steps", type=int, default=100000,
                    help="--against without --state: steps of turning before the timing (default 100000, about "
                         "one revolution of the cross-check drum)")
    ap.add_argument("--still", action="store_true", help="--against: the drum stands still (the settling phase)")
    ap.add_argument("--from-dump", help="--against: the state from this LIGGGHTS post/initial.dump (the settled "
                                        "bed the cross-check turns), turned for --spin-up-steps")
    ap.add_argument("--save-state", help="--against: keep the state made here in this .npz")
    ap.add_argument("--check", action="store_true", help="--against: are the two final states bitwise identical?")
    ap.add_argument("--nice", type=int, default=0, help="--against: run the two children at this niceness")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        return worker()
    if a.against:
        return main_against(a)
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


def main_against(a) -> int:
    cfg = _condition(a.config, a.set, a.base)
    cfg_args = {"config": a.config, "set": a.set, "base": a.base, "still": a.still}
    with tempfile.TemporaryDirectory(prefix="bench_refdem_state_") as tmp:
        state = Path(a.state) if a.state else Path(a.save_state or Path(tmp) / "state.npz")
        if a.from_dump:
            t0 = time.perf_counter()
            info = state_from_dump(cfg, Path(a.from_dump), a.spin_up_steps, state)
            print(f"state: condition {cfg.name}, {info['n_particles']} particles settled by LIGGGHTS ({a.from_dump}), "
                  f"turned {a.spin_up_steps} steps (t = {info['t_s']:.4f} s; contacts {info['contacts']}; "
                  f"{time.perf_counter() - t0:.0f} s)")
        elif not a.state:
            t0 = time.perf_counter()
            info = make_state(cfg, a.settle_steps, a.spin_up_steps, state)
            print(f"state: condition {cfg.name}, {info['n_particles']} particles, settled {a.settle_steps} steps, "
                  f"turned {a.spin_up_steps} steps (t = {info['t_s']:.4f} s; contacts {info['contacts']}; "
                  f"{time.perf_counter() - t0:.0f} s)")
        else:
            print(f"state: condition {cfg.name}, from {state}")
        print(f"side by side: this tree against {a.against}, {a.rounds} rounds of {a.chunk} steps each")
        r = side_by_side(cfg_args, a.against, a.rounds, a.chunk, state, a.check, a.nice)
    n = r["n_particles"]
    for k, label in (("other", r["rev"]), ("this", "this tree")):
        lo, hi = r["steps_per_cpu_s_range"][k]
        print(f"{label:>10s}: {r['steps_per_cpu_s'][k]:8.1f} steps per CPU-second (median; range {lo:.1f}-{hi:.1f}), "
              f"{n * r['steps_per_cpu_s'][k]:.4g} particle-steps per CPU-second")
    q = r["ratio_q"]
    print(f"ratio this tree / {r['rev']} (particle-steps per CPU-second): median {r['ratio_median']:.3f} over "
          f"{r['rounds']} rounds (min {q[0]:.3f}, quartiles {q[1]:.3f}-{q[2]:.3f}, max {q[3]:.3f}); "
          f"wall-time ratio median {r['wall_ratio_median']:.3f}")
    if r["diffs"] is not None:
        steps = r["rounds"] * r["chunk"]
        if r["diffs"]:
            print(f"check after {steps} steps: NOT bitwise identical:")
            for line in r["diffs"]:
                print("  " + line)
        else:
            print(f"check after {steps} steps: bitwise identical (positions, velocities, spins, forces, torques, "
                  f"energy totals, by_kind_J, energy books, {r['n_episodes']} episodes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
