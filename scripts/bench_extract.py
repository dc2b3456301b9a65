"""Benchmark: CPU seconds per dump frame of the energy extractor, or of two versions side by side.

    .venv/bin/python scripts/bench_extract.py RUN_DIR [--rounds N] [--work DIR] [--keep]
    .venv/bin/python scripts/bench_extract.py RUN_DIR --against GITREV [--rounds N] ...

RUN_DIR is a run folder whose dumps are regular files (FIFOs replaced by files, e.g. a recording made
with the runner's extractor start disabled). It is not modified: each version extracts its own
copy of it (`--work`, default a temporary folder; the large dump files are hard links where the
file system allows, else copies) in a child process of its own, the way the runner's extractor
process does (`python -m pygrind.energy.extract RUN_DIR`, i.e. `pygrind.energy.extract.main`). The
time is that child's CPU time around main (time.process_time: every thread of the process, the
reader threads included; the interpreter start and imports left out), divided by the number of
frames extracted (energy.h5's n_frames).

`--fifo` reads the dumps through FIFOs, as in a recording: before each extraction the dump files of
the copy are FIFOs, each fed from RUN_DIR's file by a `cat` process of its own (not counted), so
the reader threads pay the pipe's partial reads as they do behind LIGGGHTS.

`--against GITREV` also extracts with the extractor at GITREV: a temporary `git worktree` of that
revision (removed afterwards) is put first on the child's PYTHONPATH. The two versions alternate
for `--rounds` rounds (which one goes first alternates too), so that the load of a shared machine
falls on both alike; each round prints both times and their ratio GITREV / this tree, the end the
median and range of the ratios and each version's median ms per frame. After the first round the
two energy.h5 files are compared: the events table and the energy books (/balance) bit for bit
("bitwise identical"), or else the counts, the order and every integer and boolean column exactly and
the float columns to the tolerance of tests/test_extract_reference.py (1e-11 relative, with a floor
of 1e-14 of the column's largest value), saying which columns differ and by how much.

Without `--against` it times this tree alone (`--rounds` extractions).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: tests/test_extract_reference.py: relative tolerance of the float columns and the floor, as a
#: fraction of the column's largest |value|
FLOAT_RTOL = 1e-11
FLOAT_ATOL_OF_SCALE = 1e-14
#: large files linked rather than copied into each version's run folder
LINK_BYTES = 1 << 20

CHILD = r"""
import json, sys, time
import h5py
import pygrind
from pygrind.energy.extract import main
t0 = time.process_time()
rc = main([sys.argv[1]])
cpu = time.process_time() - t0
with h5py.File(sys.argv[1] + "/energy.h5", "r") as f:
    a = f.attrs
    out = {"rc": rc, "cpu_s": cpu, "n_frames": int(a["n_frames"]), "n_events": int(a["n_events"]),
           "complete": bool(a["complete"]), "pygrind": pygrind.__file__}
print(json.dumps(out))
"""


def dump_files(run_dir: Path) -> list[str]:
    """The dumps of a run folder (deck_columns.json, spec "energy" "files"), relative paths."""
    return list(json.loads((run_dir / "deck_columns.json").read_text())["energy"]["files"].values())


def copy_run(src: Path, dst: Path, skip=()) -> Path:
    """A copy of the run folder src at dst, without its energy.h5 and the relative paths `skip`;
    big files hard-linked if possible."""
    skip = {Path(p) for p in skip}
    for path in src.rglob("*"):
        rel = path.relative_to(src)
        target = dst / rel
        if path.is_dir():
            target.mkdir(parents=True, exist_ok=True)
            continue
        if rel.name.startswith("energy.h5") or rel in skip:
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        if path.stat().st_size >= LINK_BYTES:
            try:
                os.link(path, target)
                continue
            except OSError:
                pass
        shutil.copy2(path, target)
    return dst


def feed_fifos(src: Path, run_dir: Path, dumps: list[str]) -> list[subprocess.Popen]:
    """Make each dump of run_dir a FIFO fed from src's file by a `cat` process; the processes."""
    writers = []
    for rel in dumps:
        fifo = run_dir / rel
        fifo.unlink(missing_ok=True)
        os.mkfifo(fifo)
        writers.append(subprocess.Popen(["sh", "-c", 'exec cat "$0" > "$1"', str(src / rel), str(fifo)]))
    return writers


