#!/usr/bin/env python
"""What one DEM point costs: this tree's whole pipeline (`pygrind run`) against another version's, on
the same condition, side by side in one invocation.

Each round runs the condition once with each version, alternating (old, new, old, new, ...), each
in its own run folder from its own settling (both from the condition's seed), with the LIGGGHTS
profile of the environment (default: 2 ranks for settling, 1 rank + the extractor for the rotation).
It prints per run the settle and rotate wall times (the rotate stage until the extractor has
finished), the rotation's wall time per simulated second, the events recorded, and per round the
new / old ratios; at the end their medians. `--plain` adds the same runs with energy.mode = off (no
contact dumps, no extractor), for the cost of the extraction within each version (with / without).

    python scripts/bench_point.py                               # the main job's condition, 2 rounds
    python scripts/bench_point.py --rounds 3 --plain            # and the extraction's cost
    python scripts/bench_point.py --against 581872a --set sim.record_time_s=5 --set sim.stabilization_time_s=5

The other version runs from a temporary `git worktree` of --against (removed afterwards), with this
machine's Python and packages. Machines of one kind differ severalfold in speed, and a shared
machine's speed drifts: compare the ratios of one invocation, not times across invocations.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the main job's condition (scripts/run_base_case.sh)
MAIN_JOB = ["sim.stabilization_time_s=2.0", "sim.record_time_s=2.0", "energy.samples_per_contact=3"]


def run_point(tree: Path, out: Path, overrides: list[str]) -> dict:
    """`python -m pygrind run` of the tree `tree` into `out`; the run's wall times and counts."""
    cmd = [sys.executable, "-m", "pygrind", "run", "--out", str(out), "--no-progress"]
    for ov in overrides:
        cmd += ["--set", ov]
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    p = subprocess.run(cmd, cwd=out.parent, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{tree}: pygrind run failed ({p.returncode}):\n{p.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    w = s["wall_time_s"]
    rotation_s = s["durations_s"]["stabilization"] + s["durations_s"]["record"]
    rotate = w.get("stabilize", 0.0) + w["rotate"] + w.get("extract_after_engine", 0.0)
    return {"settle_s": w["settle"], "rotate_s": rotate, "rotate_per_sim_s": rotate / rotation_s,
            "events": (s.get("energy") or {}).get("events"),
            "run_code": s.get("code", {}).get("run_code")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", default="581872a", help="the other version (a git revision; default 581872a)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of (old, new) runs (default 2)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                    help="condition overrides after the main job's (repeatable)")
    ap.add_argument("--plain", action="store_true", help="also run each version with energy.mode = off")
    ap.add_argument("--out", help="folder for the run folders (default: a temporary folder, kept)")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        raise SystemExit("--rounds: allowed >= 1")
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_point_"))
    root.mkdir(parents=True, exist_ok=True)
    old_tree = Path(tempfile.mkdtemp(prefix="bench_point_old_")) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(old_tree), a.against], check=True)
    modes = [("extract", [])] + ([("plain", ["energy.mode=off"])] if a.plain else [])
    rows = []
    try:
        for r in range(a.rounds):
            for mode, extra in modes:
                for name, tree in (("old", old_tree), ("new", ROOT)):
                    out = root / f"r{r}-{mode}-{name}"
                    row = {"round": r, "mode": mode, "version": name,
                           **run_point(tree, out, MAIN_JOB + list(a.set) + extra)}
                    rows.append(row)
                    print(f"[{r}] {mode:7s} {name}  settle {row['settle_s']:7.1f} s  rotate {row['rotate_s']:7.1f} s  "
                          f"= {row['rotate_per_sim_s']:6.1f} s per simulated s  events {row['events']}  run_code {row['run_code']}",
                          flush=True)
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)], check=False)
    (root / "bench_point.json").write_text(json.dumps(rows, indent=1))

    def pick(mode, name, key):
        return [x[key] for x in rows if x["mode"] == mode and x["version"] == name]
    print(f"\nagainst {a.against}, {a.rounds} round(s), condition: main job + {a.set or 'nothing'}")
    for mode, _ in modes:
        for key in ("settle_s", "rotate_s"):
            ratios = [n / o for o, n in zip(pick(mode, "old", key), pick(mode, "new", key))]
            print(f"{mode:7s} {key:9s} new / old: median {statistics.median(ratios):.3f}  "
                  f"(rounds: {', '.join(f'{x:.3f}' for x in ratios)})")
    if a.plain:
        for name in ("old", "new"):
            ratios = [e / p for e, p in zip(pick("extract", name, "rotate_s"), pick("plain", name, "rotate_s"))]
            print(f"{name}: rotate with / without extraction: median {statistics.median(ratios):.3f}  "
                  f"(rounds: {', '.join(f'{x:.3f}' for x in ratios)})")
    print(f"runs in {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
