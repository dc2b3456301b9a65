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

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from ..breakage.headline import default_block_s
from ..config import from_dict
from ..energy.store import KIND_BALL, KIND_ROCK, KIND_WALL, load_energy
from ..engine.readers import read_snapshots
from ..quantities import mill_quantities
from ..runfolder import RunSummary

THRESHOLDS_J_PER_KG = (0.1, 1.0, 3.0)


def record_start_s(run_dir: str | Path) -> float:
    """When a run folder's recording starts (s from t = 0): its summary.json's
    durations_s.energies_counted_from, which both engines write."""
    return float(RunSummary.read(run_dir).durations_s["energies_counted_from"])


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
    cfg = run_config(run_dir)
    d = mill_quantities(cfg)
    vb, vr = mean_speeds_m_s(run_dir)
    ang = charge_angles(run_dir, d.D / 2, d.d_ball, d.dt)
    out = {"power_W": mean_power_W(run_dir), "ball_speed_m_s": vb, "rock_speed_m_s": vr,
           "shoulder_deg": ang.shoulder_deg, "toe_deg": ang.toe_deg,
           "rocks_next_to_balls": rocks_next_to_balls(run_dir, d.dt)}
    out.update(collision_stats(run_dir))
    return out


# ----------------------------------------------------------------------------- per time block
#: fewest snapshots a block needs before its snapshot metrics (charge angles, mixing) count
MIN_SNAPSHOTS_PER_BLOCK = 3
#: metric kinds: "mean" (sum of values / number of values), "count" (events; den = the block's share
#: of the record, so the whole-record value is the total count), "rate" (events / exposure in
#: rock-seconds), "share" (a ratio of two sums: tangential / total dissipation)
BLOCK_KINDS = ("mean", "count", "rate", "share")


@dataclass(frozen=True)
class RecordBlocks:
    """The recording window [t0_s, t1_s) of a run cut into n equal time blocks of block_s; tol_s
    (a couple of time steps) absorbs the step rounding of sample times at the window's ends."""
    t0_s: float
    t1_s: float
    block_s: float
    n_blocks: int
    tol_s: float = 0.0

    def index(self, t_s) -> np.ndarray:
        """Block of each time (-1 outside the window; the window's end belongs to the last block)."""
        t = np.asarray(t_s, float)
        b = np.floor((t - self.t0_s + self.tol_s) / self.block_s).astype(int)
        b = np.where((b == self.n_blocks) & (t <= self.t1_s + self.tol_s), self.n_blocks - 1, b)
        return np.where((b >= 0) & (b < self.n_blocks), b, -1)


def record_blocks(run_dir: str | Path, block_s: float | None = None, data=None) -> RecordBlocks:
    """The run's recording window cut into time blocks of about one drum revolution
    (:func:`pygrind.breakage.headline.default_block_s`: at least 4, filling the window exactly);
    data: the run's loaded energy.h5 if at hand."""
    data = load_energy(run_dir) if data is None else data
    t0, t1 = float(data.attr("t_record_start_s")), float(data.attr("t_record_end_s"))
    if not t1 > t0:
        raise ValueError(f"{run_dir}: recording window [{t0}, {t1}] s is empty")
    d = mill_quantities(run_config(run_dir))
    L = default_block_s(t1 - t0, d.period) if block_s is None else float(block_s)
    n = int(math.floor((t1 - t0) / L + 1e-9))
    if n < 2:
        raise ValueError(f"block_s = {L} s leaves {n} block(s) in the {t1 - t0} s record; allowed: at least 2")
    return RecordBlocks(t0, t0 + n * L, L, n, 2.0 * d.dt)


def _sums(idx: np.ndarray, values, n: int) -> np.ndarray:
    ok = idx >= 0
    return np.bincount(idx[ok], weights=np.asarray(values, float)[ok], minlength=n)


def _block(kind: str, num, den) -> dict:
    return {"kind": kind, "num": [float(v) for v in num], "den": [float(v) for v in den]}


def series_blocks(run_dir: str | Path, rb: RecordBlocks) -> dict[str, dict]:
    """Per block: sums and counts of the finite power and mean-speed rows of series.csv (kind "mean")."""
    s = load_series(run_dir)
    idx = rb.index(s["t_s"].to_numpy())
    out = {}
    for key, col in (("power_W", "power_W"), ("ball_speed_m_s", "mean_ball_speed_m_s"),
                     ("rock_speed_m_s", "mean_rock_speed_m_s")):
        v = s[col].to_numpy(float)
        ok = np.isfinite(v)
        out[key] = _block("mean", _sums(idx, np.where(ok, v, 0.0), rb.n_blocks), _sums(idx, ok, rb.n_blocks))
    return out


