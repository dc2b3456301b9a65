"""Figures of a grind folder: first-order plot of the top size (Figs. 3.8/3.9), size distribution in
the mill after each cycle, and charge snapshots coloured by particle radius (Fig. 3.6 style)."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .state import GrindState


def make_figures(grind_dir: Path, state: "GrindState", fo: dict) -> list[str]:
    """Figures of a grind folder from its GrindState and first-order analysis; returns their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(grind_dir) / "figures"
    out_dir.mkdir(exist_ok=True)
    files = []

    def save(fig, name, dpi=120, tight=True):
        if tight:
            fig.tight_layout()
        p = out_dir / name
        fig.savefig(p, dpi=dpi)
        plt.close(fig)
        files.append(str(p.relative_to(grind_dir)))

    t = np.asarray(state.curve.t_s, float) / 60.0
    w = np.asarray(state.curve.top_kg, float) / state.top0_kg
    fig, ax = plt.subplots(figsize=(5.5, 4))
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
    save(fig, "first_order.png")

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for rec in state.psd:
        s = np.asarray(rec["sieves_mm"])
        lab = "feed" if rec["cycle"] == 0 else f"after cycle {rec['cycle']} (t = {rec['t_s']:.2f} s)"
        ax.semilogx(s, rec["passing_fraction"], "o-", ms=3, label=lab)
    ax.set_xlabel("sieve size (mm)")
    ax.set_ylabel("cumulative mass fraction passing (of the charge)")
    ax.set_title("Size distribution in the mill (below x_min: fines, if removed)")
    ax.legend(fontsize=6)
    save(fig, "size_distribution.png")

    # the regeneration ledger: particles in the DEM and powder filling U per cycle (Fig. 3.5)
    cyc = state.cycles
    if cyc:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        x = [0] + [c["cycle"] for c in cyc]
        ax.plot(x, [cyc[0]["n_rocks_before"]] + [c["n_rocks_after"] for c in cyc], "o-", label="rocks in the DEM")
        ax.set_xlabel("cycle (regenerations)")
        ax.set_ylabel("rock particles in the DEM")
        ax2 = ax.twinx()
        if "U_after" in cyc[0]:
            ax2.plot(x, [cyc[0]["U_before"]] + [c["U_after"] for c in cyc], "s--", color="C1", label="U (DEM)")
        ax2.set_ylabel("formal powder filling U of the DEM charge (-)")
        ax2.set_ylim(bottom=0)
        top = [1.0] + [c["w_top"] for c in cyc]
        for xi, n, w in zip(x, [cyc[0]["n_rocks_before"]] + [c["n_rocks_after"] for c in cyc], top):
            ax.annotate(f"{w:.2f}", (xi, n), textcoords="offset points", xytext=(0, 5), fontsize=6, ha="center")
        ax.set_title("Regeneration: particle count and U (labels: top-size fraction left)", fontsize=9)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
        save(fig, "regeneration.png")

    snaps = _last_frames(Path(grind_dir), state)
    if snaps:
        n = len(snaps)
        cols = min(4, n)
        rows = (n + cols - 1) // cols
        fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3 * rows), squeeze=False)
        rmax = max(float(df["radius"].max()) for _, _, df in snaps)
        from ..config import from_dict
        import tomllib
        R = from_dict(tomllib.loads(state.config_toml)).mill.diameter_mm * 1e-3 / 2
        for ax, (c, wtop, df) in zip(axes.flat, snaps):
            ax.add_patch(plt.Circle((0.0, 0.0), R, fill=False, lw=0.8, color="0.4"))
            ax.set_xlim(-1.05 * R, 1.05 * R)
            ax.set_ylim(-1.05 * R, 1.05 * R)
            o = np.argsort(df["y"].to_numpy())
            sc = ax.scatter(df["x"].to_numpy()[o], df["z"].to_numpy()[o], c=df["radius"].to_numpy()[o] * 1e3,
                            s=(df["radius"].to_numpy()[o] / rmax) ** 2 * 40, cmap="jet", vmin=0, vmax=rmax * 1e3)
            ax.set_aspect("equal")
            ax.set_title(f"cycle {c}: top {wtop:.0%}, {len(df)} part.", fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
        for ax in list(axes.flat)[n:]:
            ax.axis("off")
        fig.colorbar(sc, ax=axes, shrink=0.6, label="radius (mm)")
        save(fig, "snapshots.png", dpi=110, tight=False)
    return files


def _last_frames(grind_dir: Path, state: "GrindState"):
    from ..engine.readers import read_snapshots
    out = []
    w_start = 1.0
    for rec in state.cycles:
        seg = rec["segments"][-1]["dir"]
        f = grind_dir / f"cycle_{rec['cycle']:03d}" / seg / "post" / "particles.dump"
        if f.exists():
            last = None
            for _, df in read_snapshots(f):
                last = df
            if last is not None:
                out.append((rec["cycle"], w_start, last))
        w_start = rec["w_top"]
    return out


def compare_first_order(states: dict, out_png: Path) -> str:
    """Fig. 3.9 style: the top-size first-order curves of several grinds (label -> state) on one plot,
    each with its fitted slope."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .cycle import first_order_analysis
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for label, st in states.items():
        t = np.asarray(st.curve.t_s, float) / 60.0
        w = np.asarray(st.curve.top_kg, float) / st.top0_kg
        fo = first_order_analysis(st)
        s = st.settings
        ax.step(t, w, where="post", lw=1.0,
                label=f"{label}: cycle {s['cycle_fraction']:.0%}, M = {s['material']['M']:g}, "
                      f"S = {fo.get('S_grind_per_min', float('nan')):.3g} /min")
    ax.set_yscale("log")
    ax.set_xlabel("grinding time (min)")
    ax.set_ylabel("w1(t) / w1(0)")
    ax.set_title("First-order plot for several regeneration settings")
    ax.legend(fontsize=7)
    fig.tight_layout()
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return str(out_png)
