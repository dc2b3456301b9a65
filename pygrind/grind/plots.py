"""Figures of a grind folder, as panels for :func:`pygrind.figures.render` (no pyplot): the
first-order plot of the top size (Figs. 3.8/3.9), the size distribution in the mill after each
cycle, the regeneration ledger (Fig. 3.5), charge snapshots coloured by particle radius (Fig. 3.6
style), and the first-order curves of several grinds on one plot."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.patches import Circle

from ..engine.readers import last_snapshot

if TYPE_CHECKING:
    from .state import GrindState


def first_order_panel(state: "GrindState", fo: dict):
    """first_order.png: the top size's fraction left against grinding time, the cycle ends, the
    fitted first-order line with the 95 % envelope of N_eff particles at one rate, and the rate from
    the basic energy data."""
    def draw(ax):
        t = np.asarray(state.curve.t_s, float) / 60.0
        w = np.asarray(state.curve.top_kg, float) / state.top0_kg
        ax.step(t, w, where="post", lw=1.0, label="top size, per break")
        ce_t = [0.0] + [c["t_end_s"] / 60 for c in state.cycles]
        ce_w = [1.0] + [c["w_top"] for c in state.cycles]
        ax.plot(ce_t, ce_w, "o", ms=4, label="end of cycle (regeneration)")
        tt = np.linspace(0, max(t.max(), 1e-9) * 1.05, 50)
        if "S_grind_per_min" in fo:
            wf = np.exp(-fo["S_grind_per_min"] * tt)
            ax.plot(tt, wf, "k--", lw=0.8, label=f"fit: S = {fo['S_grind_per_min']:.3g} /min")
            st = fo.get("straightness")
            if st:   # the 95 % envelope of the cycle ends for N_eff particles at one rate (first_order_scatter)
                z = st["max_abs_z_95_first_order"] * np.sqrt((1 - wf) / (fo["n_eff_top"] * wf))
                ax.fill_between(tt, wf * np.exp(-z), wf * np.exp(z), color="0.85", lw=0,
                                label=f"95 % envelope, {fo['n_eff_top']:.0f} particles at one rate "
                                      f"(p = {st['p_value']:.2g})")
        if "S_basic_per_min" in fo:
            ax.plot(tt, np.exp(-fo["S_basic_per_min"] * tt), "r:", lw=1.0,
                    label=f"cycle-1 basic energy data ({fo.get('S_basic_kind', 'S')}): "
                          f"S = {fo['S_basic_per_min']:.3g} /min")
        ax.set_yscale("log")
        ax.set_xlabel("grinding time (min)")
        ax.set_ylabel("w1(t) / w1(0)")
        ax.set_title("First-order plot of the top size (Eq. 2.2)")
        ax.legend(fontsize=7)
    return ("first_order.png", (5.5, 4), 1, draw)


def psd_panel(state: "GrindState"):
    """size_distribution.png: the cumulative size distribution of the charge after each cycle."""
    def draw(ax):
        for rec in state.psd:
            s = np.asarray(rec["sieves_mm"])
            lab = "feed" if rec["cycle"] == 0 else f"after cycle {rec['cycle']} (t = {rec['t_s']:.2f} s)"
            ax.semilogx(s, rec["passing_fraction"], "o-", ms=3, label=lab)
        ax.set_xlabel("sieve size (mm)")
        ax.set_ylabel("cumulative mass fraction passing (of the charge)")
        ax.set_title("Size distribution in the mill (below x_min: fines, if removed)")
        ax.legend(fontsize=6)
    return ("size_distribution.png", (5.5, 4), 1, draw)


def regeneration_panel(state: "GrindState"):
    """regeneration.png: the rock count and powder filling U of the DEM charge per cycle (Fig. 3.5),
    labelled with the top size's fraction left."""
    cyc = state.cycles

    def draw(ax):
        x = [0] + [c["cycle"] for c in cyc]
        n = [cyc[0]["n_rocks_before"]] + [c["n_rocks_after"] for c in cyc]
        ax.plot(x, n, "o-", label="rocks in the DEM")
        ax.set_xlabel("cycle (regenerations)")
        ax.set_ylabel("rock particles in the DEM")
        ax2 = ax.twinx()
        if "U_after" in cyc[0]:
            ax2.plot(x, [cyc[0]["U_before"]] + [c["U_after"] for c in cyc], "s--", color="C1", label="U (DEM)")
        ax2.set_ylabel("formal powder filling U of the DEM charge (-)")
        ax2.set_ylim(bottom=0)
        for xi, ni, w in zip(x, n, [1.0] + [c["w_top"] for c in cyc]):
            ax.annotate(f"{w:.2f}", (xi, ni), textcoords="offset points", xytext=(0, 5), fontsize=6, ha="center")
        ax.set_title("Regeneration: particle count and U (labels: top-size fraction left)", fontsize=9)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    return ("regeneration.png", (5.5, 4), 1, draw)


