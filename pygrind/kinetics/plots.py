"""Figures of the kinetics results (matplotlib, no pyplot: see pygrind.figures).

Each figure has a ``draw_*(ax, ...)`` function drawing into given Axes and a ``fig_*(..., path)``
function writing it as a PNG; pygrind.liberation.plots has the liberation figures.  Sizes in mm, times in min (the thesis's Chapter-4 units).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps

from ..figures import new_axes, save
from .model import cumulative_passing


def draw_size_distributions(ax, sieves_mm, times_min, w, measured=None, title=""):
    """Cumulative passing vs size at each time (like Fig. 4.4); ``measured`` = (times, w) points."""
    P = cumulative_passing(np.asarray(w))
    colors = colormaps["viridis"](np.linspace(0, 0.9, len(times_min)))
    for t, p, c in zip(times_min, P, colors):
        ax.plot(sieves_mm, np.where(p > 0, p, np.nan), "-", color=c, label=f"{t:g} min")
    if measured is not None:
        for t, wm in zip(*measured):
            ax.plot(sieves_mm, cumulative_passing(wm), "o", mfc="none", color="k", ms=4)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("particle size (mm)")
    ax.set_ylabel("cumulative mass fraction passing (-)")
    ax.set_title(title or "size distributions over time (cf. Fig. 4.4)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)


def fig_size_distributions(sieves_mm, times_min, w, path, measured=None, title="") -> Path:
    fig, ax = new_axes((6, 4.5))
    draw_size_distributions(ax, sieves_mm, times_min, w, measured, title)
    return save(fig, path)


def draw_bii(ax, rel_size, B_est, B_fit):
    """The BII estimate of B_i1 (Eq. 2.7) and its Eq. (2.8) fit against relative size."""
    ax.loglog(rel_size, B_est, "o", label="BII estimate, Eq. (2.7)")
    ax.loglog(rel_size, B_fit, "-", label="Eq. (2.8) fit")
    ax.set_xlabel("relative size x_i / x_2 (-)")
    ax.set_ylabel("B_i1 (-)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()


def fig_bii(rel_size, B_est, B_fit, path) -> Path:
    fig, ax = new_axes((5, 4))
    draw_bii(ax, rel_size, B_est, B_fit)
    return save(fig, path)


# ---------------------------------------------------------------------- figures of result objects
def kinetics_panels(res) -> list:
    """The figures of a :class:`~pygrind.kinetics.batch.KineticsResult` as pygrind.figures panels:
    size distributions (with the measured points, if fitted) and, for a BII fit, bii.png."""
    x = res.spec.sieves_mm
    panels = [("size_distributions.png", (6, 4.5), 1,
               lambda ax: draw_size_distributions(ax, x, res.spec.times_min, res.w, res.measured))]
    if res.bii_curve is not None:
        panels.append(("bii.png", (5, 4), 1, lambda ax: draw_bii(ax, *res.bii_curve)))
    return panels
