"""Default (sampled) mode against the every-step reference on the same trajectory.

Dumping does not change a LIGGGHTS trajectory, so the frames of a default-mode dump (every k steps)
are exactly the frames of the reference dump (every step) whose step is a multiple of k:
`subsample_dump` cuts them out, and both are extracted from one run. That keeps every-step dumps on
disk (about 0.3 GB per 1000 steps of the base case), so it serves short windows. `stream_modes` does
the same over a whole recording window without storing anything: one LIGGGHTS run writes the
every-step dumps and the sampled ones to FIFOs, each set read by its own extractor into its own
folder. `compare_events` computes the acceptance numbers of the extraction: total dissipated energy per rock
over the recording window, and the spectrum of the top size class bin by bin.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from ..config import load_config
from ..engine.dumps import contact_dump_lines
from ..engine.launch import engine_command, run_engine
from ..engine.profile import resolve_profile
from ..errors import EngineError
from ..quantities import mill_quantities
from ..signals import python_child_env

_TS = b"ITEM: TIMESTEP\n"


def copy_settled_run(src: str | Path, dst: str | Path):
    """Copy what the rotate stage needs from a settled run folder (config.toml, rotate.in, meshes,
    post/initial.dump, post/settled.restart) into a fresh dst; return (cfg, derived, deck_columns)."""
    src, dst = Path(src), Path(dst)
    shutil.rmtree(dst, ignore_errors=True)
    (dst / "post").mkdir(parents=True)
    for f in ("config.toml", "rotate.in"):
        shutil.copy(src / f, dst / f)
    shutil.copytree(src / "meshes", dst / "meshes")
    for f in ("initial.dump", "settled.restart"):
        shutil.copy(src / "post" / f, dst / "post" / f)
    cfg = load_config(dst / "config.toml")
    return cfg, mill_quantities(cfg), json.loads((src / "deck_columns.json").read_text())


def rewrite_rotate_deck(text: str, compute_lines: list[str], dump_lines: list[str], steps: int) -> str:
    """A run's rotate.in with its contact computes and dumps (and snapshots) replaced by the given
    ones, and one run of `steps` rotation steps, dumping from its start (the deck's run without
    dumps, before the recording, is left out)."""
    lines = [ln for ln in text.splitlines()
             if not re.match(r"^(compute\s+(cpgl|cwgl)|dump\s+dc|group\s+en_rocks|dump\s+snap|dump_modify\s+snap|"
                             r"variable\s+cyl_sh)", ln)]
    runs = [k for k, ln in enumerate(lines) if re.match(r"^run\s", ln)]
    out = []
    for k, ln in enumerate(lines):
        if ln.startswith("read_restart"):     # from the settled bed, also when rotate.in continues stabilize.in's
            ln = "read_restart    post/settled.restart"
        if ln.startswith("fix") and "integr" in ln and "nve/sphere" in ln:
            out += compute_lines
        if k in runs:
            if k != runs[-1]:
                continue
            out += dump_lines
            ln = f"run {steps}"
        out.append(ln)
    return "\n".join(out) + "\n"


def stream_modes(src: str | Path, dst: str | Path, steps: int, everies: list[int], n_ranks: int = 1,
                 log=print, full_pairs: bool = False, profile=None) -> dict:
    """Run `steps` rotation steps from a settled run folder `src` once, extracting the same trajectory
    at every step (dst/every1) and at each interval k of `everies` (dst/every{k}), streamed through
    FIFOs (nothing stored but the energy.h5 files).  LIGGGHTS runs in dst/every1 on n_ranks ranks with
    the LiggghtsProfile's launcher and executable (None: resolve_profile()); the extractors are `python -m pygrind.energy.extract`, one per folder, as in a normal run.
    `full_pairs`: also extract each k > 1 from the full pair layout (dst/every{k}full, key "{k}full";
    pygrind.engine.dumps.PAIR_COLUMNS) beside the default short one, to check the rebuilt pair rows.
    Returns {k: folder}.  Raises EngineError (LIGGGHTS) or ExtractError (an extractor) on failure."""
    dst = Path(dst).resolve()
    ks = [1] + sorted({int(k) for k in everies if int(k) > 1})
    dirs = {k: dst / f"every{k}" for k in ks}
    if full_pairs:
        dirs.update({f"{k}full": dst / f"every{k}full" for k in ks if k > 1})
    dump_lines, compute_lines = [], []
    for key, d_k in dirs.items():
        k = int(str(key).removesuffix("full"))
        cfg, d, dc = copy_settled_run(src, d_k)
        e = contact_dump_lines(cfg, d, d.dt, dc["steps"], every=k, fifo=True,
                               pair_layout="full" if str(key).endswith("full") else None)
        last = dc["steps"]["settle"] + steps
        e["spec"].update(last_step=last, t_record_end_s=last * d.dt, mode="reference" if k == 1 else "default")
        dc["energy"] = e["spec"]
        (d_k / "deck_columns.json").write_text(json.dumps(dc, indent=1))
        for f in e["files"].values():
            os.mkfifo(d_k / f)
        compute_lines = e["compute_lines"]
        for ln in e["dump_lines"]:     # unique dump ids; FIFO paths relative to LIGGGHTS' folder (every1)
            ln = re.sub(r"^dump (\S+) ", rf"dump \g<1>k{key} ", ln)
            dump_lines.append(ln if key == 1 else ln.replace(" post/", f" ../{d_k.name}/post/"))
    (dirs[1] / "rotate.in").write_text(rewrite_rotate_deck((dirs[1] / "rotate.in").read_text(), compute_lines,
                                                            dump_lines, steps))
    profile = profile or resolve_profile()
    engine_command(profile, "rotate.in", "log.rotate", n_ranks)       # LIGGGHTS is there, before the readers start
    ex = {k: subprocess.Popen([sys.executable, "-m", "pygrind.energy.extract", str(d_k)], cwd=d_k,
                              stdout=open(d_k / "extract.log", "w"), stderr=subprocess.STDOUT,
                              env=python_child_env())
          for k, d_k in dirs.items()}
    try:
        rc = run_engine(profile, dirs[1], "rotate.in", "log.rotate", n_ranks)
    except BaseException:
        rc = None
        raise
    finally:
        if rc != 0:                  # the extractors would wait on their FIFOs for ever
            for p in ex.values():
                p.kill()
    if rc:
        raise EngineError(f"LIGGGHTS failed (exit {rc}) in {dirs[1]}; see log.rotate there")
    rcs = {k: p.wait() for k, p in ex.items()}
    bad = {k: rc for k, rc in rcs.items() if rc}
    if bad:
        from .extract import ExtractError
        raise ExtractError(f"extractor failed in {', '.join(str(dirs[k]) for k in bad)}; see extract.log there")
    log(f"streamed {steps} steps, extracted at every {', '.join(map(str, dirs))} steps into {dst}")
    return dirs


def subsample_dump(src: str | Path, dst: str | Path, every: int, chunk: int = 1 << 24) -> int:
    """Write the frames of `src` whose step is a multiple of `every` to `dst`; returns frames kept.
    Text dumps, or binary `dump custom` (``*.bin``, rewritten as one chunk per frame)."""
    if str(src).endswith(".bin"):
        from ..engine.dumpfiles import BinaryCustomParser, write_binary_frame
        p = BinaryCustomParser(str(src))
        kept = 0
        with open(src, "rb") as f, open(dst, "wb") as out:
            while data := f.read(chunk):
                for fr in p.feed(data):
                    if fr.step % every == 0:
                        write_binary_frame(out, fr.step, fr.data)
                        kept += 1
        p.close()
        return kept
    kept = 0
    buf = b""
    with open(src, "rb") as f, open(dst, "wb") as out:
        while True:
            data = f.read(chunk)
            buf += data
            parts = buf.split(_TS)
            tail = parts.pop() if data else None
            for p in parts:
                if not p:
                    continue
                e = p.find(b"\n")
                if int(p[:e]) % every == 0:
                    out.write(_TS + p)
                    kept += 1
            if not data:
                break
            buf = _TS + tail
    return kept


def rock_totals(ev: dict, t0: float, t1: float) -> dict[int, float]:
    """Total energy_J per rock of the events starting in [t0, t1)."""
    t = np.asarray(ev["t_start_s"])
    m = (t >= t0) & (t < t1)
    ids = np.asarray(ev["particle_id"])[m]
    e = np.asarray(ev["energy_J"])[m]
    u, inv = np.unique(ids, return_inverse=True)
    return dict(zip(u.tolist(), np.bincount(inv, e).tolist()))


def compare_events(ref: dict, test: dict, top_ids: np.ndarray, t0: float, t1: float,
                   e_min_J_per_kg: float = 0.01, min_bin_events: int = 100, per_decade: int = 10) -> dict:
    """Acceptance numbers: per-rock totals (J) and the top-size spectrum (counts per log bin)."""
    a, b = rock_totals(ref, t0, t1), rock_totals(test, t0, t1)
    ids = sorted(set(a) | set(b))
    ea = np.array([a.get(i, 0.0) for i in ids])
    eb = np.array([b.get(i, 0.0) for i in ids])
    rel = np.where(ea > 0, eb / np.where(ea > 0, ea, 1) - 1, np.nan)
    out = {"n_rocks": len(ids), "total_ref_J": float(ea.sum()), "total_test_J": float(eb.sum()),
           "total_ratio": float(eb.sum() / ea.sum()) if ea.sum() > 0 else float("nan"),
           "per_rock_abs_dev_median": float(np.nanmedian(np.abs(rel))) if len(rel) else float("nan"),
           "per_rock_abs_dev_p90": float(np.nanpercentile(np.abs(rel), 90)) if len(rel) else float("nan"),
           "per_rock_within_5pct": float(np.nanmean(np.abs(rel) <= 0.05)) if len(rel) else float("nan")}

    def spec(ev):
        t = np.asarray(ev["t_start_s"])
        m = (t >= t0) & (t < t1) & np.isin(np.asarray(ev["particle_id"]), top_ids)
        return np.asarray(ev["energy_J_per_kg"])[m]

    sa, sb = spec(ref), spec(test)
    hi = max(sa.max() if len(sa) else 1.0, sb.max() if len(sb) else 1.0)
    edges = 10.0 ** np.arange(np.floor(np.log10(e_min_J_per_kg)), np.ceil(np.log10(hi)) + 1e-9,
                              1.0 / per_decade)
    ca, cb = np.histogram(sa, edges)[0], np.histogram(sb, edges)[0]
    full = ca >= min_bin_events
    dev = np.where(full, cb / np.maximum(ca, 1) - 1, np.nan)
    out.update({"spectrum_edges_J_per_kg": edges.tolist(), "spectrum_ref": ca.tolist(),
                "spectrum_test": cb.tolist(), "spectrum_bins_checked": int(full.sum()),
                "spectrum_max_abs_dev": float(np.nanmax(np.abs(dev))) if full.any() else float("nan"),
                "n_events_ref": int(len(sa)), "n_events_test": int(len(sb))})
    return out
