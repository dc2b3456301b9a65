#!/usr/bin/env python
"""Cost of the collision-energy extraction: the same condition run with energy.mode = off and with
the extraction (default mode), in one invocation, alternating, repeated.

Prints per run the wall time of the rotate stage (the only stage with contact dumps), the CPU time
of LIGGGHTS and of the extractor (user + sys of the children), the extractor's peak memory and its
resident memory at 1, 2, 4, 8 ... chunks read (it must not grow with run length), and the
wall-time ratio with/without extraction. The machine may be shared: compare ratios from the same
invocation, and the CPU times, which contention inflates less.

    python scripts/bench_energy.py                 # default condition (thesis base case)
    python scripts/bench_energy.py --quick         # short stages (settle 0.3 s, 0.1 + 0.4 s rotation)
    python scripts/bench_energy.py --set energy.samples_per_contact=3 --repeat 2
    python scripts/bench_energy.py --from-settled RUN_DIR --steps 20000 --repeat 2   # rotate stage only

LIGGGHTS runs with the LIGGGHTS profile (pygrind.engine.profile: profile file, PYGRIND_* environment,
--profile, --np), without progress bars.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pygrind.config import load_config
from pygrind.energy.compare import copy_settled_run, rewrite_rotate_deck
from pygrind.engine.dumps import PAIR_COMPUTE, WALL_COMPUTE, contact_dump_lines
from pygrind.engine import launch
from pygrind.engine.profile import resolve_profile
from pygrind.engine.runner import run_condition


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def one_run(cfg, out: Path, profile) -> dict:
    c0, t0 = _children_cpu(), time.perf_counter()
    res = run_condition(cfg, out, profile=profile)
    wall = time.perf_counter() - t0
    row = {"mode": cfg.energy.mode, "wall_total_s": wall, "children_cpu_s": _children_cpu() - c0,
           "wall_stage_s": dict(res.wall_time_s)}
    h5 = out / "energy.h5"
    if h5.exists():
        import h5py
        with h5py.File(h5, "r") as f:
            a = dict(f.attrs)
            row.update(n_events=int(a.get("n_events", 0)), every=int(a["sample_every_steps"]),
                       extract_cpu_s=float(a.get("extract_cpu_s", float("nan"))),
                       extract_peak_rss_mb=float(a.get("extract_peak_rss_mb", float("nan"))),
                       complete=bool(a["complete"]))
            st = json.loads(a.get("extract_stats", "{}"))
            row["rss_trace_mb"] = st.get("rss_trace_mb")
            row["open_contacts_max"] = st.get("open_contacts_max")
    return row


def bench_deck(text: str, compute_lines: list[str], dump_lines: list[str], steps: int) -> str:
    """A settled run's rotate.in with the given contact computes and dumps, no snapshots, `steps`
    steps (`compare.rewrite_rotate_deck`), and the MPI grid "1 * 1": n ranks along the drum axis,
    the deck's own grid for n <= 3, so one deck serves every rank count of the bench."""
    text = rewrite_rotate_deck(text, compute_lines, dump_lines, steps)
    return re.sub(r"(?m)^processors.*$", "processors      1 * 1", text)


def rotate_command(profile, n_ranks: int, mpi_args: str = "") -> list[str]:
    """The profile's command for rotate.in on n_ranks, `mpi_args` inserted after the launcher program,
    LIGGGHTS' screen output to screen.txt."""
    cmd = launch.engine_command(profile, "rotate.in", "log.rotate", n_ranks, screen="screen.txt")
    if mpi_args and profile.launcher.strip():
        cmd = cmd[:1] + mpi_args.split() + cmd[1:]
    return cmd


