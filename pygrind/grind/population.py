"""The charge of a grinding simulation and its regeneration between cycles (Lee 2022, §3.3.2, §3.4.1,
Fig. 3.5).

A :class:`Population` is the balls plus one row per rock in the DEM (diameter, sqrt(2) size class,
current threshold E_0 and strength E_b, which weakening lowers, Eqs. 3.9-3.12), plus two mass
ledgers that are not in the DEM:

* ``fines_kg``: progeny finer than x_min = 1.72 mm.  Under the default fines policy ``"keep"``
  (§3.3.2) there are none: they are lumped into the finest class, a sink, so the rock mass in the
  DEM and the powder filling U stay the feed's.  Under ``"remove"`` they leave the DEM but stay in
  the mass balance, and U falls cycle by cycle.
* ``pending_kg[c]``: progeny mass of class c not yet turned into whole particles (below one
  particle of the class), carried to the next regeneration.

Mass balance (checked at every regeneration, relative tolerance 1e-9 of the charge):
``sum(rock masses) + sum(pending_kg) + fines_kg == charge_kg``, with sphere masses
``rho pi d^3 / 6`` (LIGGGHTS gets the same diameters, 8 significant digits).

Size classes: sqrt(2) classes from the feed's top size down to x_min (``progeny.sqrt2_sieves_mm``);
class c holds (sieve[c+1], sieve[c]].  The feed keeps the thesis's five sizes top * 2^(-0.1 k)
(§3.1, all in class 0); progeny of class c >= 1 get the geometric mean of the class's sieves, each
distinct diameter its own LIGGGHTS atom type; new progeny start undamaged (E_0 = xE0/x, E_b(x)).

Why the fines policy and the representative size are what they are: docs/validation.md (grind
regeneration)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..breakage.params import BreakageParameterError, Material
from ..breakage.progeny import X_MIN_MM, progeny_mass_fractions, sqrt2_sieves_mm
from ..config import MillConfig
from ..errors import MassBalanceError
from ..quantities import mill_quantities, sphere_mass
from ..validation import check, choice

MASS_TOL = 1e-9
FINES_POLICIES = ("keep", "remove")




def class_of(d_mm, sieves_mm: np.ndarray) -> np.ndarray:
    """sqrt(2) class index of each diameter: c with sieve[c+1] < d <= sieve[c] (relative tolerance
    1e-12 at the sieves); len(sieves) - 1 means finer than x_min (fines); -1 means above the top."""
    d = np.atleast_1d(np.asarray(d_mm, float))
    s = np.asarray(sieves_mm, float)
    return (d[:, None] * (1 - 1e-12) <= s[None, :]).sum(axis=1) - 1


def representative_mm(sieves_mm: np.ndarray) -> np.ndarray:
    """Representative diameter of each class: sqrt(sieve[c] sieve[c+1]) (mm)."""
    s = np.asarray(sieves_mm, float)
    return np.sqrt(s[:-1] * s[1:])


@dataclass
class Population:
    """Balls + DEM rocks + the fines/pending ledgers (see module docstring). SI inside."""
    top_mm: float
    x_min_mm: float
    rho_rock: float                 # kg/m3
    d_ball_m: float
    n_balls: int
    diameter_m: np.ndarray          # per rock
    E0: np.ndarray                  # per rock, current threshold energy (J/kg)
    Eb: np.ndarray                  # per rock, current strength (J/kg)
    charge_kg: float                # rock mass of the feed (constant)
    fines_kg: float = 0.0
    pending_kg: np.ndarray = field(default=None)   # per class

    def __post_init__(self):
        self.diameter_m = np.asarray(self.diameter_m, float)
        self.E0 = np.asarray(self.E0, float)
        self.Eb = np.asarray(self.Eb, float)
        if self.pending_kg is None:
            self.pending_kg = np.zeros(self.n_classes)
        self.pending_kg = np.asarray(self.pending_kg, float)

    # ------------------------------------------------------------------ classes
    @property
    def sieves_mm(self) -> np.ndarray:
        return sqrt2_sieves_mm(self.top_mm, self.x_min_mm)

    @property
    def n_classes(self) -> int:
        return len(self.sieves_mm) - 1

    @property
    def size_class(self) -> np.ndarray:
        return class_of(self.diameter_m * 1e3, self.sieves_mm)

    @property
    def mass_kg(self) -> np.ndarray:
        return sphere_mass(self.diameter_m, self.rho_rock)

    @property
    def n_rocks(self) -> int:
        return len(self.diameter_m)

    def class_mass_kg(self) -> np.ndarray:
        """Rock mass per class in the DEM (kg)."""
        return np.bincount(self.size_class, weights=self.mass_kg, minlength=self.n_classes)[:self.n_classes]

    def class_counts(self) -> np.ndarray:
        return np.bincount(self.size_class, minlength=self.n_classes)[:self.n_classes]

    def top_mass_kg(self) -> float:
        return float(self.class_mass_kg()[0])

    def mass_error(self) -> float:
        """(DEM rocks + pending + fines - charge) / charge."""
        tot = float(self.mass_kg.sum()) + float(self.pending_kg.sum()) + self.fines_kg
        return (tot - self.charge_kg) / self.charge_kg

    # ------------------------------------------------------------------ DEM types
    def species(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(diameters_m descending, counts, per-rock species index) of the distinct rock diameters."""
        uniq, inv, counts = np.unique(-self.diameter_m, return_inverse=True, return_counts=True)
        return -uniq, counts, inv

    def deck_population(self) -> list[tuple[float, int, bool]]:
        """(diameter_m, count, is_ball) per atom type for pygrind.quantities.mill_quantities: balls, then rock
        species largest first (type 2 + species index)."""
        d, n, _ = self.species()
        return [(self.d_ball_m, self.n_balls, True)] + [(float(a), int(b), False) for a, b in zip(d, n)]

    def psd(self) -> dict:
        """Size distribution of the charge: per class DEM count, DEM mass, pending mass; fines (kg);
        mass fraction retained per class and cumulative passing at each sieve (of the charge)."""
        m = self.class_mass_kg()
        held = m + self.pending_kg
        retained = held / self.charge_kg
        passing = 1.0 - np.concatenate(([0.0], np.cumsum(retained)))
        return {"sieves_mm": self.sieves_mm.tolist(), "count": self.class_counts().tolist(),
                "dem_mass_kg": m.tolist(), "pending_kg": self.pending_kg.tolist(), "fines_kg": self.fines_kg,
                "retained_fraction": retained.tolist(), "fines_fraction": self.fines_kg / self.charge_kg,
                "passing_fraction": np.clip(passing, 0.0, 1.0).tolist()}

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        return {"top_mm": self.top_mm, "x_min_mm": self.x_min_mm, "rho_rock": self.rho_rock,
                "d_ball_m": self.d_ball_m, "n_balls": self.n_balls, "charge_kg": self.charge_kg,
                "fines_kg": self.fines_kg, "pending_kg": self.pending_kg.tolist(),
                "diameter_m": self.diameter_m.tolist(), "E0": self.E0.tolist(), "Eb": self.Eb.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Population":
        return cls(**d)

    def copy(self) -> "Population":
        return Population.from_dict(self.to_dict())


def fresh_strength(mat: Material, d_m) -> tuple[np.ndarray, np.ndarray]:
    """Undamaged E_0 = xE0/x (Eq. 2.32) and E_b(x) (constant, Eq. 3.7 or 3.8) at diameters d (m)."""
    x = np.asarray(d_m, float) * 1e3
    return mat.E0(x).astype(float), mat.Eb(x).astype(float)


def feed_population(cfg: MillConfig, mat: Material, x_min_mm: float = X_MIN_MM) -> Population:
    """The single sqrt(2)-class feed of §3.1 (five sizes top * 2^(-0.1 k), 20 % of the mass each)."""
    d = mill_quantities(cfg)
    if not cfg.rock.top_size_mm > x_min_mm * math.sqrt(2):
        raise BreakageParameterError(f"rock.top_size_mm = {cfg.rock.top_size_mm} leaves no size class above "
                                     f"x_min = {x_min_mm} mm; allowed > {x_min_mm * math.sqrt(2):.4g} mm")
    diam = np.repeat(d.rock_sizes, d.rock_counts)
    E0, Eb = fresh_strength(mat, diam)
    charge = float(sphere_mass(diam, d.rho_rock).sum())
    pop = Population(cfg.rock.top_size_mm, x_min_mm, d.rho_rock, d.d_ball, d.n_balls, diam, E0, Eb, charge)
    if np.any(pop.size_class < 0) or np.any(pop.size_class >= pop.n_classes):
        raise BreakageParameterError(f"feed sizes {d.rock_sizes * 1e3} mm fall outside the classes "
                                     f"{pop.sieves_mm} mm (rock.n_sizes = {cfg.rock.n_sizes})")
    return pop


@dataclass
class Regeneration:
    """What one regeneration did (all masses in kg)."""
    n_broken: int
    broken_mass_kg: float
    progeny_kg: np.ndarray           # per class, progeny mass of this regeneration
    new_particles: np.ndarray        # per class, particles created
    fines_added_kg: float
    mass_error: float                # relative, after regeneration

    def to_dict(self) -> dict:
        return {"n_broken": self.n_broken, "broken_mass_kg": self.broken_mass_kg,
                "progeny_kg": self.progeny_kg.tolist(), "new_particles": self.new_particles.tolist(),
                "fines_added_kg": self.fines_added_kg, "mass_error": self.mass_error}


def progeny_split(t10: np.ndarray, parent_class: np.ndarray, parent_mm: np.ndarray, mass_kg: np.ndarray,
                  pop: Population, family: str = "rosin_rammler", method: str = "BII",
                  fines: str = "keep") -> tuple[np.ndarray, float]:
    """Progeny mass per class and fines (kg) of broken rocks (§3.3.2: t10 -> t_n -> BII (or BI)
    cumulative breakage on the sqrt(2) classes, nothing stays in the parent's class).  fines 'keep':
    finer than x_min goes to the finest class, and a broken rock of the finest class stays there
    (returned fines = 0); 'remove': both leave the DEM as fines (module docstring)."""
    check("fines", fines, choice(*FINES_POLICIES), BreakageParameterError)
    keep = fines == "keep"
    out = np.zeros(pop.n_classes)
    lost = 0.0
    last = pop.n_classes - 1
    for t, c, x, m in zip(t10, parent_class, parent_mm, mass_kg):
        if c >= last:
            if keep:
                out[last] += m
            else:
                lost += m
            continue
        pf = progeny_mass_fractions(float(t), int(c), pop.top_mm, parent_mm=float(x), family=family,
                                    x_min_mm=pop.x_min_mm, lump_fines=keep, method=method)
        part = m * pf.fractions
        out[pf.classes] += part
        # fractions (+ fines) sum to 1 up to round-off; give the round-off to the finest class or the fines
        if keep:
            out[last] += m - part.sum()
        else:
            lost += m - part.sum()
    return out, lost


def regenerate(pop: Population, broken: np.ndarray, t10: np.ndarray, mat: Material,
               family: str = "rosin_rammler", method: str = "BII",
               fines: str = "keep") -> tuple[Population, Regeneration]:
    """Replace the broken rocks by their progeny (Fig. 3.5): unbroken rocks keep their size and
    weakened E_0, E_b; per class c the progeny mass plus the class's pending mass becomes
    floor(mass / m_rep,c) new particles of the representative diameter, the remainder stays pending;
    progeny finer than x_min stay in the finest class (fines 'keep') or go to the fines ledger
    ('remove'). Raises MassBalanceError if the ledger does not close."""
    broken = np.asarray(broken, bool)
    if broken.shape != (pop.n_rocks,):
        raise ValueError(f"broken has shape {broken.shape}; expected ({pop.n_rocks},)")
    t10 = np.asarray(t10, float)
    if np.any(~(t10[broken] > 0)) or np.any(t10[broken] > 1):
        raise BreakageParameterError("t10 of a broken rock outside (0, 1]; allowed (0, 1]")
    m = pop.mass_kg
    cls = pop.size_class
    prog, lost = progeny_split(t10[broken], cls[broken], pop.diameter_m[broken] * 1e3, m[broken], pop, family,
                               method, fines)
    rep_m = representative_mm(pop.sieves_mm) * 1e-3
    m_rep = sphere_mass(rep_m, pop.rho_rock)
    total = prog + pop.pending_kg
    n_new = np.floor(total / m_rep).astype(np.int64)
    pending = total - n_new * m_rep
    keep = ~broken
    new_d = np.repeat(rep_m, n_new)
    E0n, Ebn = fresh_strength(mat, new_d)
    out = Population(pop.top_mm, pop.x_min_mm, pop.rho_rock, pop.d_ball_m, pop.n_balls,
                     np.concatenate([pop.diameter_m[keep], new_d]), np.concatenate([pop.E0[keep], E0n]),
                     np.concatenate([pop.Eb[keep], Ebn]), pop.charge_kg, pop.fines_kg + lost, pending)
    err = out.mass_error()
    if not abs(err) <= MASS_TOL:
        raise MassBalanceError(f"regeneration mass balance off by {err:.3e} of the charge; allowed {MASS_TOL:g}")
    return out, Regeneration(int(broken.sum()), float(m[broken].sum()), prog, n_new, lost, err)
