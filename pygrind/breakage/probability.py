"""Breakage probability per collision (Lee 2022, §3.3): Eqs. (3.5), (3.7), (3.8).

Energies are mass-specific (J/kg), sizes in mm, xE0 in J*mm/kg.
"""
from __future__ import annotations

import numpy as np

from ..errors import BreakageParameterError


def threshold_energy(xE0_Jmm_per_kg, x_mm) -> np.ndarray:
    """E_0 = xE0 / x (J/kg): the product x * E_0 is size independent (Eq. 2.32, §3.4.1)."""
    x = np.asarray(x_mm, float)
    if np.any(x <= 0):
        raise BreakageParameterError(f"x_mm has a value {x.min()!r} <= 0; allowed (0, inf) mm")
    if np.any(np.asarray(xE0_Jmm_per_kg) < 0):
        raise BreakageParameterError(f"xE0_Jmm_per_kg = {xE0_Jmm_per_kg!r}; allowed [0, inf) J*mm/kg")
    return np.asarray(xE0_Jmm_per_kg, float) / x


def strength_tavares(x_mm, Einf_J_per_kg, x0f_mm, chi) -> np.ndarray:
    """Eq. (3.8): E_b(x) = E_inf * (1 + (x_0f / x)^chi), J/kg (Tavares and King 1998)."""
    x = np.asarray(x_mm, float)
    if np.any(np.asarray(Einf_J_per_kg) <= 0):
        raise BreakageParameterError(f"Einf_J_per_kg = {Einf_J_per_kg!r}; allowed (0, inf) J/kg")
    if np.any(x <= 0):
        raise BreakageParameterError(f"x_mm has a value {x.min()!r} <= 0; allowed (0, inf) mm")
    return np.asarray(Einf_J_per_kg, float) * (1.0 + (np.asarray(x0f_mm, float) / x) ** np.asarray(chi, float))


def strength_power(x_mm, pE, qE) -> np.ndarray:
    """Eq. (3.7): E_b(x) = p_E * x^(-q_E), J/kg with x in mm."""
    if np.any(np.asarray(pE) <= 0):
        raise BreakageParameterError(f"pE = {pE!r}; allowed (0, inf) J/kg")
    return np.asarray(pE, float) * np.asarray(x_mm, float) ** (-np.asarray(qE, float))


def effective_energy(E_J_per_kg, E0_J_per_kg) -> np.ndarray:
    """(E_k - E_0)^+: the part of a collision energy above the threshold (zero below it), §3.3."""
    return np.maximum(np.asarray(E_J_per_kg, float) - E0_J_per_kg, 0.0)


def breakage_probability(E_J_per_kg, E0_J_per_kg, Eb_J_per_kg) -> np.ndarray:
    """Eq. (3.5): P_B = 1 - exp(-(E_k - E_0) / E_b) for E_k > E_0, else 0.

    E_b = 0 (a fully damaged particle, D = 1) gives P_B = 1 for any E_k > E_0.
    """
    Eb = np.asarray(Eb_J_per_kg, float)
    if np.any(Eb < 0):
        raise BreakageParameterError(f"Eb_J_per_kg has a value {Eb.min()!r} < 0; allowed (0, inf) J/kg")
    eff = effective_energy(E_J_per_kg, E0_J_per_kg)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(eff > 0, eff / Eb, 0.0)
    return -np.expm1(-ratio)


def fracture_energy(Eb_J_per_kg, p_fracture: float = 0.99) -> np.ndarray:
    """Effective energy at which Eq. (3.5) reaches p_fracture (99 %, §3.3.1): E_b ln(1/(1-p))."""
    if not 0 < p_fracture < 1:
        raise BreakageParameterError(f"p_fracture = {p_fracture!r}; allowed (0, 1)")
    return np.asarray(Eb_J_per_kg, float) * -np.log1p(-p_fracture)
