#!/usr/bin/env python
"""Where the strongest rock-wall and ball-rock contacts happen (docs/validation.md, "The gap to the
thesis"): on which wall (the shell cylinder, an end cap, a lifter's top, leading or trailing face or
one of its top edges), at what angle of the drum, how long they last and whether they slip.

The energy record of a run has no contact positions (a wall event names only the rock). This
script therefore continues a finished run from its last state (post/final.restart, the charge in its
steady state) for --window-s of simulated time with the run's own rotate deck, its contact dumps and
the extractor as in the run, plus two location dumps: every mesh contact's mesh index, triangle and
contact point (`compute wall/gran/local id contactPoint`, at the contact dumps' samples) and every
atom's position every 10 samples. Each wall event of the extraction is matched to the mesh contact
of the same rock that starts and ends at its first and last sample; a wall event without one is a
contact with the shell cylinder. Lifter contacts are placed on the lifter's trapezoid (geometry.py)
turned by the drum's angle at the sample.

    python scripts/locate_contacts.py RUN_DIR [--window-s 0.5] [--out REPLAY_DIR] [--top 200]

Prints, for the rock-wall events above the breakage threshold (0.3 J/kg) and for the --top
strongest, the share of count and of effective energy Σ(E - 0.3 J/kg)⁺ per location, with median
duration, tangential share of the dissipation and the fraction of samples that slide
(|F_t| >= 0.99 mu |F_n|, mesh contacts); for the --top strongest ball-rock events the rock's angle and
distance from the axis. The replay folder is kept (its dumps are ~0.3 GB per simulated 0.5 s).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from pygrind.config import load_config
from pygrind.energy.analysis import EFFECTIVE_THRESHOLD_J_PER_KG, KIND_BALL, KIND_WALL
from pygrind.energy.store import load_energy
from pygrind.engine.dumpfiles import read_custom, read_local
from pygrind.engine.frame import to_world
from pygrind.engine.launch import run_engine
from pygrind.engine.profile import resolve_profile
from pygrind.geometry import DrumGeometry
from pygrind.signals import python_child_env

LOC_EVERY_SAMPLES = 10           # atom positions every 10 contact samples
MESH_CAPS, MESH_LIFTERS = 0, 1   # mesh index in fix wall/gran (deck_columns.json: contacts_wall.mesh)
EDGE_TOL_M = 0.5e-3              # a contact point within this of a lifter's top corner is on the edge


def replay_deck(rotate_in: str, n_steps: int, every: int) -> str:
    """The run's rotate deck (its record: the last run command) continued from post/final.restart for
    n_steps, with the location dumps.

    LIGGGHTS allows one wall/gran/local compute per wall fix, so the run's compute gets `pos` in
    front (6 columns: the contact point, then the particle's centre; LIGGGHTS 3.8 leaves
    `contactPoint` zero for mesh contacts) and the run's wall dump reads its columns 6 further on."""
    n_runs = sum(1 for ln in rotate_in.splitlines() if ln.split()[:1] == ["run"])
    out, runs = [], 0
    for line in rotate_in.splitlines():
        w = line.split()
        if w[:1] == ["read_restart"]:
            line = "read_restart    post/final.restart"
        elif w[:1] == ["write_restart"]:
            continue
        elif w[:2] == ["compute", "cwgl"]:
            line = line.replace("wall/gran/local id", "wall/gran/local pos id")
        elif w[:2] == ["dump", "dcwall"]:
            line = re.sub(r"c_cwgl\[(\d+)\]", lambda m: f"c_cwgl[{int(m.group(1)) + 6}]", line)
        elif w[:1] == ["run"]:
            runs += 1
            if runs < n_runs:      # the stabilisation (where rotate.in holds it): already done in the run
                continue
            # contact point (3), centre (3), mesh, triangle, atom id, normal force (3), tangential force (3)
            out += [f"dump dloc all local {every} post/wall_loc.txt "
                    + " ".join(f"c_cwgl[{k}]" for k in range(1, 16)),
                    f"dump dpos all custom {every * LOC_EVERY_SAMPLES} post/positions.txt id x y z"]
            line = f"run             {n_steps}"
        out.append(line)
    if runs not in (1, 2) or "pos id" not in "\n".join(out):
        raise SystemExit(f"rotate.in: not a pygrind rotate deck ({runs} run commands, want 1 or 2, and compute cwgl)")
    return "\n".join(out) + "\n"


