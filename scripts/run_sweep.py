#!/usr/bin/env python
"""Run the example scale-up sweeps (scripts/sweeps/*.toml) and analyse them (thesis §3.4.5-3.4.6).

    python scripts/run_sweep.py J phi --quick            # a smoke test (records under 4 revolutions)
    python scripts/run_sweep.py J --tiny                 # CI size: a few minutes
    python scripts/run_sweep.py J U D d phi              # base.toml's thesis times (5 s + 5 s per point)
    python scripts/run_sweep.py phi --lifters 12         # only the 12 mm lifter points
    python scripts/run_sweep.py J --quick --analyse-only # re-analyse what is there
    python scripts/run_sweep.py J phi D --estimate sweeps/phi --cores 2 32 256
                                                         # run nothing: each sweep's cost, projected from
                                                         # the throughput of the finished points in sweeps/phi

Each sweep goes to OUT_ROOT/NAME[-quick|-tiny]; killing the script and running it again re-runs only
unfinished points.  Prints the relative-S tables next to Austin's relations and the wall time.
"""
from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

from pygrind.config import ConfigError
from pygrind.engine.profile import resolve_profile
from pygrind.errors import UserError
from pygrind.scaleup import run_sweep, scaleup
from pygrind.scaleup.cost import makespan_s, measured_throughput, point_work
from pygrind.scaleup.spec import parse_sweep

HERE = Path(__file__).resolve().parent
SWEEPS = HERE / "sweeps"
TINY = {"rock.top_size_mm": 9.44, "sim.settle_time_s": 0.15, "sim.stabilization_time_s": 0.1,
        "sim.record_time_s": 0.2, "sim.snapshot_interval_s": 0.1}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweeps", nargs="+", help="names in scripts/sweeps (J, U, D, d, phi) or paths to sweep files")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="the sweeps' [quick] times (0.5 + 1.5 + 2 s)")
    g.add_argument("--tiny", action="store_true", help="CI size: 9.44 mm feed, 0.15 + 0.1 + 0.2 s")
    ap.add_argument("--lifters", type=float, nargs="+", help="only these lifter heights (mm)")
    ap.add_argument("--cores", type=int, nargs="+", help="core budget (default: the sweep file's); with "
                    "--estimate, every budget to project for")
    ap.add_argument("--estimate", metavar="MEASURED_SWEEP_DIR", help="run nothing: print each sweep's work and "
                    "wall time on --cores, at the throughput the finished points of this folder achieved")
    ap.add_argument("--out-root", default="sweeps", help="parent folder of the sweep folders (default ./sweeps)")
    ap.add_argument("--analyse-only", action="store_true", help="do not run, only analyse")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--profile", metavar="FILE", help="LIGGGHTS profile TOML of the points (default: the user's)")
    a = ap.parse_args(argv)
    try:
        for name in a.sweeps:
            path = Path(name) if Path(name).suffix == ".toml" else SWEEPS / f"{name}.toml"
            text = path.read_text()
            data = tomllib.loads(text)
            if a.lifters:
                data["lifters"] = a.lifters
            spec = parse_sweep(data, path, quick=a.quick, base_overrides=TINY if a.tiny else None, source=text)
            out = Path(a.out_root) / (spec.name + ("-quick" if a.quick else "-tiny" if a.tiny else ""))
            if a.estimate:
                print(estimate(spec, a.estimate, a.cores or [spec.cores]))
                continue
            t0 = time.perf_counter()
            if not a.analyse_only:
                res = run_sweep(spec, out, cores=a.cores[0] if a.cores else None, progress=not a.no_progress,
                                profile=resolve_profile(a.profile), log=print)
                print(f"sweep {spec.name}: ran {len(res.ran)}, skipped {len(res.skipped)}, "
                      f"status {res.counts}, wall {time.perf_counter() - t0:.0f} s")
            an = scaleup(out)
            an.save()
            print(an.report())
            print()
    except ConfigError as e:
        print(f"configuration error: {e}", file=sys.stderr)
        return 2
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; finished points are kept, run again to resume", file=sys.stderr)
        return 130
    return 0


def estimate(spec, measured_dir: str, cores: list[int]) -> str:
    """Work per point and the sweep's projected wall time on each core budget (pygrind.scaleup.cost)."""
    thr = measured_throughput(measured_dir)
    works = [point_work(p.cfg) for p in spec.points]
    lines = [f"sweep {spec.name}: {len(works)} points, {sum(works):.3g} particle-steps "
             f"({min(works):.3g}-{max(works):.3g} per point), {spec.procs_per_point} rank(s) per point; "
             f"{thr.describe()}"]
    for c in cores:
        slots = max(1, c // spec.procs_per_point)
        h = makespan_s(works, thr.per_core * spec.procs_per_point, slots) / 3600
        lines.append(f"  on {c} cores ({min(slots, len(works))} points at a time): {h:.2f} h")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