def rotate_only(src: Path, root: Path, steps: int, mode: str, k: int, profile, n_ranks: int,
                every: int | None = None, mpi_args: str = "", kinematics: bool = True) -> dict:
    """The rotate stage alone from a settled run folder (same restart for both modes): LIGGGHTS with
    contact dumps to FIFOs read by `python -m pygrind.energy.extract`, or without any contact dump."""
    dst = root / f"rot_{mode}{k}"
    cfg, d, dc = copy_settled_run(src, dst)
    e = contact_dump_lines(cfg.replace(energy={"mode": "default"}), d, d.dt, dc["steps"], every=every, fifo=True,
                           kinematics=kinematics)
    e["spec"]["last_step"] = dc["steps"]["settle"] + steps
    on = mode == "default"
    (dst / "rotate.in").write_text(bench_deck((dst / "rotate.in").read_text(), e["compute_lines"] if on else [],
                                              e["dump_lines"] if on else [], steps))
    dc["energy"] = e["spec"] if mode == "default" else {}
    (dst / "deck_columns.json").write_text(json.dumps(dc, indent=1))
    ex = None
    if mode == "default":
        for rel in e["spec"]["fifos"]:
            os.mkfifo(dst / rel)
        ex = subprocess.Popen([sys.executable, "-m", "pygrind.energy.extract", str(dst)], cwd=dst,
                              stdout=open(dst / "extract.log", "w"), stderr=subprocess.STDOUT)
    c0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run(rotate_command(profile, n_ranks, mpi_args), cwd=dst, check=True)
    w_engine = time.perf_counter() - t0
    if ex is not None:
        ex.wait()
    row = {"mode": mode, "wall_total_s": time.perf_counter() - t0, "children_cpu_s": _children_cpu() - c0,
           "wall_stage_s": {"rotate": w_engine, "extract_after_engine": time.perf_counter() - t0 - w_engine}}
    if ex is not None:
        import h5py
        with h5py.File(dst / "energy.h5", "r") as f:
            a = dict(f.attrs)
        st = json.loads(a.get("extract_stats", "{}"))
        row.update(n_events=int(a.get("n_events", 0)), every=int(a["sample_every_steps"]),
                   extract_cpu_s=float(a.get("extract_cpu_s", float("nan"))),
                   extract_peak_rss_mb=float(a.get("extract_peak_rss_mb", float("nan"))),
                   complete=bool(a["complete"]), rss_trace_mb=st.get("rss_trace_mb"),
                   open_contacts_max=st.get("open_contacts_max"))
    return row


