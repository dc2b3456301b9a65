"""Pure readers of a LIGGGHTS run folder's files (no engine needed, so they also serve a failed run):
the thermo series of both stages' logs with the torque file's interval means, the particle
snapshots, the per-type particle counts of the settled bed, whether a snapshot lies inside the drum.
Tested on the committed run folder tests/fixtures/run_tiny; the dump parsers themselves are in
:mod:`pygrind.engine.dumpfiles`, the log parsers in :mod:`pygrind.engine.logparse`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd

from ..fileio import read_text
from .dumpfiles import read_custom
from .logparse import parse_thermo_file

SERIES_COLUMNS = {"t_s": "simulation time (s)", "stage": "settle or rotate",
                  "mean_ball_speed_m_s": "mean ball speed (m/s)", "mean_rock_speed_m_s": "mean rock speed (m/s)",
                  "torque_Nm": "torque of the particles on the drum about its axis (N m), positive opposes rotation; "
                               "mean over every step of the thermo interval ending at t_s (post/torque.txt; NaN "
                               "before the first complete interval of the rotate stage)",
                  "power_W": "mill power draw = torque * omega (W)", "kinetic_energy_J": "total kinetic energy (J)",
                  "atoms": "particles in the simulation"}


def read_snapshots(path: str | Path) -> Iterator[tuple[int, pd.DataFrame]]:
    """Frames of a `dump custom` file as (timestep, DataFrame with the ITEM: ATOMS columns).

    A truncated last frame is skipped (see pygrind.engine.dumpfiles.read_custom)."""
    for fr in read_custom(path):
        df = pd.DataFrame(fr.columns)
        for c in ("id", "type"):
            if c in df:
                df[c] = df[c].astype("int64")
        yield fr.step, df


def last_snapshot(path: str | Path) -> tuple[int, pd.DataFrame] | None:
    """The last complete frame of a snapshot dump as (timestep, DataFrame), None if it has none."""
    last = None
    for frame in read_snapshots(path):
        last = frame
    return last


#: largest post/torque.txt read (a line per torque interval)
MAX_TORQUE_BYTES = 1 << 30


def read_torque(path: str | Path) -> pd.Series:
    """post/torque.txt (`fix ave/time ... file`) as a Series: last step of each interval -> total torque
    (N m, the sum of the mesh columns), the mean over every step of the interval. Lines whose width
    differs from the header's (a killed run's last line) or that do not parse are dropped."""
    lines = read_text(path, "torque file", MAX_TORQUE_BYTES).splitlines()
    header = [ln for ln in lines if ln.startswith("# TimeStep")]
    width = len(header[0].split()) - 1 if header else None
    rows = {}
    for line in lines:
        parts = line.split()
        if line.startswith("#") or not parts or (width is not None and len(parts) != width):
            continue
        try:
            rows[int(parts[0])] = sum(float(v) for v in parts[1:])
        except ValueError:
            continue
    return pd.Series(rows, dtype=float)


def thermo_series(run_dir: Path, deck_files: dict, dt: float, omega: float) -> pd.DataFrame:
    frames = []
    # a run with the stabilisation as a stage of its own has its first part in log.stabilize
    logs = [("settle", "log_settle"), ("rotate", "log_stabilize"), ("rotate", "log_rotate")]
    torque_files = [run_dir / deck_files[k] for k in ("torque_stabilize", "torque") if k in deck_files]
    for stage, key in logs:
        if key not in deck_files:
            continue
        p = run_dir / deck_files[key]
        if not p.exists():
            continue
        th = parse_thermo_file(p)
        cols = list(th.columns)
        if th.empty or len(cols) < 5:      # a stage that failed before its first thermo line
            continue
        # header names are truncated by LIGGGHTS; the deck's order is: step atoms ke vball vrock torque(s)
        df = pd.DataFrame({"t_s": th[cols[0]].to_numpy() * dt, "stage": stage,
                           "atoms": th[cols[1]].to_numpy(), "kinetic_energy_J": th[cols[2]].to_numpy(),
                           "mean_ball_speed_m_s": th[cols[3]].to_numpy(),
                           "mean_rock_speed_m_s": th[cols[4]].to_numpy()})
        if stage == "rotate":
            torque = th[cols[5:]].sum(axis=1).to_numpy()
            tq = [f for f in torque_files if f.exists()]
            if tq:  # interval means (fix ave/time) replace the single-step thermo values
                avg = pd.concat([read_torque(f) for f in tq])
                torque = pd.Series(th[cols[0]].to_numpy()).map(avg[~avg.index.duplicated(keep="last")]).to_numpy(float)
            df["torque_Nm"] = torque
            df["power_W"] = torque * omega
        else:
            df["torque_Nm"] = df["power_W"] = np.nan
        frames.append(df)
    if not frames:
        return pd.DataFrame(columns=list(SERIES_COLUMNS))
    # the step a restart continues from is in the thermo of both stages around it: kept once, the later
    out = pd.concat(frames, ignore_index=True)
    return out[~out.duplicated(["stage", "t_s"], keep="last")].reset_index(drop=True)


def type_counts(initial_dump: str | Path) -> dict[int, int]:
    """Particles per atom type of a snapshot's last frame (the settled bed: post/initial.dump)."""
    fr = last_snapshot(initial_dump)
    if fr is None or "type" not in fr[1]:
        return {}
    vc = fr[1]["type"].value_counts().sort_index()
    return {int(k): int(v) for k, v in vc.items()}


def particles_inside(df: pd.DataFrame, radius_m: float, length_m: float, tol_m: float = 1e-3) -> dict:
    r = np.hypot(df["x"].to_numpy(float), df["z"].to_numpy(float)) + df["radius"].to_numpy(float)
    y = df["y"].to_numpy(float)
    outside = (r > radius_m + tol_m) | (y < -tol_m) | (y > length_m + tol_m)
    return {"n_particles": int(len(df)), "n_outside": int(outside.sum()),
            "max_radial_extent_m": float(r.max()) if len(r) else 0.0}
