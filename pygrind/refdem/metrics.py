"""Cross-check metrics from a run folder's common outputs (either engine: refdem or LIGGGHTS).

Inputs are only ``series.csv``, ``post/particles.dump`` and ``energy.h5`` (see :mod:`pygrind.refdem.run`),
so the same functions serve both engines.  "After stabilization" means t >= t_record_start_s (energy.h5
attrs; summary.json as a fallback).

Charge shoulder and toe (definition used here).  The drum turns so that wall points move from the bottom
towards +x and up (polar angle from +x towards +z grows).  For a snapshot, take the particles whose
surface is within one ball diameter of the shell (rho + r > R - d_ball, rho = sqrt(x^2 + z^2)) and their
angle in the x-z plane measured from the lowest point of the drum, phi = atan2(x, -z) (degrees,
positive on the rising +x side).  Their volume is binned around the circle (``bin_deg`` = 10 deg) and
smoothed over three bins; bins holding less than ``frac`` (0.1) of the fullest are "empty".  The longest
circular run of empty bins is the free part of the shell; its complement is the charge's contact with the
shell.  The toe angle is where that arc starts (the falling side, usually negative: where the charge meets
the shell) and the shoulder angle where it ends on the rising side (toe + arc length; it may exceed 180
if the charge is carried over the top).  Bin edges give a resolution of ``bin_deg``.  The sparse
particles that lifters carry above the shoulder, or that land beyond the toe, fall below ``frac`` and do
not move the edges.  Angles are averaged over the snapshots after stabilization.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..energy.store import KIND_BALL, KIND_ROCK, KIND_WALL, load_energy

THRESHOLDS_J_PER_KG = (0.1, 1.0, 3.0)


def record_start_s(run_dir: str | Path) -> float:
    """t_record_start_s of a run folder (energy.h5 attrs, else summary.json)."""
    run_dir = Path(run_dir)
    try:
        return float(load_energy(run_dir).attrs["t_record_start_s"])
    except Exception:
        s = json.loads((run_dir / "summary.json").read_text())
        return float(s["t_record_start_s"])


def load_series(run_dir: str | Path) -> pd.DataFrame:
    return pd.read_csv(Path(run_dir) / "series.csv")


def _recorded_series(run_dir: str | Path, t_start_s: float | None) -> pd.DataFrame:
    """series.csv rows with t_s >= t_start (default: record start); an error if there are none."""
    s = load_series(run_dir)
    t0 = record_start_s(run_dir) if t_start_s is None else t_start_s
    sel = s["t_s"] >= t0
    if not sel.any():
        raise ValueError(f"{run_dir}: series.csv has no row at or after t = {t0} s")
    return s.loc[sel]


def mean_power_W(run_dir: str | Path, t_start_s: float | None = None) -> float:
    """Mean mill power draw (W) over series.csv rows with t_s >= t_start (default: record start)."""
    return float(_recorded_series(run_dir, t_start_s)["power_W"].mean())


def mean_speeds_m_s(run_dir: str | Path, t_start_s: float | None = None) -> tuple[float, float]:
    """(mean ball speed, mean rock speed) in m/s after stabilization, from series.csv."""
    s = _recorded_series(run_dir, t_start_s)
    return float(s["mean_ball_speed_m_s"].mean()), float(s["mean_rock_speed_m_s"].mean())


def read_dump(path: str | Path):
    """Yield (timestep, DataFrame) per frame of a LIGGGHTS `dump custom` text file (columns by name);
    the run folder's shared snapshot reader (a truncated last frame is skipped)."""
    from ..engine.results import read_snapshots
    yield from read_snapshots(path)


def charge_angles_deg(frame: pd.DataFrame, radius_m: float, ball_diameter_m: float, bin_deg: float = 10.0,
                      frac: float = 0.1) -> tuple[float, float]:
    """(shoulder, toe) angles in degrees from the drum bottom for one snapshot (module docstring)."""
    if not (0 < frac < 1):
        raise ValueError(f"frac = {frac!r}; allowed (0, 1)")
    nb = int(round(360.0 / bin_deg))
    if not (4 <= nb <= 3600) or abs(nb * bin_deg - 360.0) > 1e-9:
        raise ValueError(f"bin_deg = {bin_deg!r}; allowed: 360 / n for an integer n in [4, 3600]")
    x, z, r = frame["x"].to_numpy(), frame["z"].to_numpy(), frame["radius"].to_numpy()
    band = np.hypot(x, z) + r > radius_m - ball_diameter_m
    if band.sum() < 3:
        return math.nan, math.nan
    phi = np.degrees(np.arctan2(x[band], -z[band]))
    edges = -180.0 + bin_deg * np.arange(nb + 1)
    vol, _ = np.histogram(phi, bins=edges, weights=r[band] ** 3)
    smooth = (np.roll(vol, 1) + vol + np.roll(vol, -1)) / 3.0
    empty = smooth < frac * smooth.max()
    if not empty.any():
        return math.nan, math.nan
    # longest circular run of empty bins: unroll twice and scan
    e2 = np.concatenate([empty, empty])
    best_len, best_start, run = 0, 0, 0
    for k in range(2 * nb):
        run = run + 1 if e2[k] else 0
        if run > best_len and run <= nb:
            best_len, best_start = run, k - run + 1
    toe_bin = (best_start + best_len) % nb           # first occupied bin after the gap
    arc = (nb - best_len) * bin_deg
    toe = float(edges[toe_bin])
    return toe + arc, toe


