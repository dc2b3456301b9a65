"""Quantities derived from a MillConfig, in SI units (m, kg, s, N, J).

Each function cites the thesis equation it implements (Lee 2022).
Atom types used everywhere in pygrind (deck, parsers, energy, reference DEM):

* type 1            steel balls
* types 2 .. 1+n    rock sizes, largest first (x_k = top * 2^(-0.1 k), §3.1)
* type 2+n          the drum wall (mesh), steel
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import MillConfig
from .contact_law import contact_duration, damping_coefficient, effective_modulus, kn_linear
from .geometry import DrumGeometry

G_ACC = 9.81  # m/s2


def critical_speed_rpm(mill_diameter_m: float, ball_diameter_m: float, g: float = G_ACC) -> float:
    """Eq. (3.1)-(3.2): phi_c = 60/(2 pi) * sqrt(2 g / (D - d)), in rpm."""
    if mill_diameter_m <= ball_diameter_m:
        raise ValueError("mill diameter must exceed ball diameter")
    return 60.0 / (2 * math.pi) * math.sqrt(2 * g / (mill_diameter_m - ball_diameter_m))


def feed_sizes_m(top_size_m: float, n_sizes: int = 5) -> np.ndarray:
    """§3.1: one sqrt(2) class split into sizes top * 2^(-0.1 k), k = 0 .. n-1 (largest first)."""
    return top_size_m * 2.0 ** (-0.1 * np.arange(n_sizes))


def sphere_mass(d_m, rho):
    return rho * math.pi / 6.0 * np.asarray(d_m, float) ** 3


def mill_volume_m3(D_m: float, L_m: float) -> float:
    return math.pi * D_m ** 2 / 4.0 * L_m


def ball_count(J: float, D_m: float, L_m: float, d_m: float, porosity: float = 0.4) -> int:
    """Formal ball filling J = ball-bed volume / mill volume (Austin et al. 1984), bed porosity given.

    N = round(J V (1 - porosity) / (pi d^3 / 6)); J = 0.2 in the 200 x 160 mm mill gives 70 balls.
    """
    return int(round(J * mill_volume_m3(D_m, L_m) * (1 - porosity) / (math.pi / 6 * d_m ** 3)))


def rock_mass_kg(U: float, J: float, D_m: float, L_m: float, rho: float,
                 ball_porosity: float = 0.4, powder_porosity: float = 0.4) -> float:
    """Formal powder filling U = powder-bed volume / void volume of the ball bed.

    mass = U * (J V ball_porosity) * (1 - powder_porosity) * rho.
    """
    return U * J * mill_volume_m3(D_m, L_m) * ball_porosity * (1 - powder_porosity) * rho


def rock_counts(total_mass_kg: float, sizes_m: np.ndarray, rho: float) -> np.ndarray:
    """Equal mass per size (20 % each for five sizes, §3.1); counts rounded, at least 1."""
    per = total_mass_kg / len(sizes_m)
    return np.maximum(1, np.round(per / sphere_mass(sizes_m, rho))).astype(int)


@dataclass
class ContactTable:
    """Per atom-type-pair linear spring-dashpot constants (SI). Index [i-1, j-1] for types i, j.

    The wall type has infinite mass and infinite radius: m* = m_particle, R* = R_particle.
    """
    n_types: int
    kn: np.ndarray
    kt: np.ndarray
    cn: np.ndarray       # absolute normal damping coefficient C_n (N s/m), Eq. 2.44
    ct: np.ndarray       # absolute tangential damping coefficient (N s/m)
    m_star: np.ndarray   # reduced mass (kg), Eq. 2.46
    r_star: np.ndarray   # reduced radius (m), Eq. 2.43
    e_star: np.ndarray   # effective modulus (Pa), Eq. 2.42
    restitution: np.ndarray
    friction: np.ndarray
    rolling_friction: np.ndarray
    duration: np.ndarray  # undamped contact duration (s), Eq. 3.3


@dataclass
class MillQuantities:
    """Everything the deck, the runner and the analysis need, in SI."""
    D: float
    L: float
    d_ball: float
    rho_ball: float
    rho_rock: float
    n_balls: int
    rock_sizes: np.ndarray
    rock_counts: np.ndarray
    rock_mass_total: float
    critical_rpm: float
    rpm: float
    omega: float            # rad/s
    period: float           # s per revolution
    contacts: ContactTable
    dt: float
    type_ball: int = 1
    type_wall: int = 0
    rock_types: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    #: the drum and lifter geometry of the condition, built once here and passed down (mesh, deck, results)
    geometry: DrumGeometry | None = None

    @property
    def n_rocks(self) -> int:
        return int(self.rock_counts.sum())

    @property
    def ball_mass(self) -> float:
        return float(sphere_mass(self.d_ball, self.rho_ball))

    @property
    def rock_masses(self) -> np.ndarray:
        return sphere_mass(self.rock_sizes, self.rho_rock)

    def type_diameter(self) -> np.ndarray:
        """Diameter (m) per particle type 1..n_types-1 (wall excluded)."""
        return np.concatenate([[self.d_ball], self.rock_sizes])

    def type_mass(self) -> np.ndarray:
        return np.concatenate([[self.ball_mass], self.rock_masses])


def contact_table(cfg: MillConfig, rock_sizes_m=None, ball_diameter_m: float | None = None) -> ContactTable:
    """Eq. (2.41)-(2.46) per type pair; ball/rock/wall types as in the module docstring.

    rock_sizes_m (one diameter per rock type, m) and ball_diameter_m override the feed split and
    the configured ball size (a regenerated population, pygrind.grind); None keeps the config's."""
    b, r, c = cfg.balls, cfg.rock, cfg.contact
    sizes = feed_sizes_m(r.top_size_mm * 1e-3, r.n_sizes) if rock_sizes_m is None else \
        np.asarray(rock_sizes_m, float)
    d_ball = b.diameter_mm * 1e-3 if ball_diameter_m is None else float(ball_diameter_m)
    diam = np.concatenate([[d_ball], sizes])
    rho = np.concatenate([[b.density_g_cm3 * 1e3], np.full(len(sizes), r.density_g_cm3 * 1e3)])
    mass = sphere_mass(diam, rho)
    E = np.concatenate([[b.youngs_modulus_MPa * 1e6], np.full(len(sizes), r.youngs_modulus_MPa * 1e6), [
        b.youngs_modulus_MPa * 1e6]])
    nu = np.concatenate([[b.poisson], np.full(len(sizes), r.poisson), [b.poisson]])
    steel = np.zeros(len(diam) + 1, bool)
    steel[0] = steel[-1] = True
    n = len(diam) + 1
    shape = (n, n)
    out = {k: np.zeros(shape) for k in ("kn", "kt", "cn", "ct", "m_star", "r_star", "e_star", "restitution",
                                        "duration")}
    for i in range(n):
        for j in range(n):
            wall_i, wall_j = i == n - 1, j == n - 1
            if wall_i and wall_j:
                # wall-wall never touches; fill with steel-steel so LIGGGHTS gets finite numbers
                ms, rs = mass[0], diam[0] / 2
            elif wall_i or wall_j:
                p = j if wall_i else i
                ms, rs = mass[p], diam[p] / 2
            else:
                ms = mass[i] * mass[j] / (mass[i] + mass[j])
                ri, rj = diam[i] / 2, diam[j] / 2
                rs = ri * rj / (ri + rj)
            es = effective_modulus(E[i], nu[i], E[j], nu[j])
            if steel[i] and steel[j]:
                e = c.restitution_steel_steel
            elif steel[i] or steel[j]:
                e = c.restitution_rock_steel
            else:
                e = c.restitution_rock_rock
            kn = kn_linear(es, rs)
            cn = damping_coefficient(ms, kn, e)
            out["kn"][i, j], out["cn"][i, j] = kn, cn
            out["kt"][i, j] = c.kt_over_kn * kn
            out["ct"][i, j] = c.ct_over_cn * cn
            out["m_star"][i, j], out["r_star"][i, j], out["e_star"][i, j] = ms, rs, es
            out["restitution"][i, j] = e
            out["duration"][i, j] = contact_duration(ms, kn)
    return ContactTable(n_types=n, friction=np.full(shape, c.friction),
                        rolling_friction=np.full(shape, c.rolling_friction), **out)


