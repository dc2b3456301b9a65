"""Figure plumbing shared by the result objects' ``plot`` methods.

Figures are made with :class:`matplotlib.figure.Figure` directly, not through pyplot, so writing PNGs
never switches a notebook's backend and leaves no figure open.  A ``plot(target)`` method accepts a
folder (the PNGs are written there, their paths returned), an Axes (or a sequence of Axes) to draw
into, or nothing (new figures are returned, for a notebook to show).
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Callable, Sequence

from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .fileio import atomic_write_bytes

DPI = 120


def new_axes(figsize=(5.5, 4), ncols: int | tuple[int, int] = 1):
    """A new Figure and its Axes: one, a tuple of ``ncols`` in a row, or for ``ncols`` = (rows, cols)
    a (rows, cols) array of Axes."""
    fig = Figure(figsize=figsize, layout="constrained")     # copes with colour bars and insets
    if isinstance(ncols, tuple):
        return fig, fig.subplots(*ncols, squeeze=False)
    axes = fig.subplots(1, ncols)
    return fig, axes


def save(fig, path) -> Path:
    """Write one figure (PNG, 120 dpi) through the atomic writer: a link at path is replaced, never
    written through (pygrind.fileio)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return atomic_write_bytes(path, buf.getvalue())


def is_axes(obj) -> bool:
    return isinstance(obj, Axes)


def render(target, panels: Sequence[tuple[str, tuple, int, Callable]]):
    """Draw ``panels`` - (file name, figsize, number of axes or (rows, cols), draw(axes)) - according
    to ``target``:

    * a folder (str or Path): one PNG per panel there; returns their paths as strings;
    * an Axes, or a sequence of Axes: the first panels drawn into them in order (a panel of n axes
      takes n of them); returns ``target``;
    * None: new Figures, one per panel; returns them as a list.
    """
    if target is None or isinstance(target, (str, Path)):
        folder = None if target is None else Path(target)
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
        out = []
        for name, figsize, n, draw in panels:
            fig, axes = new_axes(figsize, n)
            draw(axes)
            out.append(fig if folder is None else str(save(fig, folder / name)))
        return out
    axes = [target] if is_axes(target) else list(target) if isinstance(target, (list, tuple)) or \
        hasattr(target, "ravel") else []
    if not axes or not all(is_axes(a) for a in axes):
        raise TypeError(f"plot target: a folder, a matplotlib Axes, a sequence of Axes, or None; "
                        f"not {type(target).__name__}")
    i = 0
    for _, _, n, draw in panels:
        k = n[0] * n[1] if isinstance(n, tuple) else n
        if i + k > len(axes):
            break
        draw(axes[i] if k == 1 and not isinstance(n, tuple) else tuple(axes[i:i + k]))
        i += k
    return target
