"""Material studies on fixed DEM energy data (Lee 2022, §3.4.4, Figs. 3.15-3.16, 3.18-3.21).

The DEM histories fix the machine-dependent part; S is recomputed for any grid of material
parameters (E_inf, x_0f, chi, xE0) and feed sizes (one Histories per feed size, e.g. one run per
top size 3.34-9.44 mm), then A and alpha of S = A (x/x_0)^alpha (Eq. 4.1, the small-size part of
Eq. 2.3) and the log-log slope of S against E_inf are fitted by linear least squares on logs.
"""
from __future__ import annotations

import itertools
from typing import Iterable, Sequence

import numpy as np
import pandas as pd
from scipy.linalg import lstsq

from ..figures import render
from .cyclic import S_eq320_many, S_eq321
from .headline import S_dem
from .histories import Histories
from .params import Material


def loglog_slope(x, y) -> float:
    """Slope of ln y against ln x (least squares with intercept)."""
    X = np.column_stack([np.ones(len(x)), np.log(np.asarray(x, float))])
    return float(lstsq(X, np.log(np.asarray(y, float)))[0][1])


def fit_size_power(x_mm, S, x0_mm: float = 1.0) -> tuple[float, float]:
    """Eq. (4.1): S = A (x / x_0)^alpha; returns (A in the units of S, alpha)."""
    X = np.column_stack([np.ones(len(x_mm)), np.log(np.asarray(x_mm, float) / x0_mm)])
    c = lstsq(X, np.log(np.asarray(S, float)))[0]
    return float(np.exp(c[0])), float(c[1])


def rate_grid(feeds: Sequence[Histories], Einf: Iterable[float], x0f: Iterable[float], chi: Iterable[float],
              xE0: Iterable[float], base: Material | None = None, size_basis: str = "particle",
              top_class_only: bool = True) -> pd.DataFrame:
    """S (1/min) of the top class of every feed for every parameter combination: the headline S on
    the real record (S_dem, :mod:`pygrind.breakage.headline`), Eq. (3.20) and Eq. (3.21).

    Columns: feed, x_mm (class upper sieve), Einf, x0f, chi, xE0, S_dem, S_eq320, S_eq321."""
    base = base or Material()
    combos = list(itertools.product(Einf, x0f, chi, xE0))
    mats = [base.replace(strength="size", Einf_J_per_kg=a, x0f_mm=b, chi=c, xE0_Jmm_per_kg=d, gamma_D=None)
            for a, b, c, d in combos]
    rows = []
    for i, h in enumerate(feeds):
        hc = h.of_class(int(h.size_class.min())) if top_class_only else h
        s320 = S_eq320_many(hc, mats, size_basis)
        x = float(hc.class_size_mm(hc.size_class.min()))
        for (a, b, c, d), m, s in zip(combos, mats, s320):
            rows.append(dict(feed=i, x_mm=x, Einf=a, x0f=b, chi=c, xE0=d, S_dem=S_dem(hc, m, size_basis),
                             S_eq320=s, S_eq321=S_eq321(hc, m, size_basis)))
    return pd.DataFrame(rows)


def einf_slopes(grid: pd.DataFrame, col: str = "S_dem") -> pd.DataFrame:
    """d ln S / d ln E_inf for each (feed, x0f, chi, xE0) group (Figs. 3.15, 3.16, 3.19)."""
    out = [dict(feed=k[0], x_mm=g.x_mm.iloc[0], x0f=k[1], chi=k[2], xE0=k[3], slope=loglog_slope(g.Einf, g[col]))
           for k, g in grid.groupby(["feed", "x0f", "chi", "xE0"]) if g.Einf.nunique() > 1]
    return pd.DataFrame(out)


def alpha_vs_chi(grid: pd.DataFrame, col: str = "S_dem", x0_mm: float = 1.0) -> pd.DataFrame:
    """A and alpha of Eq. (4.1) over the feed sizes for each (Einf, x0f, chi, xE0) (Figs. 3.18, 3.21)."""
    out = []
    for k, g in grid.groupby(["Einf", "x0f", "chi", "xE0"]):
        if g.x_mm.nunique() > 1:
            A, al = fit_size_power(g.x_mm, g[col], x0_mm)
            out.append(dict(Einf=k[0], x0f=k[1], chi=k[2], xE0=k[3], A=A, alpha=al))
    return pd.DataFrame(out)


def plot_study(grid: pd.DataFrame, target=None, col: str = "S_dem"):
    """Figures like Figs. 3.15/3.19 (S vs E_inf, log-log) and 3.18/3.21 (alpha vs chi) from rate_grid,
    drawn per pygrind.figures.render's target (a folder: S_vs_Einf.png, alpha_vs_chi.png)."""
    panels = []
    sl = einf_slopes(grid, col)
    if len(sl):
        def draw_einf(ax):
            for k, g in grid.groupby(["feed", "x0f", "chi", "xE0"]):
                if g.Einf.nunique() > 1:
                    s = sl[(sl.feed == k[0]) & (sl.x0f == k[1]) & (sl.chi == k[2]) & (sl.xE0 == k[3])].slope.iloc[0]
                    ax.loglog(g.Einf, g[col], "o-", ms=3, label=f"x={g.x_mm.iloc[0]:.3g} mm, x0f={k[1]:g}, "
                              f"chi={k[2]:g}, xE0={k[3]:g}: slope {s:.2f}")
            ax.set_xlabel("E_inf (J/kg)")
            ax.set_ylabel("S (1/min)")
            ax.legend(fontsize=6)
        panels.append(("S_vs_Einf.png", (5.5, 4), 1, draw_einf))
    av = alpha_vs_chi(grid, col)
    if len(av):
        def draw_alpha(ax):
            for k, g in av.groupby(["Einf", "x0f", "xE0"]):
                ax.plot(g.chi, g.alpha, "o-", ms=3, label=f"E_inf={k[0]:g}, x0f={k[1]:g}, xE0={k[2]:g}")
            lim = [av.chi.min(), av.chi.max()]
            ax.plot(lim, lim, "k:", lw=0.8, label="alpha = chi")
            ax.set_xlabel("chi (Eq. 3.8)")
            ax.set_ylabel("alpha (Eq. 4.1)")
            ax.legend(fontsize=6)
        panels.append(("alpha_vs_chi.png", (5.5, 4), 1, draw_alpha))
    return render(target, panels)