def snapshot_blocks(run_dir: str | Path, rb: RecordBlocks, radius_m: float, ball_diameter_m: float,
                    dt_s: float, gap: float = 0.05) -> tuple[dict[str, dict], list[int]]:
    """Per block: sums and counts of the charge angles and of the fraction of rocks next to a ball
    over the snapshots in the block (kind "mean"), and the number of snapshots in each block."""
    n = rb.n_blocks
    acc = {k: np.zeros((2, n)) for k in ("shoulder_deg", "toe_deg", "rocks_next_to_balls")}
    n_snap = np.zeros(n, int)
    for step, fr in read_dump(Path(run_dir) / "post" / "particles.dump"):
        b = int(rb.index(step * dt_s)[()])
        if b < 0:
            continue
        n_snap[b] += 1
        sh, to = charge_angles_deg(fr, radius_m, ball_diameter_m)
        if not math.isnan(sh):
            acc["shoulder_deg"][:, b] += (sh, 1.0)
            acc["toe_deg"][:, b] += (to, 1.0)
        x, r = fr[["x", "y", "z"]].to_numpy(), fr["radius"].to_numpy()
        ball = (fr["type"] == 1).to_numpy()
        if ball.any() and not ball.all():
            d, k = cKDTree(x[ball]).query(x[~ball])
            acc["rocks_next_to_balls"][:, b] += (float((d < (1 + gap) * (r[ball][k] + r[~ball])).mean()), 1.0)
    return {k: _block("mean", v[0], v[1]) for k, v in acc.items()}, n_snap.tolist()


def event_blocks(data, rb: RecordBlocks, thresholds=THRESHOLDS_J_PER_KG) -> dict[str, dict]:
    """Per block of a run's energy data (:class:`~pygrind.energy.store.EnergyData`): event rows per
    rock-second ("rate"), rows above each energy threshold ("count"), and tangential and total
    dissipation per partner kind ("share"); see :func:`collision_stats`."""
    ev = data.recorded()
    n, L = rb.n_blocks, rb.block_s
    idx = rb.index(ev["t_start_s"].to_numpy())
    ones = np.ones(len(ev))
    out = {"rate_per_rock_per_s": _block("rate", _sums(idx, ones, n), np.full(n, len(data.rocks()) * L))}
    e = ev["energy_J_per_kg"].to_numpy()
    for th in thresholds:
        out[f"n_above_{th:g}_J_per_kg"] = _block("count", _sums(idx, e > th, n), np.full(n, 1.0 / n))
    en, et = ev["e_normal_J"].to_numpy(), ev["e_tangential_J"].to_numpy()
    for kind, name in ((KIND_ROCK, "rock"), (KIND_BALL, "ball"), (KIND_WALL, "wall")):
        m = (ev["partner_kind"] == kind).to_numpy()
        out[f"tangential_share_{name}"] = _block("share", _sums(idx, np.where(m, et, 0.0), n),
                                                 _sums(idx, np.where(m, en + et, 0.0), n))
    return out


def block_metrics(run_dir: str | Path, block_s: float | None = None) -> dict:
    """Every cross-check metric of one run folder per time block of the record (JSON-ready).

    Returns {"t_record_start_s", "block_s", "n_blocks", "revolution_s", "record_s", "n_rocks", "n_snapshots" (per
    block), "metrics": {key: {"kind", "num", "den"}}}; a metric's value over any set of blocks is
    sum(num) / sum(den) over them (:data:`BLOCK_KINDS`), and over all blocks it is
    :func:`run_metrics`' value on the record cut to whole blocks."""
    data = load_energy(run_dir)
    rb = record_blocks(run_dir, block_s, data)
    d = mill_quantities(run_config(run_dir))
    snap, n_snap = snapshot_blocks(run_dir, rb, d.D / 2, d.d_ball, d.dt)
    metrics = {**series_blocks(run_dir, rb), **snap, **event_blocks(data, rb)}
    return {"t_record_start_s": rb.t0_s, "block_s": rb.block_s, "n_blocks": rb.n_blocks, "revolution_s": d.period,
            "record_s": rb.n_blocks * rb.block_s, "n_rocks": len(data.rocks()),
            "n_snapshots": n_snap, "metrics": metrics}