def floor_runs(src: Path, root: Path, steps: int, profile, every: int | None = None) -> int:
    """--floor: what LIGGGHTS itself spends on the extraction, and the least any dump-based
    extraction can cost on this machine. From the same settled bed, dumps to files (RAM disk where
    there is one), no extractor:
      off/2, off/1    no computes, no dumps, on 2 and on 1 rank
      defined/1       the two contact computes defined, never invoked
      evaluated/1     ... invoked every `every` steps (fix ave/time of a compute reduce: the contacts
                      re-evaluated, nothing formatted) and the binary atoms dump
      short/1, full/1 the extraction's dumps (pair rows short or full, wall rows, atoms)
    The floor ratio evaluated/1 / off/2 is what extraction costs with free formatting and a free
    extractor core."""
    shm = Path("/dev/shm")
    out_dir = Path(tempfile.mkdtemp(prefix="bench_floor_", dir=shm if shm.is_dir() else None))
    rows = {}
    for name, n in (("off", 2), ("off", 1), ("defined", 1), ("evaluated", 1), ("short", 1), ("full", 1)):
        dst = root / f"floor_{name}{n}"
        cfg, d, dc = copy_settled_run(src, dst)
        e = contact_dump_lines(cfg.replace(energy={"mode": "default"}), d, d.dt, dc["steps"], every=every,
                               fifo=False, prefix=f"{out_dir}/{name}_", pair_layout="full" if name == "full" else None)
        ev = e["spec"]["every"]
        comp = [] if name == "off" else e["compute_lines"]
        dumps = []
        if name == "evaluated":
            comp = comp + [f"compute fl_p all reduce sum c_{PAIR_COMPUTE}[1]", f"compute fl_w all reduce sum c_{WALL_COMPUTE}[1]"]
            dumps = [f"fix fl_ave all ave/time {ev} 1 {ev} c_fl_p c_fl_w"] + [ln for ln in e["dump_lines"] if " custom " in ln]
        elif name in ("short", "full"):
            dumps = e["dump_lines"]
        (dst / "rotate.in").write_text(bench_deck((dst / "rotate.in").read_text(), comp, dumps, steps))
        t0 = time.perf_counter()
        subprocess.run(rotate_command(profile, n), cwd=dst, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        log = (dst / "log.rotate").read_text()
        loop = float(re.findall(r"Loop time of ([0-9.eE+-]+)", log)[-1])
        outp = re.findall(r"Outpt\s+time \(%\) = ([0-9.eE+-]+)", log)
        rows[f"{name}/{n}"] = (loop, float(outp[-1]) if outp else float("nan"))
        print(f"{name + '/' + str(n):13s} loop {loop:7.2f} s  output {rows[f'{name}/{n}'][1]:6.2f} s  "
              f"(wall {wall:.2f} s)", flush=True)
        for f in out_dir.glob(f"{name}_*"):
            f.unlink()
    out_dir.rmdir()
    n_frames = steps / ev
    base = rows["off/2"][0]
    print(f"every {ev} steps, {n_frames:.0f} frames; per frame on 1 rank: computes defined "
          f"{1e3 * (rows['defined/1'][0] - rows['off/1'][0]) / n_frames:.2f} ms, re-evaluated + atoms dump "
          f"{1e3 * (rows['evaluated/1'][0] - rows['defined/1'][0]) / n_frames:.2f} ms, text rows short "
          f"{1e3 * (rows['short/1'][0] - rows['evaluated/1'][0]) / n_frames:.2f} ms, full "
          f"{1e3 * (rows['full/1'][0] - rows['evaluated/1'][0]) / n_frames:.2f} ms")
    print(f"ratios to off/2: off/1 {rows['off/1'][0] / base:.3f}  floor (evaluated/1) {rows['evaluated/1'][0] / base:.3f}  "
          f"short/1 {rows['short/1'][0] / base:.3f}  full/1 {rows['full/1'][0] / base:.3f}")
    (root / "bench_floor.json").write_text(json.dumps(rows, indent=1))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                    help="config override (repeatable), as in `pygrind run --set`")
    ap.add_argument("--config", help="TOML condition (default: thesis base case)")
    ap.add_argument("--quick", action="store_true", help="short stages: settle 0.3 s, rotation 0.1 + 0.4 s")
    ap.add_argument("--repeat", type=int, default=1, help="pairs of runs (off, default) to make")
    ap.add_argument("--out", help="folder for the run folders (default: a temporary folder)")
    ap.add_argument("--from-settled", metavar="RUN_DIR",
                    help="time the rotate stage only, from this settled run folder's restart (both modes "
                         "start from the same state; --steps rotation steps)")
    ap.add_argument("--steps", type=int, default=20000, help="rotation steps with --from-settled")
    ap.add_argument("--np", type=int, default=None, help="MPI ranks (default: the profile's n_ranks, 2)")
    ap.add_argument("--profile", metavar="FILE", help="LIGGGHTS profile TOML (default: the user's)")
    ap.add_argument("--every", type=int, default=None, help="dump interval with --from-settled (default: "
                    "the config's energy.samples_per_contact)")
    ap.add_argument("--np-extract", type=int, default=None, help="MPI ranks of the run with extraction "
                    "with --from-settled (default: --np); e.g. --np 2 --np-extract 1 leaves the extractor a core")
    ap.add_argument("--no-kinematics", action="store_true", help="with --from-settled: no atoms dump "
                    "(energy.kinematics = false)")
    ap.add_argument("--mpi-args", default="", help="extra launcher (mpirun) options with --from-settled, e.g. "
                    "'--bind-to none' or '--mca mpi_yield_when_idle 1'")
    ap.add_argument("--floor", action="store_true", help="with --from-settled: LIGGGHTS' own share of the "
                    "cost (computes, re-evaluation, text rows) and the least extraction can cost on 2 cores")
    a = ap.parse_args(argv)
    ov = list(a.set)
    if a.quick:
        ov = ["sim.settle_time_s=0.3", "sim.stabilization_time_s=0.1", "sim.record_time_s=0.4"] + ov
    base = load_config(a.config, overrides=ov)
    profile = resolve_profile(a.profile, n_ranks=a.np, progress=False)
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_energy_"))
    if a.floor:
        if not a.from_settled:
            raise SystemExit("--floor needs --from-settled RUN_DIR")
        return floor_runs(Path(a.from_settled), root, a.steps, profile, a.every)
    rows = []
    for k in range(a.repeat):
        for mode in ("off", "default"):
            if a.from_settled:
                n = profile.n_ranks if mode == "off" or a.np_extract is None else a.np_extract
                r = rotate_only(Path(a.from_settled), root, a.steps, mode, k, profile, n, a.every, a.mpi_args,
                                not a.no_kinematics)
                r["n_ranks"] = n
            else:
                cfg = base.replace(energy={"mode": mode})
                r = one_run(cfg, root / f"{mode}{k}", profile)
            rows.append(r)
            st = r["wall_stage_s"]
            print(f"[{k}] mode={mode:8s} ranks {r.get('n_ranks', profile.n_ranks)} rotate wall {st.get('rotate', float('nan')):8.2f} s  "
                  f"settle {st.get('settle', float('nan')):7.2f} s  children CPU {r['children_cpu_s']:8.2f} s"
                  + (f"  every {r['every']}  events {r['n_events']}  extractor CPU {r['extract_cpu_s']:.2f} s  "
                     f"peak RSS {r['extract_peak_rss_mb']:.0f} MB  RSS trace {r['rss_trace_mb']}"
                     if "every" in r else ""), flush=True)
    for k in range(a.repeat):
        off, on = rows[2 * k], rows[2 * k + 1]
        w_off = off["wall_stage_s"]["rotate"]
        w_on = on["wall_stage_s"]["rotate"] + on["wall_stage_s"].get("extract_after_engine", 0.0)
        print(f"[{k}] wall-time ratio (rotate stage, with / without extraction): {w_on / w_off:.3f}   "
              f"CPU ratio (all children): {on['children_cpu_s'] / max(off['children_cpu_s'], 1e-9):.3f}")
    (root / "bench_energy.json").write_text(json.dumps(rows, indent=2, default=str))
    print(f"runs in {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
