"""The contact law of the deck, in one place: linear spring-dashpot normal force, tangential spring
with history, viscous damping and a Coulomb cap, constant-directional-torque rolling friction (§2.2).

The LIGGGHTS deck uses ``pair_style gran model hooke/stiffness tangential history rolling_friction cdt``
with ``absolute_damping on``, ``tangential_damping on`` and ``limitForce off``
(:mod:`pygrind.engine.contact_deck`); the numpy DEM and the energy extractor evaluate it from here.

Constants per type pair (SI; :func:`pygrind.quantities.contact_table`, re-exported here): E*
(Eq. 2.42), k_n = 0.094 E* R* (Eq. 2.41), C_n = sqrt(4 m* k_n / (1 + beta²)), beta = pi / ln e
(Eqs. 2.44-2.46), k_t = (kt/kn) k_n, C_t = (ct/cn) C_n, mu, mu_r; contact duration Eq. 3.3.

Per contact, with ``en`` the unit normal from the partner j (or the wall) to particle i:

* overlap ``delta = R_i + R_j - |x_i - x_j|``, contact radii ``cr = R - delta/2``;
* ``v_rel = v_i - v_j - (cr_i w_i + cr_j w_j) x en``, ``vn = v_rel . en`` (negative while
  approaching), ``vt = v_rel - vn en``;
* normal force on i, Eqs. (2.39)-(2.40): ``F_n = k_n delta - C_n vn`` along en (may turn attractive:
  limitForce off); inverted, ``u = -vn = (F_n - k_n delta) / C_n``;
* tangential force ``F_t = -k_t s - C_t vt``; where ``k_t |s| > mu |F_n|`` the spring force is
  scaled to ``mu |F_n|`` and the viscous part dropped (history rescaled to ``s = -F_t / k_t``);
* rolling friction, Eq. (2.49): ``M_r = -mu_r R* k_n delta w_rel/|w_rel|`` without its component
  along en.

All array functions take one row per contact.  The LIGGGHTS sources each line follows:
docs/energy.md (the contact law)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["M_T_FACTOR", "Law", "approach_speed", "contact_duration", "cross3", "damping_coefficient",
           "effective_modulus", "kn_linear", "normal_force", "relative_velocity", "rolling_torque_cdt",
           "tangential_force"]

def effective_modulus(E1, nu1, E2, nu2):
    """Eq. (2.42): 1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2."""
    return 1.0 / ((1 - nu1 ** 2) / E1 + (1 - nu2 ** 2) / E2)


def kn_linear(E_star, R_star):
    """Eq. (2.41): k_n = 0.094 E* R*."""
    return 0.094 * E_star * R_star


def damping_coefficient(m_star, kn, restitution):
    """Eq. (2.44)-(2.45): C_n = sqrt(4 m* k_n / (1 + beta^2)), beta = pi / ln(e)."""
    beta = math.pi / math.log(restitution)
    return math.sqrt(4 * m_star * kn / (1 + beta ** 2))


def contact_duration(m_star, kn, cn=0.0):
    """Eq. (3.3) T = pi sqrt(m*/k_n) (undamped); with damping the half period pi/omega_d."""
    w0sq = kn / m_star
    wd = math.sqrt(max(w0sq - (cn / (2 * m_star)) ** 2, 1e-300))
    return math.pi / wd if cn else math.pi * math.sqrt(m_star / kn)


#: tangential effective mass of two solid spheres (or a sphere and a wall), m_t = M_T_FACTOR * m*
M_T_FACTOR = 2.0 / 7.0


@dataclass(frozen=True)
class Law:
    """Linear spring-dashpot constants of one type pair (SI): kn (N/m), cn (N s/m), m* (kg)."""
    kn: float
    cn: float
    m_star: float

    @property
    def decay_rate(self) -> float:
        """Decay rate a = C_n / (2 m*) (1/s)."""
        return self.cn / (2 * self.m_star)

    @property
    def omega_d2_signed(self) -> float:
        """kn/m* - a² (1/s²), the damped frequency squared with its sign: > 0 underdamped (the normal
        law always is), < 0 overdamped."""
        return self.kn / self.m_star - self.decay_rate ** 2

    @property
    def omega_d(self) -> float:
        """Damped angular frequency sqrt(|kn/m* - a²|) (rad/s); a normal contact lasts pi/omega_d."""
        return math.sqrt(max(abs(self.omega_d2_signed), 1e-300))


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (m, 3) arrays (faster than np.cross for this shape)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def normal_force(kn, cn, delta_m, vn_m_s):
    """Eq. (2.39)-(2.40) linear spring-dashpot, signed magnitude along en (N): k_n delta - C_n vn.

    kn (N/m), cn (N s/m, absolute damping, Eq. 2.44), delta (m, > 0 in contact), vn (m/s) the
    normal relative velocity, negative while the surfaces approach.
    """
    return kn * delta_m - cn * vn_m_s


def approach_speed(fn_signed, delta, kn, cn):
    """u = dδ/dt = -vn = (F_n - k_n δ) / C_n (m/s): the normal law solved for the damping term."""
    return (np.asarray(fn_signed) - np.asarray(kn) * np.asarray(delta)) / np.asarray(cn)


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


def tangential_force(shear_m: np.ndarray, vt_m_s: np.ndarray, kt, ct, mu, fn_N):
    """Tangential force on i (N) of the history law for the spring displacement `shear_m` (n, 3):
    F_t = -k_t s - C_t vt in stick; -mu|F_n| s/|s| (no viscous term) where k_t|s| > mu|F_n|.

    Returns (F_t, sliding mask, scale): scale = mu|F_n| / (k_t|s|) where sliding, else 1; the
    integrator's rescaled history is then scale * s.
    """
    shear_m, vt_m_s = np.asarray(shear_m), np.asarray(vt_m_s)
    rows3 = shear_m.ndim == 2 and shear_m.shape[1] == 3 and vt_m_s.shape == shear_m.shape
    if rows3:     # (m, 3): written per component, the same bits as the broadcast form below, faster
        s0, s1, s2 = shear_m[:, 0], shear_m[:, 1], shear_m[:, 2]
        spring = kt * np.sqrt((s0 * s0 + s1 * s1) + s2 * s2)
    else:
        spring = kt * np.sqrt((shear_m ** 2).sum(axis=1))
    cap = mu * np.abs(fn_N)
    slide = spring > cap
    scale = np.where(slide, cap / np.where(slide, spring, 1.0), 1.0)
    if rows3:
        spring_k, damp = -(kt * scale), np.where(slide, 0.0, ct)
        ft = np.empty(np.shape(shear_m))
        for c in range(3):
            ft[:, c] = spring_k * shear_m[:, c] - damp * vt_m_s[:, c]
        return ft, slide, scale
    ft = -(kt * scale)[:, None] * shear_m - np.where(slide, 0.0, ct)[:, None] * vt_m_s
    return ft, slide, scale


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