def time_step(table: ContactTable, fraction: float = 1.0 / 30.0) -> float:
    """§3.2: dt = fraction (1/30) of the shortest contact duration of any pair, Eq. (3.3)."""
    d = table.duration[:-1, :].min()  # every row that involves a particle (wall-wall excluded)
    return float(fraction * d)


def check_population(population) -> list[tuple[float, int, bool]]:
    """Validate an explicit particle population: one (diameter_m, count, is_ball) per atom type.

    The first entry must be the balls (type 1), every other entry a rock type (types 2.., any order
    the caller chose, usually largest first); diameters > 0, counts >= 1 (drop empty types)."""
    pop = [(float(d), int(n), bool(b)) for d, n, b in population]
    if len(pop) < 2:
        raise ValueError(f"population has {len(pop)} entries; allowed >= 2 (balls first, then rock types)")
    for k, (d, n, b) in enumerate(pop):
        if b != (k == 0):
            raise ValueError(f"population[{k}].is_ball = {b}; allowed: True for entry 0 only (type 1 = balls)")
        if not (d > 0 and math.isfinite(d)):
            raise ValueError(f"population[{k}].diameter_m = {d!r}; allowed (0, inf) m")
        if n < 1:
            raise ValueError(f"population[{k}].count = {n}; allowed >= 1 (leave empty types out)")
    return pop


