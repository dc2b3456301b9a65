"""Default (sampled) mode against the every-step reference on the same trajectory.

Dumping does not change a LIGGGHTS trajectory, so the frames of a default-mode dump (every k steps)
are exactly the frames of the reference dump (every step) whose step is a multiple of k:
`subsample_dump` cuts them out, and both are extracted from one run. `compare_events` computes the
acceptance numbers of issue 3: total dissipated energy per rock over the recording window, and the
spectrum of the top size class bin by bin.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

_TS = b"ITEM: TIMESTEP\n"


def copy_settled_run(src: str | Path, dst: str | Path):
    """Copy what the rotate stage needs from a settled run folder (config.toml, rotate.in, meshes,
    post/initial.dump, post/settled.restart) into a fresh dst; return (cfg, derived, deck_columns)."""
    import json
    import shutil

    from ..config import load_config
    from ..derived import derive
    src, dst = Path(src), Path(dst)
    shutil.rmtree(dst, ignore_errors=True)
    (dst / "post").mkdir(parents=True)
    for f in ("config.toml", "rotate.in"):
        shutil.copy(src / f, dst / f)
    shutil.copytree(src / "meshes", dst / "meshes")
    for f in ("initial.dump", "settled.restart"):
        shutil.copy(src / "post" / f, dst / "post" / f)
    cfg = load_config(dst / "config.toml")
    return cfg, derive(cfg), json.loads((src / "deck_columns.json").read_text())


def subsample_dump(src: str | Path, dst: str | Path, every: int, chunk: int = 1 << 24) -> int:
    """Write the frames of `src` whose step is a multiple of `every` to `dst`; returns frames kept."""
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
