"""Reading a run folder's results: thermo series, snapshots, VTK for ParaView, figures, summary.json.

Pure functions of the files in the run folder (no engine needed), so they also serve a failed run.
"""
from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd

from ..config import MillConfig
from ..fileio import atomic_write_json, atomic_write_text
from ..provenance import code_version
from .deck import stage_ranks
from .profile import LiggghtsProfile
from ..derived import derive

SERIES_COLUMNS = {"t_s": "simulation time (s)", "stage": "settle or rotate",
                  "mean_ball_speed_m_s": "mean ball speed (m/s)", "mean_rock_speed_m_s": "mean rock speed (m/s)",
                  "torque_Nm": "torque of the particles on the drum about its axis (N m), positive opposes rotation; "
                               "mean over every step of the thermo interval ending at t_s (post/torque.txt; NaN "
                               "before the first complete interval of the rotate stage)",
                  "power_W": "mill power draw = torque * omega (W)", "kinetic_energy_J": "total kinetic energy (J)",
                  "atoms": "particles in the simulation"}


def run_status(run_dir: str | Path, require_energy: bool | None = None) -> str:
    """'complete', or why a run folder is not: 'running' or 'killed' (its run.lock names a live or
    a dead pygrind: pygrind.runfolder.read_lock), 'no-summary', the summary's own status
    ('interrupted', 'failed', ...) or 'energy-incomplete' (energy.h5 missing or without its
    `complete` flag).

    require_energy: whether energy.h5 must be complete; None takes it from the run's condition
    (energy.mode != 'off')."""
    from ..runfolder import read_lock
    d = Path(run_dir)
    lock = read_lock(d) if d.is_dir() else None
    if lock is not None:
        return lock["state"]
    try:
        s = json.loads((d / "summary.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError, OSError):
        return "no-summary"
    if not isinstance(s, dict):
        return "no-summary"
    st = s.get("status", "unknown")
    if st != "complete":
        return st
    if require_energy is None:
        require_energy = s.get("condition", {}).get("energy", {}).get("mode", "off") != "off"
    if require_energy:
        from ..energy.store import EnergyDataError, read_energy_header
        try:
            if not bool(read_energy_header(d).get("complete", False)):
                return "energy-incomplete"
        except (EnergyDataError, OSError):
            return "energy-incomplete"
    return "complete"


def read_snapshots(path: str | Path) -> Iterator[tuple[int, pd.DataFrame]]:
    """Frames of a `dump custom` file as (timestep, DataFrame with the ITEM: ATOMS columns).

    A truncated last frame is skipped (see pygrind.engine.dumpfiles.read_custom)."""
    from .dumpfiles import read_custom
    for fr in read_custom(path):
        df = pd.DataFrame(fr.columns)
        for c in ("id", "type"):
            if c in df:
                df[c] = df[c].astype("int64")
        yield fr.step, df


def read_torque(path: str | Path) -> pd.Series:
    """post/torque.txt (`fix ave/time ... file`) as a Series: last step of each interval -> total torque
    (N m, the sum of the mesh columns), the mean over every step of the interval. Lines whose width
    differs from the header's (a killed run's last line) or that do not parse are dropped."""
    lines = Path(path).read_text().splitlines()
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


def _energy_balance(run_dir: Path, d, t_stab: float) -> dict | None:
    """The run's energy balance over the recording window (pygrind.energy.analysis.run_energy_balance);
    None without the books, an error entry if they cannot be read (never fatal to the summary)."""
    from ..energy.analysis import run_energy_balance
    from ..energy.store import EnergyDataError
    try:
        return run_energy_balance(run_dir, d.omega, d.dt, t_stab)
    except (EnergyDataError, ValueError) as e:
        return {"error": str(e)}


def thermo_series(run_dir: Path, deck_files: dict, dt: float, omega: float) -> pd.DataFrame:
    from .logparse import parse_thermo_file
    frames = []
    for stage, key in (("settle", "log_settle"), ("rotate", "log_rotate")):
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
            tq = run_dir / deck_files.get("torque", "post/torque.txt")
            if tq.exists():  # interval means (fix ave/time) replace the single-step thermo values
                avg = read_torque(tq)
                torque = pd.Series(th[cols[0]].to_numpy()).map(avg).to_numpy(float)
            df["torque_Nm"] = torque
            df["power_W"] = torque * omega
        else:
            df["torque_Nm"] = df["power_W"] = np.nan
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=list(SERIES_COLUMNS))


def write_vtk(run_dir: Path, snapshot_file: Path, out_sub: str = "post/vtk") -> list[str]:
    """Each snapshot frame as a VTU point cloud (radius, type, velocity) for ParaView, via meshio."""
    import meshio
    out = run_dir / out_sub
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for step, df in read_snapshots(snapshot_file):
        pts = df[["x", "y", "z"]].to_numpy(float)
        cells = [("vertex", np.arange(len(pts)).reshape(-1, 1))]
        pdata = {"radius": df["radius"].to_numpy(float), "type": df["type"].to_numpy(np.int32),
                 "velocity": df[["vx", "vy", "vz"]].to_numpy(float)}
        name = f"particles_{step:010d}.vtu"
        _replace_with(out / name, lambda tmp: meshio.write(tmp, meshio.Mesh(pts, cells, point_data=pdata),
                                                           file_format="vtu"))
        written.append(str(Path(out_sub) / name))
    return written


def _replace_with(path: Path, write) -> None:
    """write(tmp) into a fresh hidden file beside path, then rename it onto path: a link at path is
    replaced, never written through (as pygrind.fileio's atomic writer)."""
    import os
    import secrets
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.part")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _last_frame(path: Path):
    last = None
    for frame in read_snapshots(path):
        last = frame
    return last


def particles_inside(df: pd.DataFrame, radius_m: float, length_m: float, tol_m: float = 1e-3) -> dict:
    r = np.hypot(df["x"].to_numpy(float), df["z"].to_numpy(float)) + df["radius"].to_numpy(float)
    y = df["y"].to_numpy(float)
    outside = (r > radius_m + tol_m) | (y < -tol_m) | (y > length_m + tol_m)
    return {"n_particles": int(len(df)), "n_outside": int(outside.sum()),
            "max_radial_extent_m": float(r.max()) if len(r) else 0.0}


def make_figures(run_dir: Path, series: pd.DataFrame, snapshot: pd.DataFrame | None, cfg: MillConfig,
                 t_stab: float, geometry=None) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..figures import save as save_png
    from ..geometry import DrumGeometry

    figs = []
    fdir = run_dir / "figures"
    fdir.mkdir(exist_ok=True)
    if not series.empty:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(series["t_s"], series["mean_ball_speed_m_s"], label="balls")
        ax.plot(series["t_s"], series["mean_rock_speed_m_s"], label="rocks")
        ax.axvline(t_stab, color="k", ls="--", lw=0.8, label="energies counted from here")
        ax.set_xlabel("simulation time (s)")
        ax.set_ylabel("mean speed (m/s)")
        ax.set_title("Mean ball and rock speed (cf. thesis Fig. 3.3)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_png(fig, fdir / "mean_speed.png")
        plt.close(fig)
        figs.append("figures/mean_speed.png")
        rot = series[series["stage"] == "rotate"]
        if len(rot):
            fig, ax = plt.subplots(figsize=(6, 3.5))
            ax.plot(rot["t_s"], rot["power_W"], lw=0.6)
            ax.axvline(t_stab, color="k", ls="--", lw=0.8)
            ax.set_xlabel("simulation time (s)")
            ax.set_ylabel("power draw (W)")
            ax.set_title("Mill power draw from the torque on the drum")
            fig.tight_layout()
            save_png(fig, fdir / "power.png")
            plt.close(fig)
            figs.append("figures/power.png")
    if snapshot is not None and len(snapshot):
        g = geometry or DrumGeometry.from_config(cfg)
        fig, ax = plt.subplots(figsize=(5, 5))
        order = np.argsort(snapshot["y"].to_numpy())
        s = snapshot.iloc[order]
        from matplotlib.collections import EllipseCollection
        rr = s["radius"].to_numpy(float)
        ec = EllipseCollection(2 * rr, 2 * rr, np.zeros_like(rr), offsets=s[["x", "z"]].to_numpy(float),
                               units="xy", offset_transform=ax.transData, array=rr * 1e3, cmap="jet")
        ax.add_collection(ec)
        fig.colorbar(ec, ax=ax, label="radius (mm)", shrink=0.8)
        th = np.linspace(0, 2 * math.pi, 361)
        ax.plot(g.radius_m * np.cos(th), g.radius_m * np.sin(th), "k-", lw=1)
        t = float(snapshot.attrs.get("t_s", float("nan")))
        rot_angle = float(snapshot.attrs.get("drum_angle_rad", 0.0))
        for p in g.lifter_polygons(rot_angle):
            ax.fill(p[:, 0], p[:, 1], color="0.4")
        ax.set_aspect("equal")
        ax.set_xlim(-1.05 * g.radius_m, 1.05 * g.radius_m)
        ax.set_ylim(-1.05 * g.radius_m, 1.05 * g.radius_m)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.set_title(f"Charge at t = {t:.2f} s by radius (cf. Figs. 3.2, 3.6)", fontsize=9)
        fig.tight_layout()
        save_png(fig, fdir / "charge_snapshot.png")
        plt.close(fig)
        figs.append("figures/charge_snapshot.png")
    return figs


def _tolerant(problems: dict, what: str, fn, default):
    """fn(), or default if it raises: a damaged or missing log, dump or snapshot of a failed run must
    never cost summary.json; the fault is recorded in problems[what]."""
    try:
        return fn()
    except Exception as e:  # noqa: BLE001
        problems[what] = f"{type(e).__name__}: {e}"
        return default


def _read_stage_outputs(run_dir: Path, deck, d, t_settle: float, problems: dict):
    """(series, last snapshot or None, VTU paths, LIGGGHTS version, per-type counts) of a run
    folder, each part tolerant of missing or damaged files (:func:`_tolerant`)."""
    from .logparse import liggghts_version
    series = _tolerant(problems, "series", lambda: thermo_series(run_dir, deck.files, d.dt, d.omega),
                       pd.DataFrame(columns=list(SERIES_COLUMNS)))
    if not series.empty:
        _tolerant(problems, "series_csv", lambda: atomic_write_text(run_dir / "series.csv",
                                                                      series.to_csv(index=False)), None)
    snap, vtk = None, []
    snap_path = run_dir / deck.files["snapshots"]
    if snap_path.exists():
        fr = _tolerant(problems, "snapshots", lambda: _last_frame(snap_path), None)
        if fr is not None:
            step, snap = fr
            snap.attrs["t_s"] = step * d.dt
            snap.attrs["drum_angle_rad"] = (step * d.dt - t_settle) * d.omega
        vtk = _tolerant(problems, "vtk", lambda: write_vtk(run_dir, snap_path), [])
    version = None
    for key in ("log_settle", "log_rotate"):
        p = run_dir / deck.files[key]
        if p.exists():
            version = version or liggghts_version(p.read_text(errors="replace")[:2000])
    counts = {}
    init = run_dir / deck.files["initial"]
    if init.exists():
        fr = _tolerant(problems, "initial", lambda: _last_frame(init), None)
        if fr is not None and "type" in fr[1]:
            vc = fr[1]["type"].value_counts().sort_index()
            counts = {int(k): int(v) for k, v in vc.items()}
    return series, snap, vtk, version, counts


def collect(run_dir: Path, cfg: MillConfig, deck, walls: dict, status: str, extractor_rc=None,
            profile: LiggghtsProfile | None = None, error: str | None = None, derived=None):
    """Write series.csv, VTK snapshots, figures and summary.json; return a RunResult.
    profile: the LIGGGHTS profile the run used (summary "engine" entry; default LiggghtsProfile()).
    error: why the run failed (the EngineError's message, with LIGGGHTS' ERROR line), kept in
    summary.json "error".  Missing or damaged logs and dumps are tolerated (summary "collect_problems").
    derived: the run's derive(cfg, population) (default derive(cfg))."""
    from .runner import RunResult

    run_dir = Path(run_dir)
    profile = profile or LiggghtsProfile()
    d = derived or derive(cfg)
    t_settle = deck.steps["settle"] * d.dt
    t_stab = t_settle + cfg.sim.stabilization_time_s
    problems: dict[str, str] = {}
    series, snap, vtk, version, counts = _read_stage_outputs(run_dir, deck, d, t_settle, problems)
    rot = series[(series["stage"] == "rotate") & (series["t_s"] >= t_stab)] if not series.empty else series
    energy_info = None
    eh5 = run_dir / "energy.h5"
    if eh5.exists():
        from ..energy.store import EnergyDataError, read_energy_header
        try:
            h = read_energy_header(eh5)
            energy_info = {"events": h["n_events"], "complete": bool(h.get("complete", False)),
                           "mode": str(h.get("mode", ""))}
        except EnergyDataError as e:      # a damaged file is reported, never fatal to the summary
            energy_info = {"events": 0, "complete": False, "mode": "", "error": str(e)}
    energy_balance = _energy_balance(run_dir, d, t_stab) if energy_info and "error" not in energy_info else None
    g_inside = None
    if snap is not None:
        g_inside = _tolerant(problems, "snapshot_inside",
                             lambda: particles_inside(snap, d.geometry.radius_m, d.geometry.length_m), None)
    summary = {
        "status": status, "error": error,
        "condition": cfg.to_dict(),
        "engine": {"name": "LIGGGHTS", "version": version, "profile": profile.to_dict(),
                   "launcher": profile.launcher.replace("{n}", str(profile.n_ranks)),
                   "n_ranks": profile.n_ranks, "ranks_per_stage": stage_ranks(cfg, profile)},
        "counts": {"n_balls_expected": d.n_balls, "n_rocks_expected": d.n_rocks,
                   "rock_counts_expected": [int(c) for c in d.rock_counts],
                   "per_type_inserted": counts},
        "critical_speed_rpm": d.critical_rpm, "speed_rpm": d.rpm, "omega_rad_s": d.omega,
        "dt_s": d.dt, "steps": deck.steps,
        "durations_s": {"settle": t_settle, "stabilization": cfg.sim.stabilization_time_s,
                        "record": cfg.sim.record_time_s, "energies_counted_from": t_stab},
        "wall_time_s": walls,
        "mean_power_W_after_stabilization": float(rot["power_W"].mean()) if len(rot) else None,
        "mean_torque_Nm_after_stabilization": float(rot["torque_Nm"].mean()) if len(rot) else None,
        "mean_ball_speed_m_s_after_stabilization": float(rot["mean_ball_speed_m_s"].mean()) if len(rot) else None,
        "mean_rock_speed_m_s_after_stabilization": float(rot["mean_rock_speed_m_s"].mean()) if len(rot) else None,
        "final_snapshot_inside_drum": g_inside,
        "energy": energy_info, "energy_balance": energy_balance, "extractor_exit_code": extractor_rc,
        "files": {"series": "series.csv", "vtk": vtk[-3:], "vtk_count": len(vtk), **deck.files},
        "series_columns": SERIES_COLUMNS,
        "host": platform.node(), "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "code": code_version(),
    }
    try:
        summary["figures"] = make_figures(run_dir, series, snap, cfg, t_stab, d.geometry)
    except Exception as e:  # a figure must never cost the run's results
        summary["figures_error"] = repr(e)
    if problems:
        summary["collect_problems"] = problems
    atomic_write_json(run_dir / "summary.json", summary, default=float)
    return RunResult(run_dir=run_dir, summary=summary, wall_time_s=walls)