def default_population(cfg: MillConfig) -> list[tuple[float, int, bool]]:
    """The configured charge as (diameter_m, count, is_ball) per atom type: balls from J, then the
    feed sizes (§3.1) with equal masses from U."""
    m, b, r, p = cfg.mill, cfg.balls, cfg.rock, cfg.packing
    D, L, d = m.diameter_mm * 1e-3, m.length_mm * 1e-3, b.diameter_mm * 1e-3
    rho_r = r.density_g_cm3 * 1e3
    sizes = feed_sizes_m(r.top_size_mm * 1e-3, r.n_sizes)
    mass_r = rock_mass_kg(r.filling_U, b.filling_J, D, L, rho_r, p.ball_bed_porosity, p.powder_bed_porosity)
    counts = rock_counts(mass_r, sizes, rho_r)
    return [(d, ball_count(b.filling_J, D, L, d, p.ball_bed_porosity), True)] + \
        [(float(x), int(n), False) for x, n in zip(sizes, counts)]


def mill_quantities(cfg: MillConfig, population=None) -> MillQuantities:
    """SI quantities of a condition. population (optional): list of (diameter_m, count, is_ball) per
    atom type (see check_population) overriding the ball count and the feed split, so that each
    size class of a regenerated charge is its own atom type with exact per-pair constants."""
    pop = default_population(cfg) if population is None else check_population(population)
    m, b, r = cfg.mill, cfg.balls, cfg.rock
    D, L = m.diameter_mm * 1e-3, m.length_mm * 1e-3
    d_ball, n_balls = pop[0][0], pop[0][1]
    rho_b, rho_r = b.density_g_cm3 * 1e3, r.density_g_cm3 * 1e3
    sizes = np.array([p[0] for p in pop[1:]], float)
    counts = np.array([p[1] for p in pop[1:]], int)
    crit = critical_speed_rpm(D, d_ball)
    rpm = m.speed_fraction * crit
    table = contact_table(cfg, rock_sizes_m=sizes, ball_diameter_m=d_ball)
    return MillQuantities(D=D, L=L, d_ball=d_ball, rho_ball=rho_b, rho_rock=rho_r, n_balls=n_balls,
                   rock_sizes=sizes, rock_counts=counts,
                   rock_mass_total=float((counts * sphere_mass(sizes, rho_r)).sum()),
                   critical_rpm=crit, rpm=rpm, omega=rpm * 2 * math.pi / 60, period=60.0 / rpm,
                   contacts=table, dt=time_step(table, cfg.sim.dt_fraction),
                   type_ball=1, type_wall=table.n_types, rock_types=np.arange(2, 2 + len(sizes)),
                   geometry=DrumGeometry.from_config(cfg))
