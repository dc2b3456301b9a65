"""Contact law of the reference DEM: the deck's force law (:mod:`pygrind.contact_law`, shared with the
energy extractor) plus the one step the integrator adds, the update of the shear history.

* tangential force on i, Eq. (2.40): shear history ``s += vt dt`` then projected on the tangent plane;
  ``F_t = -kt s - ct vt``; if ``kt |s| > mu |F_n|`` the spring force is scaled to ``mu |F_n|``, the
  viscous part dropped, and the history rescaled to ``s = -F_t / kt`` (Coulomb slider);
* normal force, relative velocity and rolling torque: :mod:`pygrind.contact_law` (re-exported here).

All functions take and return arrays with one row per contact (SI units).
"""
from __future__ import annotations

import numpy as np

from .. import contact_law
from ..contact_law import cross3, normal_force, relative_velocity, rolling_torque_cdt

__all__ = ["cross3", "normal_force", "relative_velocity", "rolling_torque_cdt", "tangential_force"]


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
