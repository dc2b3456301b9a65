"""Material-dependent breakage parameters (the DEM gives the machine-dependent energy histories).

Interface units follow the thesis: sizes in mm, mass-specific energies in J/kg, the size-energy
product xE0 in J*mm/kg.  A :class:`Material` is cheap to copy, so one set of DEM energy data can
be analysed for any number of materials (§3.4.3: machine- and material-dependent factors apart).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import BreakageParameterError
from ..validation import Bound, check, choice, interval
from .probability import strength_power, strength_tavares, threshold_energy

STRENGTH_MODELS = ("constant", "size", "power")

__all__ = ["BreakageParameterError", "Material", "STRENGTH_MODELS", "validate_material"]


@dataclass(frozen=True)
class Material:
    """Breakage-probability, weakening and progeny parameters of one material.

    xE0_Jmm_per_kg  size * threshold energy, constant over sizes (Eq. 2.32): E_0 = xE0 / x
    strength        'constant': E_b = Eb_J_per_kg; 'size': Eq. (3.8) E_inf (1 + (x0f/x)^chi);
                    'power': Eq. (3.7) p_E x^-q_E (x in mm)
    gamma_D         Tavares-King damage accumulation constant of Eq. (3.10); None = no weakening
    M               maximum t10 of Eq. (3.13), in (0, 1]; 0.5 is a generic value (not in the thesis)
    p_fracture      breakage probability at which the fracture energy E_f of Eq. (3.10) is taken
                    (99 %, §3.3.1): E_f = E_b ln(1 / (1 - p_fracture))
    e_min_J_per_kg  events below this mass-specific energy are ignored, in every analysis
                    (default 0.1 J/kg).  The thesis states the floor for its xE0 = 0 study (§3.4.4:
                    the DEM produces many tiny energies that should not count); pygrind applies it
                    everywhere as a noise floor of the energy record, a documented choice: it
                    changes nothing while E_0 >= e_min (base case: E_0 = 2/6.675 = 0.30 J/kg), and
                    once weakening takes E_0 below it, events under e_min still do not count.
                    Set 0 to count every event.
    """
    xE0_Jmm_per_kg: float = 2.0
    strength: str = "constant"
    Eb_J_per_kg: float = 8.1
    Einf_J_per_kg: float = 2.0
    x0f_mm: float = 50.0
    chi: float = 0.6
    pE: float = 8.1
    qE: float = 0.0
    gamma_D: float | None = None
    M: float = 0.5
    p_fracture: float = 0.99
    e_min_J_per_kg: float = 0.1

    def __post_init__(self):
        validate_material(self)

    def replace(self, **kw) -> "Material":
        return dataclasses.replace(self, **kw)

    @property
    def weakening(self) -> bool:
        return self.gamma_D is not None

    def E0(self, x_mm) -> np.ndarray:
        """Threshold energy E_0 = xE0 / x (J/kg), §3.4.1 / Eq. (2.32)."""
        return threshold_energy(self.xE0_Jmm_per_kg, x_mm)

    def Eb(self, x_mm) -> np.ndarray:
        """Strength E_b (J/kg) at size x (mm) by the chosen model."""
        x = np.asarray(x_mm, float)
        if self.strength == "constant":
            return np.full(x.shape, self.Eb_J_per_kg)
        if self.strength == "size":
            return strength_tavares(x, self.Einf_J_per_kg, self.x0f_mm, self.chi)
        return strength_power(x, self.pE, self.qE)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _positive(unit: str = "") -> Bound:
    return interval("(0, inf)").with_unit(unit)


def validate_material(m: Material) -> None:
    """BreakageParameterError naming the first impossible parameter and its allowed range."""
    def req(name, bound):
        check(name, getattr(m, name), bound, BreakageParameterError)
    req("xE0_Jmm_per_kg", interval("[0, inf) J*mm/kg"))
    req("strength", choice(*STRENGTH_MODELS))
    if m.strength == "constant":
        req("Eb_J_per_kg", _positive("J/kg"))
    elif m.strength == "size":
        req("Einf_J_per_kg", _positive("J/kg"))
        req("x0f_mm", _positive("mm"))
        req("chi", _positive())
    else:
        req("pE", _positive("J/kg at x = 1 mm"))
        req("qE", interval("(-inf, inf)"))
    if m.gamma_D is not None:
        req("gamma_D", _positive("(or None for no weakening)"))
    req("M", interval("(0, 1]"))
    req("p_fracture", interval("(0, 1)"))
    req("e_min_J_per_kg", interval("[0, inf) J/kg"))