def prepare(run: Path, rep: Path, window_s: float) -> tuple[dict, int]:
    """Replay folder: the deck, a copy of the run's inputs, deck_columns.json for the new window."""
    if not (run / "post" / "final.restart").exists():
        raise SystemExit(f"{run}: no post/final.restart (only a complete run can be continued)")
    if rep.exists():
        shutil.rmtree(rep)
    (rep / "post").mkdir(parents=True)
    shutil.copytree(run / "meshes", rep / "meshes")
    for f in ("config.toml", "post/initial.dump", "post/final.restart"):
        shutil.copy2(run / f, rep / f)
    cols = json.loads((run / "deck_columns.json").read_text())
    spec, dt = cols["energy"], float(cols["dt_s"])
    first = cols["steps"]["settle"] + cols["steps"]["rotate"]
    n = int(round(window_s / dt / spec["every"])) * spec["every"]
    spec.update(first_step=first, last_step=first + n, t_stabilization_s=first * dt,
                t_record_end_s=(first + n) * dt)
    (rep / "deck_columns.json").write_text(json.dumps(cols, indent=1))
    (rep / "replay.in").write_text(replay_deck((run / "rotate.in").read_text(), n, spec["every"]))
    return cols, n


def execute(rep: Path, cols: dict) -> None:
    """LIGGGHTS (the machine's LIGGGHTS profile, one rank) on replay.in with the extractor beside it."""
    for rel in cols["energy"]["fifos"]:
        os.mkfifo(rep / rel)
    with open(rep / "extract.log", "w") as log:
        ex = subprocess.Popen([sys.executable, "-m", "pygrind.energy.extract", str(rep.resolve())], cwd=rep,
                              stdout=log, stderr=subprocess.STDOUT, env=python_child_env())
    try:
        rc_engine = run_engine(resolve_profile(), rep, "replay.in", "log.replay", 1)
    finally:
        rc = ex.wait()
    if rc_engine or rc:
        raise SystemExit(f"replay failed: liggghts rc {rc_engine}, extractor rc {rc} (see {rep})")


def read_local_table(path: Path, names: list[str]) -> pd.DataFrame:
    """A `dump local` text file as one table with each row's step (pygrind.engine.dumpfiles)."""
    frames, _ = read_local(path, len(names))
    frames = [f for f in frames if len(f.data)]
    return pd.DataFrame(np.vstack([f.data for f in frames]), columns=names).assign(
        step=np.concatenate([np.full(len(f.data), f.step, dtype=np.int64) for f in frames]))


def read_positions(path: Path) -> pd.DataFrame:
    """The positions dump (id x y z, engine frame) as one table with each row's step."""
    rows = [pd.DataFrame({"step": fr.step, **{c: fr.columns[c] for c in ("id", "x", "y", "z")}})
            for fr in read_custom(path)]
    return pd.concat(rows, ignore_index=True).astype({"id": np.int64})


