#!/usr/bin/env python
"""Mill acceptance of the extraction: default (sampled) mode against the every-step reference.

Takes a run folder whose contact dumps are plain files written every step (reference mode, e.g. made
by `--make` below from a settled run), extracts it as the reference, cuts the frames of the default
sampling out of the same files (`pygrind.energy.compare.subsample_dump`; dumping does not change the
trajectory) and extracts those: both see the same collisions. Prints the total dissipated energy per
rock over the window and the top-size spectrum above 0.01 J/kg bin by bin (bins with >= 100 events).

    python scripts/compare_energy_modes.py --make SETTLED_RUN_DIR OUT_DIR --steps 20000
    python scripts/compare_energy_modes.py OUT_DIR [--every 5 10 15]

Over a whole recording window, nothing stored (`pygrind.energy.compare.stream_modes`: one LIGGGHTS
run, every-step and sampled dumps to FIFOs, one extractor per interval):

    python scripts/compare_energy_modes.py --stream SETTLED_RUN_DIR OUT_DIR --steps 400000 --every 5 10
    python scripts/compare_energy_modes.py --streamed OUT_DIR          # compare again, no run
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from pygrind.config import load_config
from pygrind.energy.compare import compare_events, copy_settled_run, rewrite_rotate_deck, stream_modes, subsample_dump
from pygrind.energy.extract import KIN_ROLE, Particles, extract_streams
from pygrind.energy.store import load_energy
from pygrind.engine.dumps import contact_dump_lines, sample_every
from pygrind.engine.launch import engine_command, engine_env
from pygrind.engine.profile import resolve_profile
from pygrind.quantities import mill_quantities


def make_reference(src: Path, dst: Path, steps: int, profile=None) -> None:
    """Copy a settled run folder (config.toml, meshes, rotate.in, post/settled.restart,
    post/initial.dump) and run `steps` rotation steps with every-step contact dumps to files, with
    the LIGGGHTS profile (None: resolve_profile(); its n_ranks must match the settled rotate.in's grid)."""
    cfg, d, dc = copy_settled_run(src, dst)
    e = contact_dump_lines(cfg, d, d.dt, dc["steps"], every=1, fifo=False)
    e["spec"]["last_step"] = dc["steps"]["settle"] + steps
    e["spec"]["mode"] = "reference"
    (dst / "rotate.in").write_text(rewrite_rotate_deck((dst / "rotate.in").read_text(), e["compute_lines"],
                                                       e["dump_lines"], steps))
    dc["energy"] = e["spec"]
    (dst / "deck_columns.json").write_text(json.dumps(dc, indent=1))
    t = time.perf_counter()
    cmd = engine_command(profile or resolve_profile(), "rotate.in", "log.rotate", screen="screen.txt")
    subprocess.run(cmd, cwd=dst, check=True, env=engine_env())
    print(f"reference run: {steps} steps in {time.perf_counter() - t:.1f} s")


def extract(rd: Path, every: int, spec: dict, cfg, d, parts, kinematics: bool = True):
    files = {r: rd / p for r, p in spec["files"].items() if kinematics or r != KIN_ROLE}
    if every > 1:
        sub = {}
        for r, p in files.items():
            q = p.with_name(p.name.replace(".dump", f".every{every}.dump", 1))   # keeps a .bin suffix
            if not q.exists():
                subsample_dump(p, q, every)
            sub[r] = q
        files = sub
    s = dict(spec, every=every, mode="default" if every > 1 else "reference")
    c = time.process_time()
    res = extract_streams(files, s, cfg, parts, None, d)
    return res, time.process_time() - c


def report(k: int, c: dict, windows: dict, cpu: float | None = None, cpu_ref: float | None = None) -> None:
    """Print the acceptance numbers of one sampling interval against the reference."""
    cost = f"extractor CPU {cpu:6.2f} s ({cpu / cpu_ref:.2f} of reference)  " if cpu is not None else ""
    print(f"every {k:3d}: {cost}total energy ratio {c['total_ratio']:.4f}  per-rock |dev| "
          f"median {c['per_rock_abs_dev_median']:.4f}, p90 {c['per_rock_abs_dev_p90']:.4f}, within 5 %: "
          f"{100 * c['per_rock_within_5pct']:.1f} % of {c['n_rocks']} rocks; spectrum (top size, > 0.01 J/kg, "
          f"bins >= 100 events): {c['spectrum_bins_checked']} bins, max |dev| {c['spectrum_max_abs_dev']:.4f} "
          f"({c['n_events_ref']} / {c['n_events_test']} events)")
    for w, cw in windows.items():
        print(f"   first {w:.3f} s: total ratio {cw['total_ratio']:.4f}, per-rock |dev| median "
              f"{cw['per_rock_abs_dev_median']:.4f}, p90 {cw['per_rock_abs_dev_p90']:.4f}, within 5 %: "
              f"{100 * cw['per_rock_within_5pct']:.1f} %, spectrum max |dev| {cw['spectrum_max_abs_dev']:.4f} "
              f"over {cw['spectrum_bins_checked']} bins")
    print("   ref bins  ", c["spectrum_ref"])
    print("   test bins ", c["spectrum_test"])


def compare_streamed(a) -> int:
    """--stream / --streamed: compare dst/every{k}/energy.h5 with dst/every1/energy.h5."""
    if a.stream:
        if len(a.run_dir) != 2:
            raise SystemExit("--stream needs SETTLED_RUN_DIR OUT_DIR")
        t = time.perf_counter()
        prof = _profile(a, 1)
        stream_modes(Path(a.run_dir[0]), Path(a.run_dir[1]), a.steps, a.every or [5, 10],
                     n_ranks=prof.n_ranks, profile=prof)
        print(f"stream run: {a.steps} steps in {time.perf_counter() - t:.0f} s")
    out = Path(a.run_dir[-1])
    ref = load_energy(out / "every1", require_complete=True)
    top = ref.particles["id"][ref.particles["size_class"] == 0].to_numpy()
    dt = float(ref.attrs["dt_s"])
    t0 = a.t_from if a.t_from is not None else float(ref.events["t_start_s"].min()) + 20 * dt
    t1 = float(ref.attrs["t_record_end_s"]) - 40 * dt        # events cut by the end are excluded
    print(f"reference: {len(ref.events)} events, window {t0:.4f}-{t1:.4f} s")
    for d in sorted(out.glob("every*"), key=lambda p: int(p.name[5:])):
        k = int(d.name[5:])
        if k == 1:
            continue
        test = load_energy(d, require_complete=True)
        c = compare_events(ref.events, test.events, top, t0, t1)
        report(k, c, {w: compare_events(ref.events, test.events, top, t0, min(t1, t0 + w)) for w in a.windows})
    return 0


def _profile(a, default_ranks: int):
    """The LIGGGHTS profile (--profile, else the user's) on --np ranks, default `default_ranks`
    (the settled run's rotate.in is written for a rank count: --stream 1, --make 2 by default)."""
    return resolve_profile(a.profile, n_ranks=a.np or default_ranks, progress=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", nargs="+")
    ap.add_argument("--make", action="store_true", help="run_dir = SETTLED_RUN_DIR OUT_DIR: make the reference")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--every", type=int, nargs="*", help="sample intervals to test (default: the config's)")
    ap.add_argument("--t-from", type=float, default=None, help="window start (s); default first frame + 20 steps")
    ap.add_argument("--no-kinematics", action="store_true", help="sampled mode without the atoms dump (the "
                    "speed of sliding contacts carried over from their stick samples); the reference keeps it")
    ap.add_argument("--windows", type=float, nargs="*", default=[], help="also the per-rock numbers over the "
                    "first T seconds of the window, for each T given (how the per-rock deviation shrinks "
                    "with the window: the recording window of a run is 20-50x the 0.1 s reference)")
    ap.add_argument("--stream", action="store_true", help="run_dir = SETTLED_RUN_DIR OUT_DIR: stream the "
                    "reference and the sampled modes from one run (nothing stored), then compare")
    ap.add_argument("--streamed", action="store_true", help="run_dir = OUT_DIR of an earlier --stream: compare")
    ap.add_argument("--np", type=int, default=None, help="LIGGGHTS ranks (default: 1 with --stream, 2 with --make)")
    ap.add_argument("--profile", metavar="FILE", help="LIGGGHTS profile TOML (default: the user's)")
    a = ap.parse_args(argv)
    if a.stream or a.streamed:
        return compare_streamed(a)
    if a.make:
        make_reference(Path(a.run_dir[0]), Path(a.run_dir[1]), a.steps, _profile(a, 2))
        rd = Path(a.run_dir[1])
    else:
        rd = Path(a.run_dir[0])
    cfg = load_config(rd / "config.toml")
    d = mill_quantities(cfg)
    spec = json.loads((rd / "deck_columns.json").read_text())["energy"]
    parts = Particles.from_dump(rd / "post" / "initial.dump")
    ref, cpu_ref = extract(rd, 1, spec, cfg, d, parts)
    print(f"reference: {len(ref.events['particle_id'])} events, extractor CPU {cpu_ref:.1f} s, rows {ref.stats['rows']}")
    first = spec["first_step"] * d.dt
    t0 = a.t_from if a.t_from is not None else first + 20 * d.dt
    t1 = ref.last_step * d.dt - 40 * d.dt     # events cut by the end of the window are excluded
    top = parts.id[parts.type == 2]
    for k in a.every or [sample_every(cfg, d, d.dt)]:
        res, cpu = extract(rd, k, spec, cfg, d, parts, kinematics=not a.no_kinematics)
        c = compare_events(ref.events, res.events, top, t0, t1)
        report(k, c, {w: compare_events(ref.events, res.events, top, t0, min(t1, t0 + w)) for w in a.windows},
               cpu, cpu_ref)
    return 0


if __name__ == "__main__":
    sys.exit(main())
