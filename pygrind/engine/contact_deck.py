"""LIGGGHTS lines for the thesis contact law (§2.2), per atom-type pair.

`pair_style gran model hooke/stiffness tangential history rolling_friction cdt` with
`absolute_damping on`, so the property tables are exactly
  kn        = 0.094 E* R*                          Eq. (2.41)-(2.43)
  gamman_abs = C_n = sqrt(4 m* kn / (1 + beta^2))   Eq. (2.44)-(2.46)
  kt = kt_over_kn * kn, gammat_abs = ct_over_cn * C_n
  coefficientFriction mu_f, coefficientRollingFriction mu_r (CDT, Eq. 2.47-2.49).
Each rock size has its own type, so R* and m* - and hence kn and C_n - hold exactly per pair.
"""
from __future__ import annotations

import numpy as np

from ..quantities import ContactTable

PAIR_STYLE = ("pair_style gran model hooke/stiffness tangential history rolling_friction cdt "
              "absolute_damping on limitForce off tangential_damping on")
WALL_MODEL = "model hooke/stiffness tangential history rolling_friction cdt"
#: model keywords go after the wall style in fix wall/gran
WALL_MODEL_KEYWORDS = "absolute_damping on limitForce off tangential_damping on"


def _matrix(name: str, m: np.ndarray) -> str:
    n = m.shape[0]
    vals = " ".join(f"{v:.10g}" for v in m.ravel())
    return f"fix m_{name} all property/global {name} peratomtypepair {n} {vals}"


def property_lines(t: ContactTable, youngs: np.ndarray, poisson: np.ndarray) -> list[str]:
    """fix property/global lines. youngs/poisson per type (needed by LIGGGHTS' checks only)."""
    return [
        f"fix m_E all property/global youngsModulus peratomtype {' '.join(f'{v:.6g}' for v in youngs)}",
        f"fix m_nu all property/global poissonsRatio peratomtype {' '.join(f'{v:.6g}' for v in poisson)}",
        _matrix("kn", t.kn),
        _matrix("kt", t.kt),
        _matrix("gamman_abs", t.cn),
        _matrix("gammat_abs", t.ct),
        _matrix("coefficientFriction", t.friction),
        _matrix("coefficientRollingFriction", t.rolling_friction),
    ]
