"""Contact law of the reference DEM: the deck's force law (:mod:`pygrind.contact_law`, shared with the
energy extractor) plus the one step the integrator adds, the update of the shear history.

* tangential force on i, Eq. (2.40): shear history ``s += vt dt`` then projected on the tangent plane;
  ``F_t = -kt s - ct vt``; if ``kt |s| > mu |F_n|`` the spring force is scaled to ``mu |F_n|``, the
  viscous part dropped, and the history rescaled to ``s = -F_t / kt`` (Coulomb slider);
* normal force, relative velocity and rolling torque: :mod:`pygrind.contact_law` (re-exported here).

All functions take and return arrays with one row per contact (SI units).

The integrator works component-major: vectors of m contacts as (3, m) arrays, one row per component,
which keeps numpy's per-call overhead down for the few hundred contacts of a step.  The ``*_rows``
functions are :mod:`pygrind.contact_law`'s in that layout, the same formulas with the same rounding
(``tests/test_refdem_contact.py`` checks them against the row-per-contact originals).
"""
from __future__ import annotations

import numpy as np

from .. import contact_law
from ..contact_law import cross3, normal_force, relative_velocity, rolling_torque_cdt

__all__ = ["cross3", "normal_force", "relative_velocity", "rolling_torque_cdt", "tangential_force",
           "cross_rows", "dot_rows", "relative_velocity_rows", "rolling_torque_rows", "tangential_force_rows"]


def tangential_force(shear_m: np.ndarray, vt_m_s: np.ndarray, en: np.ndarray, dt_s: float,
                     kt: np.ndarray, ct: np.ndarray, mu: np.ndarray, fn_N: np.ndarray):
    """Eq. (2.40) tangential spring with history, viscous damping and Coulomb cap (LIGGGHTS 'history').

    Returns (F_t on i (N), new shear history (m), sliding mask).  The history update is
    s <- P_t (s + vt dt) with P_t the projection on the plane normal to en; the force is
    :func:`pygrind.contact_law.tangential_force` of it; when sliding, s <- -F_t / kt.
    """
    s = shear_m + vt_m_s * dt_s
    s = s - np.einsum("ij,ij->i", s, en)[:, None] * en
    ft, slide, scale = contact_law.tangential_force(s, vt_m_s, kt, ct, mu, fn_N)
    if np.any(slide):
        s = np.where(slide[:, None], s * scale[:, None], s)
    return ft, s, slide


# ---------------------------------------------------------------------- component-major (3, m) layout
_YZX, _ZXY = np.array([1, 2, 0]), np.array([2, 0, 1])


def dot_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise dot product of (3, m) arrays, (m,).  Summed as (x + z) + y, the order of numpy's
    einsum("ij,ij->i") over rows of three, so that it rounds as the row-per-contact law does."""
    p = a * b
    return (p[0] + p[2]) + p[1]


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise cross product a x b of (3, m) arrays."""
    return a.take(_YZX, axis=0) * b.take(_ZXY, axis=0) - a.take(_ZXY, axis=0) * b.take(_YZX, axis=0)


def relative_velocity_rows(v_i, v_j, w_i, w_j, cr_i, cr_j, en):
    """:func:`pygrind.contact_law.relative_velocity` for (3, m) vectors: returns (vn (m,), vt (3, m))."""
    vrel = v_i - v_j - cross_rows(cr_i * w_i + cr_j * w_j, en)
    vn = dot_rows(vrel, en)
    return vn, vrel - vn * en


def tangential_force_rows(shear_m, vt_m_s, en, dt_s: float, kt, ct, mu, fn_N):
    """:func:`tangential_force` for (3, m) vectors: returns (F_t (3, m), new shear history (3, m),
    sliding mask (m,))."""
    s = shear_m + vt_m_s * dt_s
    s = s - dot_rows(s, en) * en
    sq = s * s
    spring = kt * np.sqrt((sq[0] + sq[1]) + sq[2])
    cap = mu * np.abs(fn_N)
    slide = spring > cap
    scale = np.where(slide, cap / np.where(slide, spring, 1.0), 1.0)
    ft = -(kt * scale) * s - np.where(slide, 0.0, ct) * vt_m_s
    if slide.any():
        s = np.where(slide, s * scale, s)
    return ft, s, slide


def rolling_torque_rows(w_rel, en, mu_r, kn, delta_m, r_star_m):
    """:func:`pygrind.contact_law.rolling_torque_cdt` for (3, m) vectors: the torque on i, (3, m)."""
    wmag = np.sqrt(dot_rows(w_rel, w_rel))
    spin = wmag > 0
    scale = np.where(spin, mu_r * kn * delta_m * r_star_m / np.where(spin, wmag, 1.0), 0.0)
    m = scale * w_rel
    m = m - dot_rows(m, en) * en
    return -m