def extract(tree: Path, run_dir: Path, fifo_from: Path | None = None) -> dict:
    """One extraction of run_dir by the pygrind of `tree`, in a child process (its dumps fed through
    FIFOs from fifo_from's files if given)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    writers = feed_fifos(fifo_from, run_dir, dump_files(fifo_from)) if fifo_from is not None else []
    try:
        out = subprocess.run([sys.executable, "-c", CHILD, str(run_dir)], env=env, cwd=run_dir,
                             capture_output=True, text=True)
    finally:
        for w in writers:
            try:
                w.wait(timeout=10)
            except subprocess.TimeoutExpired:
                w.kill()
                w.wait()
    if out.returncode:
        raise SystemExit(f"extraction by {tree} failed:\n{out.stderr[-4000:]}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if res["rc"]:
        raise SystemExit(f"extraction by {tree} returned {res['rc']}:\n{out.stdout[-2000:]}{out.stderr[-2000:]}")
    if not Path(res["pygrind"]).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"the child imported {res['pygrind']}, not the pygrind of {tree}")
    return res


def _datasets(f: h5py.File, group: str) -> dict:
    return {k: f[group][k][()] for k in f[group]} if group in f else {}


def compare(a: Path, b: Path) -> tuple[str, list[str]]:
    """("bitwise identical" | "within tolerance" | "DIFFERENT", notes) of two energy.h5 files: the
    events and the /balance books."""
    notes, level = [], 0
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        for group in ("events", "balance"):
            da, db = _datasets(fa, group), _datasets(fb, group)
            if sorted(da) != sorted(db):
                return "DIFFERENT", [f"{group}: columns {sorted(da)} vs {sorted(db)}"]
            for c in sorted(da):
                x, y = np.asarray(da[c]), np.asarray(db[c])
                if x.dtype != y.dtype or x.shape != y.shape:
                    return "DIFFERENT", [f"{group}/{c}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}"]
                if x.tobytes() == y.tobytes():
                    continue
                if x.dtype.kind != "f":
                    return "DIFFERENT", [f"{group}/{c}: {int(np.sum(x != y))} of {x.size} values differ"]
                atol = FLOAT_ATOL_OF_SCALE * float(np.nanmax(np.abs(y), initial=0.0))
                close = np.isclose(x, y, rtol=FLOAT_RTOL, atol=atol, equal_nan=True)
                with np.errstate(divide="ignore", invalid="ignore"):
                    rel = np.nanmax(np.where(x == y, 0.0, np.abs(x - y) / np.abs(y)), initial=0.0)
                notes.append(f"{group}/{c}: {int(np.sum(x != y))} of {x.size} differ, max relative {rel:.2g}")
                if not close.all():
                    return "DIFFERENT", notes
                level = max(level, 1)
    return ("bitwise identical", "within tolerance")[level], notes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path, help="a run folder with its dumps as regular files (not modified)")
    ap.add_argument("--against", metavar="GITREV", help="also time the extractor at this git revision")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--work", type=Path, help="folder for the run copies (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the run copies (and their energy.h5)")
    ap.add_argument("--fifo", action="store_true", help="read the dumps through FIFOs fed by cat (as in a recording)")
    args = ap.parse_args(argv)
    src = args.run_dir.resolve()
    if not (src / "deck_columns.json").exists():
        raise SystemExit(f"{src} is not a run folder (no deck_columns.json)")
    work = Path(tempfile.mkdtemp(prefix="bench_extract_", dir=args.work))
    rev_tree = None
    try:
        versions = {"this tree": ROOT}
        if args.against:
            rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", args.against], check=True,
                                 capture_output=True, text=True).stdout.strip()
            rev_tree = work / f"tree-{rev}"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(rev_tree), rev], check=True,
                           capture_output=True, text=True)
            versions = {rev: rev_tree, "this tree": ROOT}
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True).stdout.strip()
        print(f"run {src}; this tree {ROOT} at {head}{' (modified)' if dirty else ''}"
              + (f"; against {args.against} = {rev}" if args.against else "")
              + ("; dumps through FIFOs" if args.fifo else "; dumps read as files"))
        skip = dump_files(src) if args.fifo else ()
        runs = {name: copy_run(src, work / f"run-{i}", skip) for i, name in enumerate(versions)}
        times = {name: [] for name in versions}
        frames = {}
        names = list(versions)
        for r in range(args.rounds):
            order = names if r % 2 == 0 else names[::-1]
            line = []
            for name in order:
                res = extract(versions[name], runs[name], src if args.fifo else None)
                frames[name] = res["n_frames"]
                times[name].append(res["cpu_s"] / max(res["n_frames"], 1))
                line.append(f"{name}: {1e3 * times[name][-1]:.3f} ms/frame ({res['cpu_s']:.2f} s, "
                            f"{res['n_frames']} frames, {res['n_events']} events)")
            if len(names) == 2:
                line.append(f"ratio {times[names[0]][-1] / times[names[1]][-1]:.3f}")
            print(f"round {r + 1}: " + "; ".join(line), flush=True)
            if r == 0 and len(names) == 2:
                verdict, notes = compare(runs[names[0]] / "energy.h5", runs[names[1]] / "energy.h5")
                print(f"events and balance of the two versions: {verdict}")
                for n in notes:
                    print(f"  {n}")
        for name in names:
            t = times[name]
            print(f"{name}: median {1e3 * statistics.median(t):.3f} ms/frame (range {1e3 * min(t):.3f} .. "
                  f"{1e3 * max(t):.3f}) over {len(t)} rounds, {frames[name]} frames")
        if len(names) == 2:
            ratios = [a / b for a, b in zip(times[names[0]], times[names[1]])]
            print(f"ratio {names[0]} / this tree (CPU per frame): median {statistics.median(ratios):.3f} "
                  f"(range {min(ratios):.3f} .. {max(ratios):.3f}) over {len(ratios)} rounds")
    finally:
        if rev_tree is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(rev_tree)],
                           capture_output=True)
        if args.keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
