"""Figures of the liberation results (matplotlib, no pyplot: see pygrind.figures).

Each figure has a ``draw_*(ax, ...)`` function drawing into given Axes and a ``fig_*(..., path)``
function writing it as a PNG.  Sizes in mm, times in min (the thesis's Chapter-4 units).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps

from ..figures import new_axes, save
from ..kinetics.model import cumulative_passing, representative_sizes_mm
from ..kinetics.plots import draw_size_distributions
from .grades import GRADE_REP, king_bounds
from .model import grade_distribution_by_size


def draw_grade_by_size(ax, sieves_mm, gd, size_idx, time_min=None, measured=None):
    """Grade distribution (12 classes) in selected size classes (like Figs. 4.8 / 4.13).
    gd[j, k] normalised per size class; measured: dict size_index -> 12 fractions."""
    labels = ["0"] + [f"{a:.1f}-{a + .1:.1f}" for a in np.arange(0, 1, 0.1)] + ["1"]
    nb = len(size_idx)
    width = 0.8 / max(nb, 1)
    x = np.arange(len(GRADE_REP))
    for n, j in enumerate(size_idx):
        lo = sieves_mm[j + 1] if j + 1 < len(sieves_mm) else 0.0
        ax.bar(x + (n - (nb - 1) / 2) * width, gd[j], width,
               label=f"-{sieves_mm[j]:.3g} +{lo:.3g} mm")
        if measured and j in measured:
            ax.plot(x + (n - (nb - 1) / 2) * width, measured[j], "k_", ms=10, mew=2)
    ax.set_xticks(x, labels, rotation=45, fontsize=7)
    ax.set_xlabel("grade class (-)")
    ax.set_ylabel("mass fraction in size class (-)")
    ax.set_title("grade distribution by size" + (f" at {time_min:g} min" if time_min is not None else "")
                 + " (cf. Figs. 4.8, 4.13)")
    ax.legend(fontsize=7)


def fig_grade_by_size(sieves_mm, gd, size_idx, path, time_min=None, measured=None) -> Path:
    fig, ax = new_axes((7, 4.5))
    draw_grade_by_size(ax, sieves_mm, gd, size_idx, time_min, measured)
    return save(fig, path)


def draw_andrews_mika(ax, g_parent, d_parent_mm, D_lib_mm, delta0, d_min_mm=None):
    """Attainable region of a parent (Fig. 2.4): King's bounds (2.13)-(2.15) per D_lib (solid) and
    the mineral-conservation-only bounds with the 0.2 exponent (dashed), vs progeny size."""
    d_min = d_min_mm or d_parent_mm / 200.0
    dp = np.geomspace(d_parent_mm, d_min, 200)
    r = d_parent_mm / dp
    ax.plot(dp, np.minimum(g_parent * r ** 0.2, 1), "k--", lw=1, label="conservation limit (exponent 0.2)")
    ax.plot(dp, np.maximum(1 - (1 - g_parent) * r ** 0.2, 0), "k--", lw=1)
    for D, c in zip(np.atleast_1d(D_lib_mm), colormaps["plasma"](np.linspace(0, 0.8, np.size(D_lib_mm)))):
        gl, gu = king_bounds(g_parent, d_parent_mm, dp, D, delta0)
        ax.plot(dp, np.clip(gu, 0, 1), "-", color=c, label=f"D_lib = {D * 1000:.0f} um")
        ax.plot(dp, np.clip(gl, 0, 1), "-", color=c)
        ax.fill_between(dp, np.clip(gl, 0, 1), np.clip(gu, 0, 1), color=c, alpha=0.08)
    ax.plot([d_parent_mm], [g_parent], "ko")
    ax.set_xscale("log")
    ax.invert_xaxis()
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("progeny particle size (mm)")
    ax.set_ylabel("grade (-)")
    ax.set_title(f"Andrews-Mika diagram: parent g' = {g_parent:g}, {d_parent_mm:.3g} mm (cf. Fig. 2.4)")
    ax.legend(fontsize=7)


def fig_andrews_mika(g_parent, d_parent_mm, D_lib_mm, delta0, path, d_min_mm=None) -> Path:
    fig, ax = new_axes((6, 4.5))
    draw_andrews_mika(ax, g_parent, d_parent_mm, D_lib_mm, delta0, d_min_mm)
    return save(fig, path)


def draw_liberation(axes, times_min, L, sieves_mm, w_size_target, target, thesis=None):
    """(a) degree of liberation over time with the target, (b) size distribution at the target
    time with its P80 (like Figs. 4.14/4.15), into two Axes.  ``target`` is a TargetResult or None."""
    a, b = axes
    a.plot(times_min, L, "-", color="C0", label="model")
    if target is not None:
        a.axhline(target.target_liberation, color="grey", lw=0.8)
        a.axvline(target.time_min, color="C3", lw=0.8, label=f"{target.time_min:.1f} min")
    if thesis:
        a.axvline(thesis[0], color="k", ls=":", lw=0.8, label=f"thesis ~{thesis[0]:g} min")
    a.set_xlabel("grinding time (min)")
    a.set_ylabel("degree of liberation (-)")
    a.set_ylim(0, 1)
    a.grid(alpha=0.3)
    a.legend(fontsize=8)
    a.set_title("(a) liberation over time (cf. Fig. 4.15a)")
    if w_size_target is not None:
        P = cumulative_passing(w_size_target)
        b.plot(sieves_mm, P, "o-", ms=3)
        if target is not None:
            b.axhline(0.8, color="grey", lw=0.8)
            b.axvline(target.p80_mm, color="C3", lw=0.8, label=f"P80 = {target.p80_mm:.4f} mm")
        if thesis:
            b.axvline(thesis[1], color="k", ls=":", lw=0.8, label=f"thesis ~{thesis[1]:g} mm")
        b.set_xscale("log")
        b.set_xlabel("particle size (mm)")
        b.set_ylabel("cumulative mass fraction passing (-)")
        b.grid(True, which="both", alpha=0.3)
        b.legend(fontsize=8)
        b.set_title("(b) size distribution at the target time (cf. Fig. 4.15b)")


def fig_liberation(times_min, L, sieves_mm, w_size_target, target, path, thesis=None) -> Path:
    fig, axes = new_axes((10, 4.2), ncols=2)
    draw_liberation(axes, times_min, L, sieves_mm, w_size_target, target, thesis)
    return save(fig, path)



def liberation_panels(res) -> list:
    """The figures of a :class:`~pygrind.liberation.batch.LiberationResult` as pygrind.figures
    panels: size distributions, grade by size and the liberation curve at the target time, the
    Andrews-Mika diagram of the feed."""
    spec, x, t = res.spec, res.spec.sieves_mm, res.spec.times_min
    n, step = x.size, max(1, t.size // 8)
    wt = res.model.solve(res.w0, [res.target.time_min])[0]
    idx = [j for j in range(0, n - 1, max(1, (n - 1) // 4))][:4]
    mid = representative_sizes_mm(x, spec.texture.class_size)
    return [("size_distributions.png", (6, 4.5), 1,
             lambda ax: draw_size_distributions(ax, x, t[::step], res.w.sum(-1)[::step])),
            ("grade_by_size.png", (7, 4.5), 1,
             lambda ax: draw_grade_by_size(ax, x, grade_distribution_by_size(wt), idx, res.target.time_min)),
            ("andrews_mika.png", (6, 4.5), 1,
             lambda ax: draw_andrews_mika(ax, spec.feed_grade, float(mid[0]), spec.texture.D_lib_mm,
                                          spec.texture.delta0, float(mid[-1]))),
            ("liberation.png", (10, 4.2), 2,
             lambda axes: draw_liberation(axes, t, res.L, x, wt.sum(-1), res.target))]
