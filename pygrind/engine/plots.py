"""The figures of a run folder (LIGGGHTS or the numpy DEM): mean ball and rock speed over time (cf.
thesis Fig. 3.3), the mill's power draw, and the charge in a snapshot coloured by particle size
(cf. Figs. 3.2, 3.6). Panels for :func:`pygrind.figures.render` (no pyplot), drawn from what the
readers give (pygrind.engine.readers).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from matplotlib.collections import EllipseCollection

from ..geometry import DrumGeometry


def speed_panel(series: pd.DataFrame, t_stab_s: float):
    """mean_speed.png: mean ball and rock speed against time, the start of the recording marked."""
    def draw(ax):
        ax.plot(series["t_s"], series["mean_ball_speed_m_s"], label="balls")
        ax.plot(series["t_s"], series["mean_rock_speed_m_s"], label="rocks")
        ax.axvline(t_stab_s, color="k", ls="--", lw=0.8, label="energies counted from here")
        ax.set_xlabel("simulation time (s)")
        ax.set_ylabel("mean speed (m/s)")
        ax.set_title("Mean ball and rock speed (cf. thesis Fig. 3.3)")
        ax.legend(fontsize=8)
    return ("mean_speed.png", (6, 3.5), 1, draw)


def power_panel(series: pd.DataFrame, t_stab_s: float):
    """power.png: the power draw (torque x omega) of the rotation."""
    rot = series[series["stage"] == "rotate"]

    def draw(ax):
        ax.plot(rot["t_s"], rot["power_W"], lw=0.6)
        ax.axvline(t_stab_s, color="k", ls="--", lw=0.8)
        ax.set_xlabel("simulation time (s)")
        ax.set_ylabel("power draw (W)")
        ax.set_title("Mill power draw from the torque on the drum")
    return ("power.png", (6, 3.5), 1, draw)


def charge_panel(snapshot: pd.DataFrame, geometry: DrumGeometry, t_s: float, drum_angle_rad: float):
    """charge_snapshot.png: the particles of a snapshot in the x-z plane, coloured by radius, with
    the shell and the lifters at the drum's angle then."""
    def draw(ax):
        s = snapshot.iloc[np.argsort(snapshot["y"].to_numpy())]
        rr = s["radius"].to_numpy(float)
        ec = EllipseCollection(2 * rr, 2 * rr, np.zeros_like(rr), offsets=s[["x", "z"]].to_numpy(float),
                               units="xy", offset_transform=ax.transData, array=rr * 1e3, cmap="jet")
        ax.add_collection(ec)
        ax.figure.colorbar(ec, ax=ax, label="radius (mm)", shrink=0.8)
        th = np.linspace(0, 2 * math.pi, 361)
        R = geometry.radius_m
        ax.plot(R * np.cos(th), R * np.sin(th), "k-", lw=1)
        for p in geometry.lifter_polygons(drum_angle_rad):
            ax.fill(p[:, 0], p[:, 1], color="0.4")
        ax.set_aspect("equal")
        ax.set_xlim(-1.05 * R, 1.05 * R)
        ax.set_ylim(-1.05 * R, 1.05 * R)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.set_title(f"Charge at t = {t_s:.2f} s by radius (cf. Figs. 3.2, 3.6)", fontsize=9)
    return ("charge_snapshot.png", (5, 5), 1, draw)


def run_panels(series: pd.DataFrame, snapshot: pd.DataFrame | None, geometry: DrumGeometry, t_stab_s: float,
               t_snapshot_s: float = float("nan"), drum_angle_rad: float = 0.0) -> list:
    """The panels of a run: speeds and power (when there is a series), the charge (when there is a
    snapshot)."""
    panels = []
    if not series.empty:
        panels.append(speed_panel(series, t_stab_s))
        if (series["stage"] == "rotate").any():
            panels.append(power_panel(series, t_stab_s))
    if snapshot is not None and len(snapshot):
        panels.append(charge_panel(snapshot, geometry, t_snapshot_s, drum_angle_rad))
    return panels
