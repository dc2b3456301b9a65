"""The extractor's fixed inputs: its error type, the particle table of initial.dump and the contact
law's constants per type pair (with the interval forms of :mod:`pygrind.energy.reconstruct`)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...contact_law import M_T_FACTOR, Law
from ...engine.dumpfiles import last_frame
from ...errors import ExtractError  # noqa: F401  (re-exported: the run folder or dump does not fit)
from ...quantities import MillQuantities
from ..reconstruct import interval_form_discrete
from ..store import KIND_BALL, KIND_ROCK, size_class_of


@dataclass
class Particles:
    """Particle table from post/initial.dump: arrays indexed by atom id (0 unused)."""
    id: np.ndarray
    type: np.ndarray
    radius_m: np.ndarray
    mass_kg: np.ndarray
    type_by_id: np.ndarray
    mass_by_id: np.ndarray
    radius_by_id: np.ndarray

    @classmethod
    def from_dump(cls, path: str | Path) -> "Particles":
        cols = last_frame(path, ("type", "radius", "mass"), ExtractError, "the settle stage did not finish?")
        ids = cols["id"].astype(np.int64)
        types = cols["type"].astype(np.int64)
        n = int(ids.max()) + 1
        type_by_id = np.zeros(n, np.int64)
        mass_by_id = np.zeros(n)
        type_by_id[ids] = types
        mass_by_id[ids] = cols["mass"]
        radius_by_id = np.zeros(n)
        radius_by_id[ids] = cols["radius"]
        return cls(ids, types, cols["radius"], cols["mass"], type_by_id, mass_by_id, radius_by_id)

    def table(self, top_size_m: float, type_ball: int = 1) -> dict[str, np.ndarray]:
        """Rows of /particles (store.PARTICLE_COLUMNS); size_class is the sqrt(2) class below the top size."""
        ball = self.type == type_ball
        return {"id": self.id, "type": self.type, "kind": np.where(ball, KIND_BALL, KIND_ROCK),
                "size_class": np.where(ball, -1, size_class_of(2 * self.radius_m, top_size_m)),
                "diameter_m": 2 * self.radius_m, "mass_kg": self.mass_kg}


@dataclass
class LawConstants:
    """The contact law's constants (SI), one entry per type pair or per contact row."""
    kn: np.ndarray       # normal stiffness (N/m)
    cn: np.ndarray       # normal damping (N s/m)
    kt: np.ndarray       # tangential stiffness (N/m)
    ct: np.ndarray       # tangential damping (N s/m)
    mu: np.ndarray       # friction coefficient
    m_star: np.ndarray   # effective mass (kg)


@dataclass
class LawTable(LawConstants):
    """Per type pair (flat index (ti-1)*n + tj-1) constants and interval forms for step h."""
    n: int
    a: np.ndarray
    w: np.ndarray
    Q: np.ndarray        # (n*n, 4, 4) normal, discrete-step form
    Qt: np.ndarray       # (n*n, 4, 4) tangential stick motion (k_t, C_t, m_t = 2/7 m*)
    mu_r: np.ndarray | None = None   # rolling friction coefficient (cdt, Eq. 2.49)

    @classmethod
    def build(cls, derived: MillQuantities, dt: float, every: int) -> "LawTable":
        table = derived.contacts
        n = table.n_types
        kn, cn = table.kn.ravel(), table.cn.ravel()
        m_star = table.m_star.ravel()
        laws = [Law(float(kn[k]), float(cn[k]), float(m_star[k])) for k in range(n * n)]
        normal_forms = np.stack([interval_form_discrete(law, dt, every) for law in laws])
        kt, ct = table.kt.ravel(), table.ct.ravel()
        tangential_forms = np.stack([interval_form_discrete(
            Law(float(kt[k]), float(max(ct[k], 1e-300)), float(M_T_FACTOR * m_star[k])), dt, every)
            for k in range(n * n)])
        return cls(kn=kn, cn=cn, kt=kt, ct=ct, mu=table.friction.ravel(), m_star=m_star, n=n,
                   a=np.array([law.decay_rate for law in laws]), w=np.array([law.omega_d for law in laws]), Q=normal_forms,
                   Qt=tangential_forms, mu_r=table.rolling_friction.ravel())

    def pair_index(self, type_a: np.ndarray, type_b: np.ndarray) -> np.ndarray:
        """Flat type-pair index of atom types (1-based) a and b."""
        return (type_a - 1) * self.n + (type_b - 1)
