"""Reading a LIGGGHTS run's results, then recording them: `collect` reads what both stages wrote
(pure reads, tolerant of what a failed run left; pygrind.engine.readers), `record` writes the run's
record: series.csv, the VTK snapshots for ParaView and summary.json (a RunSummary). The energy books
and the figures are made from the recorded folder by the caller (:func:`pygrind.api.run`).
"""
from __future__ import annotations

import os
import platform
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import meshio
import numpy as np
import pandas as pd

from ..fileio import atomic_write_text
from ..provenance import code_version
from ..runfolder import RunSummary
from .deck import stage_ranks
from .logparse import liggghts_version
from .readers import SERIES_COLUMNS, last_snapshot, particles_inside, read_snapshots, thermo_series, type_counts

if TYPE_CHECKING:
    from .runner import PreparedRun


@dataclass
class Collected:
    """What a run's stages left in its folder, read once: the thermo series of both stages, the last
    snapshot (attrs t_s, drum_angle_rad), LIGGGHTS' version, the particles per atom type of the
    settled bed, and what could not be read (part -> error)."""
    series: pd.DataFrame
    snapshot: pd.DataFrame | None = None
    version: str | None = None
    counts: dict = field(default_factory=dict)
    problems: dict = field(default_factory=dict)


def _tolerant(problems: dict, what: str, fn, default):
    """fn(), or default if it raises: a damaged or missing log, dump or snapshot of a failed run must
    never cost summary.json; the fault is recorded in problems[what]."""
    try:
        return fn()
    except Exception as e:  # noqa: BLE001
        problems[what] = f"{type(e).__name__}: {e}"
        return default


def collect(run: "PreparedRun") -> Collected:
    """Read a run folder's stage outputs (series, last snapshot, version, per-type counts); nothing
    is written. Each part is tolerant of missing or damaged files."""
    run_dir, deck, d = run.run_dir, run.deck, run.derived
    problems: dict[str, str] = {}
    series = _tolerant(problems, "series", lambda: thermo_series(run_dir, deck.files, d.dt, d.omega),
                       pd.DataFrame(columns=list(SERIES_COLUMNS)))
    snap = None
    snap_path = run_dir / deck.files["snapshots"]
    if snap_path.exists():
        fr = _tolerant(problems, "snapshots", lambda: last_snapshot(snap_path), None)
        if fr is not None:
            step, snap = fr
            t_settle = deck.steps["settle"] * d.dt
            snap.attrs["t_s"] = step * d.dt
            snap.attrs["drum_angle_rad"] = (step * d.dt - t_settle) * d.omega
    version = None
    for key in ("log_settle", "log_stabilize", "log_rotate"):
        if key not in deck.files:
            continue
        p = run_dir / deck.files[key]
        if p.exists():
            version = version or liggghts_version(p.read_text(errors="replace")[:2000])
    init = run_dir / deck.files["initial"]
    counts = _tolerant(problems, "initial", lambda: type_counts(init), {}) if init.exists() else {}
    return Collected(series, snap, version, counts, problems)


def write_vtk(run_dir: Path, snapshot_file: Path, out_sub: str = "post/vtk") -> list[str]:
    """Each snapshot frame as a VTU point cloud (radius, type, velocity) for ParaView, via meshio."""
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
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.part")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def summarize(run: "PreparedRun", got: Collected, walls: dict, status: str, extractor_rc=None,
               error: str | None = None, vtk: list | None = None) -> RunSummary:
    """The run's RunSummary from what was collected: the condition, counts, speeds, durations, wall
    times, the means over the recording window, the engine and its profile, the files, the code.
    error: why the run failed (the EngineError's message, with LIGGGHTS' ERROR line)."""
    cfg, d, deck, profile = run.cfg, run.derived, run.deck, run.profile
    t_settle = deck.steps["settle"] * d.dt
    t_stab = t_settle + cfg.sim.stabilization_time_s
    series = got.series
    rot = series[(series["stage"] == "rotate") & (series["t_s"] >= t_stab)] if not series.empty else series
    inside = None
    if got.snapshot is not None:
        inside = _tolerant(got.problems, "snapshot_inside",
                           lambda: particles_inside(got.snapshot, d.geometry.radius_m, d.geometry.length_m), None)

    def mean(col):
        return float(rot[col].mean()) if len(rot) else None
    vtk = vtk or []
    extra = {"final_snapshot_inside_drum": inside, "extractor_exit_code": extractor_rc,
             "series_columns": SERIES_COLUMNS}
    if got.problems:
        extra["collect_problems"] = got.problems
    return RunSummary(
        engine={"name": "LIGGGHTS", "version": got.version, "profile": profile.to_dict(),
                "launcher": profile.launcher.replace("{n}", str(profile.n_ranks)),
                "n_ranks": profile.n_ranks, "ranks_per_stage": stage_ranks(cfg, profile)},
        status=status, error=error, condition=cfg.to_dict(),
        counts={"n_balls_expected": d.n_balls, "n_rocks_expected": d.n_rocks,
                "rock_counts_expected": [int(c) for c in d.rock_counts], "per_type_inserted": got.counts},
        critical_speed_rpm=d.critical_rpm, speed_rpm=d.rpm, omega_rad_s=d.omega, dt_s=d.dt, steps=deck.steps,
        durations_s={"settle": t_settle, "stabilization": cfg.sim.stabilization_time_s,
                     "record": cfg.sim.record_time_s, "energies_counted_from": t_stab},
        wall_time_s=walls,
        mean_power_W_after_stabilization=mean("power_W"), mean_torque_Nm_after_stabilization=mean("torque_Nm"),
        mean_ball_speed_m_s_after_stabilization=mean("mean_ball_speed_m_s"),
        mean_rock_speed_m_s_after_stabilization=mean("mean_rock_speed_m_s"),
        files={"series": "series.csv", "vtk": vtk[-3:], "vtk_count": len(vtk), **deck.files},
        host=platform.node(), finished_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"), code=code_version(),
        extra=extra)


def record(run: "PreparedRun", got: Collected, walls: dict, status: str, extractor_rc=None,
           error: str | None = None) -> RunSummary:
    """Write the run's record from what was collected: series.csv, the VTK snapshots, summary.json
    (each write tolerant: a failure is noted in the summary, never fatal to it). Returns the summary."""
    run_dir = run.run_dir
    if not got.series.empty:
        _tolerant(got.problems, "series_csv",
                  lambda: atomic_write_text(run_dir / "series.csv", got.series.to_csv(index=False)), None)
    snap_path = run_dir / run.deck.files["snapshots"]
    vtk = _tolerant(got.problems, "vtk", lambda: write_vtk(run_dir, snap_path), []) if snap_path.exists() else []
    summary = summarize(run, got, walls, status, extractor_rc, error, vtk)
    summary.write(run_dir)
    return summary