def positions_at(pos: pd.DataFrame, ev: pd.DataFrame, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """World x and z (m) of each event's rock at the first position sample from the event's middle on."""
    psteps = np.unique(pos["step"].to_numpy())
    mid = np.round(0.5 * (ev["t_start_s"] + ev["t_end_s"]).to_numpy() / dt)
    near = psteps[np.clip(np.searchsorted(psteps, mid), 0, len(psteps) - 1)]
    p = pos.set_index(["step", "id"]).loc[list(zip(near, ev["particle_id"]))]
    xw, _, zw = to_world(p[["x", "y", "z"]].to_numpy()).T
    return xw, zw


def lifter_place(xw, zw, rot_rad, geo: DrumGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Which part of a lifter a contact point in the x-z plane is on: 'top', 'leading', 'trailing',
    'leading edge', 'trailing edge' (the +s side leads: the drum turns from +x towards +z), and the
    point's distance (m) from the lifter's trapezoid turned by rot_rad (a check of the placement)."""
    ang = np.arctan2(zw, xw) - rot_rad
    lifter = np.round(ang / (2 * math.pi / geo.n_lifters))
    th = lifter * 2 * math.pi / geo.n_lifters + rot_rad
    r = xw * np.cos(th) + zw * np.sin(th)                # radial, in the lifter's frame
    s = -xw * np.sin(th) + zw * np.cos(th)               # tangential
    loc = geo.lifter_local()
    rt, ht = loc[1][0], abs(loc[1][1])
    corner = np.hypot(r - rt, np.abs(s) - ht) < EDGE_TOL_M
    top = np.abs(r - rt) < EDGE_TOL_M
    side = np.where(s > 0, "leading", "trailing")
    place = np.where(corner, np.char.add(side, " edge"), np.where(top, "top", side))
    dist = np.full(len(r), np.inf)
    for a, b in zip(loc, np.roll(loc, -1, axis=0)):      # the trapezoid's four sides
        ab = b - a
        t = np.clip(((r - a[0]) * ab[0] + (s - a[1]) * ab[1]) / ab.dot(ab), 0.0, 1.0)
        dist = np.minimum(dist, np.hypot(a[0] + t * ab[0] - r, a[1] + t * ab[1] - s))
    return place, dist


def wall_locations(rep: Path, cols: dict, cfg, ev: pd.DataFrame, radius: np.ndarray,
                   pos: pd.DataFrame) -> pd.DataFrame:
    """Each rock-wall event with its location: shell, cap, lifter part; phase angle; slip fraction."""
    dt, every = float(cols["dt_s"]), cols["energy"]["every"]
    geo = DrumGeometry.from_config(cfg)
    omega = float(cols["energy"]["wall_omega_rad_s"])
    t_rot0 = cols["steps"]["settle"] * dt
    wl = read_local_table(rep / "post" / "wall_loc.txt", ["cx", "cy", "cz", "px", "py", "pz", "mesh", "tri", "id",
                                                    "fnx", "fny", "fnz", "ftx", "fty", "ftz"]
                          ).astype({"mesh": np.int64, "tri": np.int64, "id": np.int64})
    wl["t"] = wl["step"] * dt
    fn = np.sqrt(wl["fnx"] ** 2 + wl["fny"] ** 2 + wl["fnz"] ** 2)
    ft = np.sqrt(wl["ftx"] ** 2 + wl["fty"] ** 2 + wl["ftz"] ** 2)
    wl["slides"] = (ft >= 0.99 * cfg.contact.friction * fn).astype(float)
    cxw, cyw, czw = to_world(wl[["cx", "cy", "cz"]].to_numpy()).T
    wl["phase_deg"] = np.degrees(np.arctan2(cxw, -czw))
    wl["place"] = "cap"
    lif = (wl["mesh"] == MESH_LIFTERS).to_numpy()
    rot = omega * (wl["t"].to_numpy()[lif] - t_rot0)
    wl.loc[lif, "place"], dist = lifter_place(cxw[lif], czw[lif], rot, geo)
    print(f"lifter contact points: {lif.sum()} samples, at most {dist.max() * 1e3:.3f} mm from the turned "
          f"lifter profile (median {np.median(dist) * 1e3:.3f} mm)")
    # one row per (rock, mesh, sample): the triangle with the largest normal force places it
    wl = wl.assign(fn=fn).sort_values(["id", "mesh", "step", "fn"], ascending=[True, True, True, False],
                                      kind="stable").drop_duplicates(["id", "mesh", "step"])
    # mesh contact runs: one per (rock, mesh, consecutive samples)
    brk = (wl["id"].diff() != 0) | (wl["mesh"].diff() != 0) | (wl["step"].diff() != every)
    wl["run"] = np.cumsum(brk.to_numpy())
    runs = wl.groupby("run").agg(id=("id", "first"), t0=("t", "first"), t1=("t", "last"),
                                 place=("place", lambda p: p.mode().iat[0]), phase=("phase_deg", "median"),
                                 slides=("slides", "mean"))
    runs.index = pd.MultiIndex.from_arrays([runs["id"], np.round(runs["t0"] / dt).astype(np.int64)])
    runs = runs[~runs.index.duplicated()]        # a cap and a lifter contact begun at one sample: rare
    key = runs.index
    ev = ev.copy()
    # an event starts at its first sample less the reconstructed onset (< one sample interval)
    first = np.ceil(ev["t_start_s"].to_numpy() / (dt * every) - 1e-6).astype(np.int64) * every
    k = pd.MultiIndex.from_arrays([ev["particle_id"].to_numpy(), first])
    hit = k.isin(key)
    ev["place"] = "shell"
    ev["phase_deg"] = np.nan
    ev["sliding_samples"] = np.nan
    m = runs.loc[k[hit]]
    ev.loc[hit, "sliding_samples"] = m["slides"].to_numpy()
    ev.loc[hit, "place"] = m["place"].to_numpy()
    ev.loc[hit, "phase_deg"] = m["phase"].to_numpy()
    # the shell contacts' angle: the rock's position at the first sample from the contact's middle on
    sh = ~hit
    xw, zw = positions_at(pos, ev[sh], dt)
    ev.loc[sh, "phase_deg"] = np.degrees(np.arctan2(xw, -zw))
    ev.loc[sh, "gap_to_shell_mm"] = (np.hypot(xw, zw) + radius[ev.loc[sh, "particle_id"].to_numpy()]
                                     - geo.radius_m) * 1e3
    ev["duration_ms"] = (ev["t_end_s"] - ev["t_start_s"]) * 1e3
    et, en = ev["e_tangential_J"].to_numpy(), ev["e_normal_J"].to_numpy()
    ev["tangential_share"] = np.where(et + en > 0, et / np.where(et + en > 0, et + en, 1), np.nan)
    return ev


def table(ev: pd.DataFrame, th: float) -> pd.DataFrame:
    eff = np.clip(ev["energy_J_per_kg"] - th, 0, None)
    ev = ev.assign(eff=eff)
    g = ev.groupby("place")
    out = pd.DataFrame({"events": g.size(), "count share": g.size() / len(ev),
                        "effective energy share": g["eff"].sum() / ev["eff"].sum(),
                        "median E J/kg": g["energy_J_per_kg"].median(),
                        "median duration ms": g["duration_ms"].median(),
                        "median tangential share": g["tangential_share"].median(),
                        "sliding samples": g["sliding_samples"].mean(),
                        "phase deg (median)": g["phase_deg"].median(),
                        "phase deg (IQR)": g["phase_deg"].agg(lambda a: f"{a.quantile(.25):.0f}..{a.quantile(.75):.0f}")})
    return out.sort_values("effective energy share", ascending=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="a complete run folder (pygrind run)")
    ap.add_argument("--window-s", type=float, default=0.5, help="simulated time replayed (s, default 0.5)")
    ap.add_argument("--out", type=Path, help="replay folder (default RUN_DIR-locate)")
    ap.add_argument("--top", type=int, default=200, help="the strongest events tabulated apart (default 200)")
    ap.add_argument("--reuse", action="store_true", help="analyse an existing replay folder again")
    a = ap.parse_args(argv)
    if not 0.01 <= a.window_s <= 5.0:
        raise SystemExit(f"--window-s = {a.window_s}: allowed [0.01, 5]")
    rep = a.out or a.run.with_name(a.run.name + "-locate")
    if a.reuse:
        cols = json.loads((rep / "deck_columns.json").read_text())
    else:
        cols, n = prepare(a.run, rep, a.window_s)
        print(f"replaying {n} steps ({a.window_s} s) of {a.run} in {rep}", flush=True)
        execute(rep, cols)
    window_s = cols["energy"]["t_record_end_s"] - cols["energy"]["t_stabilization_s"]
    cfg = load_config(rep / "config.toml")
    data = load_energy(rep)
    ev = data.recorded()
    th = EFFECTIVE_THRESHOLD_J_PER_KG
    wall = ev[(ev["partner_kind"] == KIND_WALL)]
    parts = data.particles
    radius = np.zeros(int(parts["id"].max()) + 1)
    radius[parts["id"].to_numpy()] = 0.5 * parts["diameter_m"].to_numpy()
    pos = read_positions(rep / "post" / "positions.txt")
    loc = wall_locations(rep, cols, cfg, wall, radius, pos)
    gap = loc["gap_to_shell_mm"].dropna()
    print(f"wall events placed on the shell cylinder: {len(gap)} of {len(loc)}; the rock within 0.5 mm of the "
          f"shell at the first position sample from the contact's middle on: {(gap > -0.5).mean():.1%}")
    pd.set_option("display.width", 200)
    strong = loc[loc["energy_J_per_kg"] > th]
    print(f"\nrock-wall events above {th} J/kg: {len(strong)} of {len(loc)} in {window_s:.3g} s")
    print(table(strong, th).to_string(float_format=lambda x: f"{x:.3g}"))
    top = loc.nlargest(a.top, "energy_J_per_kg")
    print(f"\nthe {a.top} strongest rock-wall events (E >= {top['energy_J_per_kg'].min():.3g} J/kg)")
    print(table(top, th).to_string(float_format=lambda x: f"{x:.3g}"))
    ball = ev[ev["partner_kind"] == KIND_BALL].nlargest(a.top, "energy_J_per_kg")
    xw, zw = positions_at(pos, ball, float(cols["dt_s"]))
    R = DrumGeometry.from_config(cfg).radius_m
    et, en = ball["e_tangential_J"].to_numpy(), ball["e_normal_J"].to_numpy()
    q = lambda v: f"{np.median(v):.3g} ({np.quantile(v, .25):.3g}..{np.quantile(v, .75):.3g})"
    print(f"\nthe {a.top} strongest ball-rock events (E >= {ball['energy_J_per_kg'].min():.3g} J/kg), median (IQR):")
    print(f"  angle from the drum bottom, deg (+ rising side): {q(np.degrees(np.arctan2(xw, -zw)))}")
    print(f"  rock's distance from the axis / R: {q(np.hypot(xw, zw) / R)}")
    print(f"  duration ms: {q((ball['t_end_s'] - ball['t_start_s']).to_numpy() * 1e3)}")
    print(f"  tangential share of the dissipation: {q(et / (et + en))}")
    print(f"  impact speed m/s: {q(ball['v_impact_m_s'].to_numpy())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