def last_frames(grind_dir: Path, state: "GrindState") -> list:
    """(cycle, top-size fraction at its start, last snapshot) of every cycle's last segment."""
    out = []
    w_start = 1.0
    for rec in state.cycles:
        seg = rec["segments"][-1]["dir"]
        f = Path(grind_dir) / f"cycle_{rec['cycle']:03d}" / seg / "post" / "particles.dump"
        fr = last_snapshot(f) if f.exists() else None
        if fr is not None:
            out.append((rec["cycle"], w_start, fr[1]))
        w_start = rec["w_top"]
    return out


def snapshots_panel(snaps: list, radius_m: float):
    """snapshots.png: the charge at the end of each cycle (last_frames), coloured by particle radius."""
    n = len(snaps)
    cols = min(4, n)
    rows = (n + cols - 1) // cols
    rmax = max(float(df["radius"].max()) for _, _, df in snaps)

    def draw(axes):
        R = radius_m
        sc = None
        for ax, (c, wtop, df) in zip(axes, snaps):
            ax.add_patch(Circle((0.0, 0.0), R, fill=False, lw=0.8, color="0.4"))
            ax.set_xlim(-1.05 * R, 1.05 * R)
            ax.set_ylim(-1.05 * R, 1.05 * R)
            o = np.argsort(df["y"].to_numpy())
            sc = ax.scatter(df["x"].to_numpy()[o], df["z"].to_numpy()[o], c=df["radius"].to_numpy()[o] * 1e3,
                            s=(df["radius"].to_numpy()[o] / rmax) ** 2 * 40, cmap="jet", vmin=0, vmax=rmax * 1e3)
            ax.set_aspect("equal")
            ax.set_title(f"cycle {c}: top {wtop:.0%}, {len(df)} part.", fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
        for ax in list(axes)[n:]:
            ax.axis("off")
        axes[0].figure.colorbar(sc, ax=list(axes), shrink=0.6, label="radius (mm)")
    return ("snapshots.png", (3 * cols, 3 * rows), (rows, cols), lambda axes: draw(np.ravel(axes)))


def compare_panel(curves: dict):
    """first_order_compare.png (Fig. 3.9 style): the top-size first-order curves of several grinds,
    label -> (state, its first-order analysis), each with its fitted slope."""
    def draw(ax):
        for label, (st, fo) in curves.items():
            t = np.asarray(st.curve.t_s, float) / 60.0
            w = np.asarray(st.curve.top_kg, float) / st.top0_kg
            s = st.settings
            ax.step(t, w, where="post", lw=1.0,
                    label=f"{label}: cycle {s['cycle_fraction']:.0%}, M = {s['material']['M']:g}, "
                          f"S = {fo.get('S_grind_per_min', float('nan')):.3g} /min")
        ax.set_yscale("log")
        ax.set_xlabel("grinding time (min)")
        ax.set_ylabel("w1(t) / w1(0)")
        ax.set_title("First-order plot for several regeneration settings")
        ax.legend(fontsize=7)
    return ("first_order_compare.png", (5.5, 4), 1, draw)
