"""Contact law of the reference DEM: the same force law as the LIGGGHTS deck, vectorised over contacts.

The deck uses ``pair_style gran model hooke/stiffness tangential history rolling_friction cdt``
with ``absolute_damping on``, ``tangential_damping on`` and ``limitForce off``
(:mod:`pygrind.engine.contactlaw`).  Read from the LIGGGHTS-PUBLIC sources (normal_model_hooke_stiffness.h,
tangential_model_history.h, rolling_model_cdt.h, surface_model_default.h) and written here from scratch:

* geometry: ``en`` is the unit normal pointing from partner j (or the wall) to particle i,
  ``delta = R_i + R_j - |x_i - x_j|`` the overlap, contact radii ``cr_i = R_i - delta/2``;
* relative velocity at the contact point ``v_rel = v_i - v_j - (cr_i w_i + cr_j w_j) x en``;
  ``vn = v_rel . en`` (negative while approaching), ``vt = v_rel - vn en``;
* normal force on i, Eq. (2.39): ``F_n = (kn delta - cn vn) en`` (may turn attractive at the end of a
  contact: limitForce off);
* tangential force on i, Eq. (2.40): shear history ``s += vt dt`` then projected on the tangent plane;
  ``F_t = -kt s - ct vt``; if ``kt |s| > mu |F_n|`` the spring force is scaled to ``mu |F_n|``, the
  viscous part dropped, and the history rescaled to ``s = -F_t / kt`` (Coulomb slider);
* rolling friction, Eq. (2.49), constant directional torque: ``M_r = -mu_r R* kn delta w_rel/|w_rel|``
  with its component along ``en`` removed (LIGGGHTS uses the elastic part kn delta as |F_n|; for walls
  w_rel is the particle's own w, as in LIGGGHTS' wall branch).

All functions take and return arrays with one row per contact (SI units).
"""
from __future__ import annotations

import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (m, 3) arrays (faster than np.cross for this shape)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def normal_force(kn: np.ndarray, cn: np.ndarray, delta_m: np.ndarray, vn_m_s: np.ndarray) -> np.ndarray:
    """Eq. (2.39) linear spring-dashpot, signed magnitude along en (N): kn delta - cn vn.

    kn (N/m), cn (N s/m, absolute damping, Eq. 2.44), delta (m, > 0 in contact),
    vn (m/s) the normal relative velocity, negative while the surfaces approach.
    """
    return kn * delta_m - cn * vn_m_s


def relative_velocity(v_i: np.ndarray, v_j: np.ndarray, w_i: np.ndarray, w_j: np.ndarray,
                      cr_i: np.ndarray, cr_j: np.ndarray, en: np.ndarray):
    """Velocity of i's contact point relative to j's: returns (vn, vt) with vt the tangential vector.

    cr_i, cr_j are the contact radii (m); w are angular velocities (rad/s); for a wall pass w_j = 0,
    cr_j = 0 and v_j = the wall velocity at the contact point.
    """
    w = cr_i[:, None] * w_i + cr_j[:, None] * w_j
    vrel = v_i - v_j - cross3(w, en)
    vn = np.einsum("ij,ij->i", vrel, en)
    vt = vrel - vn[:, None] * en
    return vn, vt


def tangential_force(shear_m: np.ndarray, vt_m_s: np.ndarray, en: np.ndarray, dt_s: float,
                     kt: np.ndarray, ct: np.ndarray, mu: np.ndarray, fn_N: np.ndarray):
    """Eq. (2.40) tangential spring with history, viscous damping and Coulomb cap (LIGGGHTS 'history').

    Returns (F_t on i (N), new shear history (m), sliding mask).  The history update is
    s <- P_t (s + vt dt) with P_t the projection on the plane normal to en; when sliding,
    F_t = -mu |F_n| s/|s| and s <- -F_t / kt.
    """
    s = shear_m + vt_m_s * dt_s
    s = s - np.einsum("ij,ij->i", s, en)[:, None] * en
    smag = np.sqrt(np.einsum("ij,ij->i", s, s))
    ft_spring = kt * smag
    ft_cap = mu * np.abs(fn_N)
    slide = ft_spring > ft_cap
    ft = -kt[:, None] * s - ct[:, None] * vt_m_s
    if np.any(slide):
        ratio = np.where(slide & (smag > 0), ft_cap / np.where(ft_spring > 0, ft_spring, 1.0), 0.0)
        ft_slide = -kt[:, None] * s * ratio[:, None]
        ft = np.where(slide[:, None], ft_slide, ft)
        s = np.where(slide[:, None], s * ratio[:, None], s)
    return ft, s, slide


def rolling_torque_cdt(w_rel: np.ndarray, en: np.ndarray, mu_r: np.ndarray, kn: np.ndarray,
                       delta_m: np.ndarray, r_star_m: np.ndarray) -> np.ndarray:
    """Eq. (2.49) constant directional torque (Ai et al. 2011) on particle i (N m); j gets the opposite.

    M_r = -mu_r R* (kn delta) w_rel/|w_rel|, minus its component along en (no torsion torque).
    Zero where |w_rel| = 0.
    """
    wmag = np.sqrt(np.einsum("ij,ij->i", w_rel, w_rel))
    scale = np.where(wmag > 0, mu_r * kn * delta_m * r_star_m / np.where(wmag > 0, wmag, 1.0), 0.0)
    m = scale[:, None] * w_rel
    m = m - np.einsum("ij,ij->i", m, en)[:, None] * en
    return -m
