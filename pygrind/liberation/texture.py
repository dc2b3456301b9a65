"""Liberation sizes from a mineral grain-size distribution (Lee 2022, §4.3.3, Table 4.5).

Units: grain sizes in mm at this interface (the thesis tabulates micrometres; the spec
reader converts ``*_um`` keys).

Method (§4.3.3): the cumulative grain-size distribution (by mass) between d10 and d90 is cut
into five sections of equal mass (16 % each); each section is represented by one liberation
size and given weight 1/5 in the weight-averaged model result.  The thesis does not say which
size represents a section; here it is the section's mass median, i.e. the grain size at the
cumulative fractions 0.18, 0.34, 0.50, 0.66 and 0.82.  Sizes are interpolated linearly in
cumulative fraction against log size.  Returned largest first, like Table 4.5.
"""
from __future__ import annotations

import numpy as np

from ..errors import UserError


def check_grain_distribution(size_mm, passing) -> tuple[np.ndarray, np.ndarray]:
    """Validate (size, cumulative mass fraction passing) pairs; returns them sorted by size."""
    x = np.asarray(size_mm, float)
    P = np.asarray(passing, float)
    if x.ndim != 1 or x.shape != P.shape or x.size < 2:
        raise UserError("grain size distribution: need matching lists of sizes and cumulative "
                        f"fractions (>= 2 points), got {x.size} sizes and {P.size} fractions")
    if np.any(~np.isfinite(x)) or np.any(x <= 0):
        raise UserError(f"grain size distribution: sizes {x.tolist()} must be > 0")
    if np.any(P < 0) or np.any(P > 1):
        raise UserError(f"grain size distribution: cumulative fractions {P.tolist()} must lie in [0, 1]")
    o = np.argsort(x)
    x, P = x[o], P[o]
    if np.any(np.diff(x) == 0):
        raise UserError("grain size distribution: repeated sizes")
    if np.any(np.diff(P) < 0):
        raise UserError("grain size distribution: cumulative fraction passing must not decrease "
                        "with size")
    return x, P


def grain_quantile(size_mm, passing, fraction) -> np.ndarray:
    """Grain size (mm) at the given cumulative mass fraction(s), log-size interpolation."""
    x, P = check_grain_distribution(size_mm, passing)
    f = np.atleast_1d(np.asarray(fraction, float))
    if np.any(f < P[0]) or np.any(f > P[-1]):
        raise UserError(f"grain size distribution covers cumulative fractions {P[0]:g}..{P[-1]:g}; "
                        f"fractions {f.tolist()} requested")
    # strictly increasing P needed by interp: drop flat runs' inner points
    keep = np.concatenate([[True], np.diff(P) > 0])
    return np.exp(np.interp(f, P[keep], np.log(x[keep])))


def liberation_sizes(size_mm, passing, n_sections: int = 5, lo: float = 0.10,
                     hi: float = 0.90) -> tuple[np.ndarray, np.ndarray]:
    """§4.3.3: ``n_sections`` liberation sizes (mm, largest first) and their equal weights from the
    grain-size distribution between d_lo and d_hi (defaults d10, d90, five sections)."""
    if int(n_sections) != n_sections or n_sections < 1:
        raise UserError(f"n_sections = {n_sections!r} must be a positive integer")
    if not 0.0 <= lo < hi <= 1.0:
        raise UserError(f"section limits lo = {lo!r}, hi = {hi!r} must satisfy 0 <= lo < hi <= 1")
    edges = np.linspace(lo, hi, int(n_sections) + 1)
    mids = 0.5 * (edges[:-1] + edges[1:])
    D = grain_quantile(size_mm, passing, mids)[::-1]
    return D, np.full(int(n_sections), 1.0 / n_sections)