@dataclass
class ChargeAngles:
    shoulder_deg: float
    toe_deg: float
    n_snapshots: int


def recorded_snapshots(run_dir: str | Path, dt_s: float, t_start_s: float | None = None):
    """The snapshot frames (DataFrames) of post/particles.dump at or after t_start (default the
    record start), in time order."""
    t0 = record_start_s(run_dir) if t_start_s is None else t_start_s
    for step, fr in read_dump(Path(run_dir) / "post" / "particles.dump"):
        if step * dt_s + 0.5 * dt_s >= t0:
            yield fr


def charge_angles(run_dir: str | Path, radius_m: float, ball_diameter_m: float, dt_s: float,
                  t_start_s: float | None = None) -> ChargeAngles:
    """Shoulder and toe angles averaged over the snapshots at or after t_start (default record start)."""
    sh, to = [], []
    for fr in recorded_snapshots(run_dir, dt_s, t_start_s):
        a, b = charge_angles_deg(fr, radius_m, ball_diameter_m)
        if not math.isnan(a):
            sh.append(a)
            to.append(b)
    if not sh:
        return ChargeAngles(math.nan, math.nan, 0)
    return ChargeAngles(float(np.mean(sh)), float(np.mean(to)), len(sh))


def rocks_next_to_balls(run_dir: str | Path, dt_s: float, t_start_s: float | None = None,
                        gap: float = 0.05) -> float:
    """Fraction of rocks within (1 + gap) (R_ball + r_rock) of a ball centre, averaged over the
    snapshots at or after t_start (default record start): how well rocks and balls are mixed, which
    sets the share of ball-rock collisions (the energetic ones)."""
    from scipy.spatial import cKDTree
    fr_ = []
    for fr in recorded_snapshots(run_dir, dt_s, t_start_s):
        x = fr[["x", "y", "z"]].to_numpy()
        ball = (fr["type"] == 1).to_numpy()
        r = fr["radius"].to_numpy()
        if not ball.any() or ball.all():
            continue
        d, k = cKDTree(x[ball]).query(x[~ball])
        fr_.append(float((d < (1 + gap) * (r[ball][k] + r[~ball])).mean()))
    return float(np.mean(fr_)) if fr_ else math.nan


def collision_stats(run_dir: str | Path, thresholds=THRESHOLDS_J_PER_KG) -> dict[str, float]:
    """Recorded (stabilized) events: rate per rock per second and counts above energy thresholds (J/kg).

    The rate counts event rows (one per receiving rock, so a rock-rock contact counts for both rocks)
    divided by the number of rocks and the recording duration.
    """
    data = load_energy(run_dir)
    ev = data.recorded()
    n_rocks = len(data.rocks())
    T = data.record_duration_s
    out = {"n_events": float(len(ev)),
           "rate_per_rock_per_s": float(len(ev) / (n_rocks * T)) if n_rocks and T > 0 else math.nan}
    e = ev["energy_J_per_kg"].to_numpy()
    for th in thresholds:
        out[f"n_above_{th:g}_J_per_kg"] = float((e > th).sum())
    # share of the tangential work (viscous + friction) per partner kind: the part of the LIGGGHTS
    # reconstruction (stick/slip from dumps) that the exact per-step numpy DEM checks most directly
    for kind, name in ((KIND_ROCK, "rock"), (KIND_BALL, "ball"), (KIND_WALL, "wall")):
        m = (ev["partner_kind"] == kind).to_numpy()
        en, et = ev["e_normal_J"].to_numpy()[m].sum(), ev["e_tangential_J"].to_numpy()[m].sum()
        out[f"tangential_share_{name}"] = float(et / (en + et)) if en + et > 0 else math.nan
    return out


def run_config(run_dir: str | Path):
    """The MillConfig of a run folder: energy.h5's config_toml attr, else config.toml in the folder."""
    import tomllib

    from ..config import from_dict
    run_dir = Path(run_dir)
    try:
        text = load_energy(run_dir).attrs["config_toml"]
    except Exception:
        p = run_dir / "config.toml"
        if not p.exists():
            raise FileNotFoundError(f"{run_dir}: neither energy.h5 (config_toml) nor config.toml found")
        text = p.read_text()
    return from_dict(tomllib.loads(text))


def run_metrics(run_dir: str | Path) -> dict[str, float]:
    """All cross-check metrics of one run folder (either engine), after stabilization.

    Keys: power_W, ball_speed_m_s, rock_speed_m_s, shoulder_deg, toe_deg, rate_per_rock_per_s,
    n_events, n_above_<th>_J_per_kg for th in THRESHOLDS_J_PER_KG, tangential_share_{rock,ball,wall},
    rocks_next_to_balls.
    """
    from ..derived import derive
    cfg = run_config(run_dir)
    d = derive(cfg)
    vb, vr = mean_speeds_m_s(run_dir)
    ang = charge_angles(run_dir, d.D / 2, d.d_ball, d.dt)
    out = {"power_W": mean_power_W(run_dir), "ball_speed_m_s": vb, "rock_speed_m_s": vr,
           "shoulder_deg": ang.shoulder_deg, "toe_deg": ang.toe_deg,
           "rocks_next_to_balls": rocks_next_to_balls(run_dir, d.dt)}
    out.update(collision_stats(run_dir))
    return out
