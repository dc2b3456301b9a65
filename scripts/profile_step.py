#!/usr/bin/env python
"""Where a LIGGGHTS step of a run goes: the run's rotate deck and variants of it, each with one piece
removed or changed, timed from the run's settled bed on one rank.

Variants (of the recording run of RUN_DIR/rotate.in; contact dumps to regular files in a scratch
folder, no snapshots):
  dumps          the deck as it records: contact computes, pair/wall text dumps, binary atoms dump
  engine         no contact computes or dumps (the stabilisation run)
  no-stress      the meshes without stress (mesh/surface), so no mesh torque
  still-lifters  no move/mesh: the lifters stand still
  no-lifters     no lifter mesh at all
  torque-1       the torque file sampled every step instead of every TORQUE_SAMPLE_EVERY steps
  page-default   neigh_modify without page 20000 (LIGGGHTS' 100000)
  skin-half      half the neighbour skin
each derived from the deck by text edits (`variants`). Every variant is run --rounds times,
alternating, and its median loop time per step printed with LIGGGHTS' own breakdown (Pair, Neigh,
Output, Other). `--callgrind` instead counts instructions per step under valgrind (repeatable
whatever else the machine does; slow, use few --steps), with the ten most expensive functions of
each variant.

    python scripts/profile_step.py RUN_DIR                       # timing, 6000 steps x 3 rounds
    python scripts/profile_step.py RUN_DIR --callgrind --steps 1500 --only engine dumps

RUN_DIR: a run folder of this code with post/settled.restart (any finished `pygrind run`).
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

_PARTS = ("Pair", "Neigh", "Comm", "Outpt", "Other")


def recording_deck(text: str, scratch: Path) -> str:
    """The run's rotate.in as one run of ${N} steps with its contact dumps from the start, written to
    regular files in `scratch`, without snapshots or the final restart."""
    runs = [m.start() for m in re.finditer(r"(?m)^run\s+\d+$", text)]
    if len(runs) == 2:                                  # drop the stabilisation run (no dumps)
        end = text.index("\n", runs[0]) + 1
        text = text[:runs[0]] + text[end:]
    text = re.sub(r"(?m)^run\s+\d+$", "run             ${N}", text)
    text = re.sub(r"(?m)^(dump\s+snap|dump_modify\s+snap|write_restart).*\n", "", text)
    return re.sub(r"post/(contacts_pair|contacts_wall|atoms)\.fifo", lambda m: str(scratch / m.group(1)), text)


def variants(deck: str) -> dict[str, str]:
    """The variants of the module docstring, from the recording deck."""
    engine = re.sub(r"(?m)^(compute\s+c[pw]gl|dump\s+dc).*\n", "", deck)
    out = {"dumps": deck, "engine": engine}
    nostress = engine.replace("mesh/surface/stress", "mesh/surface")
    nostress = re.sub(r" reference_point 0\.0 0\.0 0\.0", "", nostress)
    nostress = re.sub(r" f_shell\[4\]| f_lifters\[4\]", "", nostress)
    out["no-stress"] = nostress
    out["still-lifters"] = re.sub(r"(?m)^fix\s+rot all move/mesh.*\n", "", engine)
    nolift = re.sub(r"(?m)^fix\s+(lifters|rot) .*\n", "", engine)
    out["no-lifters"] = re.sub(r" f_lifters\[4\]", "", nolift.replace("n_meshes 2 meshes shell lifters",
                                                                          "n_meshes 1 meshes shell"))
    out["torque-1"] = re.sub(r"(?m)^(fix\s+torq all ave/time) (\d+) (\d+) (\d+)",
                             lambda m: f"{m.group(1)} 1 {m.group(4)} {m.group(4)}", engine)
    out["page-default"] = engine.replace(" page 20000 one 2000", "")
    out["skin-half"] = re.sub(r"(?m)^neighbor\s+(\S+) bin",
                              lambda m: f"neighbor        {float(m.group(1)) / 2:.6g} bin", engine)
    return out


def _copy_run(run_dir: Path, dst: Path) -> None:
    (dst / "post").mkdir(parents=True)
    shutil.copytree(run_dir / "meshes", dst / "meshes")
    shutil.copy(run_dir / "post" / "settled.restart", dst / "post" / "settled.restart")


def _loop(log: Path) -> tuple[float, dict[str, float]]:
    text = log.read_text()
    loop = float(re.search(r"Loop time of ([0-9.e+-]+)", text).group(1))
    parts = {k: float(m.group(1)) for k in _PARTS
             if (m := re.search(rf"(?m)^{k}\s+time \(%\) = ([0-9.e+-]+)", text))}
    return loop, parts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", help="a finished run folder of this code (post/settled.restart)")
    ap.add_argument("--steps", type=int, default=6000, help="steps per run (default 6000)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    ap.add_argument("--only", nargs="+", help="these variants only")
    ap.add_argument("--callgrind", action="store_true", help="count instructions under valgrind instead")
    a = ap.parse_args(argv)
    run_dir = Path(a.run_dir)
    if not (run_dir / "rotate.in").is_file() or not (run_dir / "post" / "settled.restart").is_file():
        raise SystemExit(f"{run_dir}: not a run folder with rotate.in and post/settled.restart")
    if a.steps < 10 or a.rounds < 1:
        raise SystemExit("--steps: allowed >= 10; --rounds: allowed >= 1")
    work = Path(tempfile.mkdtemp(prefix="profile_step_"))
    _copy_run(run_dir, work / "run")
    vs = variants(recording_deck((run_dir / "rotate.in").read_text(), work))
    names = a.only or list(vs)
    unknown = [n for n in names if n not in vs]
    if unknown:
        raise SystemExit(f"--only: unknown variant {unknown[0]!r}; allowed: {', '.join(vs)}")
    for n in names:
        (work / "run" / f"{n}.in").write_text(vs[n])
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    results: dict[str, list] = {n: [] for n in names}
    rounds = 1 if a.callgrind else a.rounds
    for _ in range(rounds):
        for n in names:
            cmd = ["liggghts", "-in", f"{n}.in", "-var", "N", str(a.steps), "-log", f"log.{n}", "-screen", "/dev/null"]
            if a.callgrind:
                cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file=cg.{n}"] + cmd
            subprocess.run(cmd, cwd=work / "run", env=env, check=True, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
            results[n].append(_loop(work / "run" / f"log.{n}"))
    print(f"{run_dir}: {a.steps} steps per run, 1 rank" + ("" if a.callgrind else f", {rounds} rounds (median)"))
    if a.callgrind:
        for n in names:
            ann = subprocess.run(["callgrind_annotate", f"cg.{n}"], cwd=work / "run", capture_output=True,
                                 text=True).stdout
            total = int(re.search(r"(?m)^\s*([\d,]+) \([ \d.]+%\)\s+PROGRAM TOTALS", ann).group(1).replace(",", ""))
            rows = [(int(m.group(1).replace(",", "")), m.group(2)) for m in
                    re.finditer(r"(?m)^\s*([\d,]+) \([ \d.]+%\)\s+\S*?:(.+?)(?: \[|$)", ann)]
            print(f"\n{n}: {total / a.steps / 1e3:.0f} k instructions per step (the run's set-up included)")
            for cost, fn in rows[:10]:
                print(f"  {cost / a.steps / 1e3:7.0f} k  {cost / total:5.1%}  {fn[:100]}")
    else:
        print(f"{'variant':14s} {'us/step':>8s} " + " ".join(f"{k:>6s}" for k in ("Pair", "Neigh", "Outpt", "Other")))
        for n in names:
            loops = [x[0] for x in results[n]]
            parts = {k: statistics.median(x[1].get(k, 0.0) for x in results[n]) for k in ("Pair", "Neigh", "Outpt", "Other")}
            print(f"{n:14s} {statistics.median(loops) / a.steps * 1e6:8.1f} " +
                  " ".join(f"{parts[k] / a.steps * 1e6:6.1f}" for k in ("Pair", "Neigh", "Outpt", "Other")) +
                  f"   (spread {min(loops) / a.steps * 1e6:.0f}-{max(loops) / a.steps * 1e6:.0f})")
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
