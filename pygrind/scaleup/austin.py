"""Austin's empirical scale-up relations for the specific rate of breakage S (Lee 2022, §3.4.5).

All three are proportionalities (Austin, Klimpel and Luckie 1984); only ratios against a reference
condition mean anything, so :func:`relative_S` divides by the reference point.

* Eq. (3.26)  S ~ exp(-c U) / (1 + 6.6 J^2.3)      ball filling J, powder filling U;
              c = 1.2 (dry) or 1.32 (wet)
* Eq. (3.27)  S ~ sqrt(D) / d                       mill diameter D, ball diameter d
* Eq. (3.28)  S ~ (phi - 0.1) / (1 + exp(15.7 (phi - 0.94)))   speed as a fraction of critical

Interface units: D in m, d in mm (the thesis' axes); their units cancel in any ratio.
The lifter height does not appear in Austin's relations (factor 1).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..errors import AustinError
from ..validation import check, check_array, choice, interval

WET_DRY_C = {"dry": 1.2, "wet": 1.32}   # Eq. (3.26) wet/dry coefficient c


def _check(name: str, x, bound: str) -> np.ndarray:
    return check_array(name, x, interval(bound), AustinError)


def wet_dry_coefficient(c: float | str) -> float:
    """c of Eq. (3.26): 'dry' -> 1.2, 'wet' -> 1.32, or a positive number."""
    if isinstance(c, str):
        if c not in WET_DRY_C:
            raise AustinError(f"c = {c!r} is not allowed; allowed: 'dry', 'wet' or a number in [0, inf)")
        return WET_DRY_C[c]
    return float(_check("c", c, "[0, inf)"))


def filling_factor(J, U, c: float | str = "dry"):
    """Eq. (3.26): exp(-c U) / (1 + 6.6 J^2.3) (relative units); J in (0, 1), U in (0, inf)."""
    J = _check("J", J, "(0, 1)")
    U = _check("U", U, "(0, inf)")
    return np.exp(-wet_dry_coefficient(c) * U) / (1.0 + 6.6 * J ** 2.3)


def diameter_factor(D_m, d_mm):
    """Eq. (3.27): sqrt(D) / d (relative units); D mill diameter in m, d ball diameter in mm."""
    D = _check("D", D_m, "(0, inf) m")
    d = _check("d", d_mm, "(0, inf) mm")
    return np.sqrt(D) / d


def speed_factor(phi):
    """Eq. (3.28): (phi - 0.1) / (1 + exp(15.7 (phi - 0.94))) (relative units); phi in (0.1, 1)."""
    phi = _check("phi", phi, "(0.1, 1)")
    return (phi - 0.1) / (1.0 + np.exp(15.7 * (phi - 0.94)))


def speed_optimum() -> float:
    """Fraction of critical speed where Eq. (3.28) is largest (about 0.79)."""
    r = minimize_scalar(lambda p: -float(speed_factor(p)), bounds=(0.11, 0.999), method="bounded",
                        options={"xatol": 1e-10})
    return float(r.x)


@dataclass(frozen=True)
class Condition:
    """The operating variables Austin's relations use (interface units)."""
    J: float = 0.2             # formal ball filling (-)
    U: float = 0.5             # formal powder filling (-)
    D_m: float = 0.2           # mill diameter (m)
    d_mm: float = 25.4         # ball diameter (mm)
    phi: float = 0.7           # fraction of critical speed (-)

    @classmethod
    def from_config(cls, cfg) -> "Condition":
        """From a :class:`pygrind.config.MillConfig`."""
        return cls(J=cfg.balls.filling_J, U=cfg.rock.filling_U, D_m=cfg.mill.diameter_mm / 1000.0,
                   d_mm=cfg.balls.diameter_mm, phi=cfg.mill.speed_fraction)


def austin_factor(cond: Condition, c: float | str = "dry") -> float:
    """Product of Eqs. (3.26)-(3.28) for one condition (relative units)."""
    return float(filling_factor(cond.J, cond.U, c) * diameter_factor(cond.D_m, cond.d_mm)
                 * speed_factor(cond.phi))


def relative_S(cond: Condition, ref: Condition, c: float | str = "dry") -> float:
    """S(cond) / S(ref) by Eqs. (3.26)-(3.28): the proportionalities normalised to the reference."""
    return austin_factor(cond, c) / austin_factor(ref, c)


def relative_curve(variable: str, values, ref: Condition, c: float | str = "dry") -> np.ndarray:
    """Relative S along one variable ('J', 'U', 'D_m', 'd_mm' or 'phi'), the others as in ref."""
    names = ("J", "U", "D_m", "d_mm", "phi")
    check("variable", variable, choice(*names), AustinError)
    v = np.asarray(values, float)
    kw = {n: getattr(ref, n) for n in names}
    kw[variable] = v
    f = filling_factor(kw["J"], kw["U"], c) * diameter_factor(kw["D_m"], kw["d_mm"]) * speed_factor(kw["phi"])
    return np.asarray(f / austin_factor(ref, c), float)

