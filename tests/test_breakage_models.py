"""Breakage models: probability (Eq. 3.5, 3.7, 3.8), Tavares-King damage (3.10-3.12), progeny (3.13, t_n)."""
import math

import numpy as np
import pytest

from pygrind.breakage.params import BreakageParameterError, Material
from pygrind.breakage.probability import (breakage_probability, fracture_energy, strength_power,
                                          strength_tavares, threshold_energy)
from pygrind.breakage.progeny import (BETA_PARAMS, TN_SIZES, progeny_mass_fractions, sqrt2_sieves_mm,
                                      t10_from_energy, tn_beta, tn_family, tn_rosin_rammler)
from pygrind.breakage.weakening import damage, damage_from_energy, damage_residual, weaken
from pygrind.errors import UserError


# ---------------------------------------------------------------- probability
def test_probability_threshold_and_value():
    E0 = threshold_energy(2.0, 6.675)                      # J*mm/kg / mm
    assert E0 == pytest.approx(2.0 / 6.675)
    E = np.array([0.0, E0, E0 + 8.1, E0 + 1e-3, 100.0])
    P = breakage_probability(E, E0, 8.1)
    assert P[0] == 0 and P[1] == 0                          # at or below the threshold: no breakage
    assert P[2] == pytest.approx(1 - math.exp(-1))          # (E - E0) = E_b -> 63 %
    assert P[3] == pytest.approx(1e-3 / 8.1, rel=1e-3)      # linear for small effective energy
    assert np.all(np.diff(np.sort(P)) >= 0) and P[4] < 1
    # P_B reaches p at the fracture energy
    Ef = fracture_energy(8.1, 0.99)
    assert breakage_probability(E0 + Ef, E0, 8.1) == pytest.approx(0.99, abs=1e-12)
    # a fully damaged particle (E_b = 0) breaks on any effective collision
    assert breakage_probability(1.0, 0.5, 0.0) == 1.0


def test_strength_models():
    assert strength_tavares(50.0, 3.0, 50.0, 0.6) == pytest.approx(6.0)        # x = x0f: twice E_inf
    assert strength_tavares(1e12, 3.0, 50.0, 0.6) == pytest.approx(3.0, rel=1e-5)  # coarse limit
    x = np.array([2.0, 4.0, 8.0])
    Eb = strength_power(x, 8.1, 0.5)
    assert np.allclose(np.log(Eb[1:] / Eb[:-1]) / np.log(2), -0.5)          # slope -q_E
    m = Material(strength="size", Einf_J_per_kg=3.0, x0f_mm=50.0, chi=0.6)
    assert m.Eb(50.0) == pytest.approx(6.0)
    assert Material().Eb(5.0) == pytest.approx(8.1)


@pytest.mark.parametrize("kw,field", [
    (dict(Eb_J_per_kg=0.0), "Eb_J_per_kg"), (dict(Eb_J_per_kg=-2.0), "Eb_J_per_kg"),
    (dict(M=0.0), "M"), (dict(M=1.5), "M"), (dict(gamma_D=-1.0), "gamma_D"), (dict(gamma_D=0.0), "gamma_D"),
    (dict(strength="size", Einf_J_per_kg=0.0), "Einf_J_per_kg"), (dict(xE0_Jmm_per_kg=-1.0), "xE0_Jmm_per_kg"),
    (dict(strength="bogus"), "strength"), (dict(p_fracture=1.0), "p_fracture"),
])
def test_impossible_parameters(kw, field):
    with pytest.raises(BreakageParameterError) as e:
        Material(**kw)
    msg = str(e.value)
    assert field in msg and "allowed" in msg
    assert isinstance(e.value, UserError)


def test_function_level_errors():
    with pytest.raises(BreakageParameterError, match="Eb_J_per_kg"):
        breakage_probability(1.0, 0.1, -1.0)
    with pytest.raises(BreakageParameterError, match="M = 1.2"):
        t10_from_energy(1.0, 0.1, 8.1, M=1.2)
    with pytest.raises(BreakageParameterError, match="gamma_D"):
        damage(0.5, -2.0)
    with pytest.raises(BreakageParameterError, match="x_mm"):
        threshold_energy(2.0, 0.0)


# ---------------------------------------------------------------- Tavares-King damage
@pytest.mark.parametrize("gamma", [0.3, 1.0, 2.0, 5.0, 20.0])
def test_damage_solves_eq_3_10(gamma):
    r = np.concatenate([np.logspace(-8, -1e-6, 400), np.linspace(0.5, 1 - 1e-9, 200)])
    D = damage(r, gamma)
    assert np.all((D >= 0) & (D <= 1))
    assert np.max(np.abs(damage_residual(D, r, gamma))) < 1e-10
    assert np.all(np.diff(D[:400]) >= 0)                   # more energy, more damage
    # general (array gamma) path agrees with the tabulated scalar path
    assert np.allclose(damage(r, np.full_like(r, gamma)), D, atol=1e-12)


def test_damage_limits_and_weaken():
    assert damage(0.0, 2.0) == 0.0 and damage(1.0, 2.0) == 1.0 and damage(3.0, 2.0) == 1.0
    # the larger gamma_D, the less damage below the fracture energy (Fig. 3.11a)
    assert damage(0.5, 1.0) > damage(0.5, 2.0) > damage(0.5, 8.0)
    # small-r expansion of Eq. (3.10): D ~ (2g r / (2g + 5))^(2g/5)
    g, r = 2.0, 1e-6
    assert damage(r, g) == pytest.approx((2 * g * r / (2 * g + 5)) ** (2 * g / 5), rel=1e-5)
    # damage from energy uses the fracture energy at 99 %: E_eff = E_f -> r = 1 -> D = 1
    Ef = fracture_energy(8.1, 0.99)
    assert damage_from_energy(Ef, 8.1, 2.0) == 1.0
    assert damage_from_energy(0.5 * Ef, 8.1, 2.0) == pytest.approx(damage(0.5, 2.0))
    Eb, E0 = weaken(8.1, 0.3, 0.25)
    assert Eb == pytest.approx(8.1 * 0.75) and E0 == pytest.approx(0.3 * 0.75)


# ---------------------------------------------------------------- progeny
def test_t10_rises_with_energy_to_M():
    E = np.linspace(0.0, 200.0, 400)
    t10 = t10_from_energy(E, 0.3, 8.1, M=0.4)
    assert np.all(t10 >= 0) and np.all(np.diff(t10) >= 0) and t10[-1] == pytest.approx(0.4)
    assert t10[0] == 0.0
    # same energy dependence as P_B (Eq. 3.13 vs Eq. 3.5)
    assert np.allclose(t10, 0.4 * breakage_probability(E, 0.3, 8.1))


def test_tn_families():
    t10 = np.linspace(0.01, 0.9, 50)
    tn = tn_family(t10, "rosin_rammler")
    i10 = TN_SIZES.index(10.0)
    assert np.allclose(tn[:, i10], t10)                    # t10 reproduces itself
    assert np.all(np.diff(tn, axis=1) < 0)                 # finer sieve (larger n), less passing
    assert np.all(np.diff(tn, axis=0) > 0)                 # more energy (t10), more passing
    assert np.all((tn > 0) & (tn < 1))
    assert tn_rosin_rammler(0.0, 2) == 0 and tn_rosin_rammler(1.0, 2) == pytest.approx(1.0)
    # documented default shape at t10 = 0.2
    t = tn_family(0.2, "rosin_rammler")
    assert 0.5 < t[0] < 0.65 and 0.04 < t[-1] < 0.08
    # King's incomplete-beta family with a_n = 1 is the RR family exactly (I_t(1, b) = 1 - (1-t)^b)
    assert np.allclose(tn_family(t10, "beta"), tn, atol=1e-12)
    # other (a_n, b_n) give a different curve, still through (0, 0) and (1, 1)
    p = dict(BETA_PARAMS)
    p[2.0] = (0.6, 2.0)
    y = tn_beta(t10, 2.0, p)
    assert not np.allclose(y, tn[:, 0]) and tn_beta(0.0, 2.0, p) == 0 and tn_beta(1.0, 2.0, p) == 1
    with pytest.raises(BreakageParameterError, match="family"):
        tn_family(0.2, "nope")


def test_sieves_and_progeny_fractions():
    s = sqrt2_sieves_mm(6.675)
    assert s[0] == 6.675 and s[-1] == 1.72 and np.all(np.diff(s) < 0)
    assert np.allclose(s[1:-1] / s[:-2], 2 ** -0.5)
    for cls in (0, 1, 2):
        for t10 in (0.05, 0.2, 0.5):
            pf = progeny_mass_fractions(t10, cls, 6.675)
            assert pf.classes[0] == cls + 1                  # nothing in the parent's class
            assert pf.fractions.sum() == pytest.approx(1.0)  # mass conserved (fines lumped)
            assert np.all(pf.fractions >= 0)
            nl = progeny_mass_fractions(t10, cls, 6.675, lump_fines=False)
            assert nl.fractions.sum() + nl.fines == pytest.approx(1.0) and nl.fines > 0
    # more energetic breakage -> finer progeny (more mass in the finest class)
    a = progeny_mass_fractions(0.1, 0, 6.675).fractions
    b = progeny_mass_fractions(0.5, 0, 6.675).fractions
    assert b[-1] > a[-1] and b[0] < a[0]
    with pytest.raises(BreakageParameterError, match="parent_class"):
        progeny_mass_fractions(0.2, 3, 6.675)               # finest class cannot break into classes


def _bii_reference(t10, parent_class, top_mm):
    """Independent BII (§3.3.2 via Eq. 2.7): the t_n points of the Rosin-Rammler family, a PCHIP
    through them in ln(size), B_i = ln(1 - P(x_i)) / ln(1 - P(x_{j+1})) at the sieves below the
    parent, b_i = B_i - B_{i+1}; returns (fractions on the classes below the parent, fines)."""
    from scipy.interpolate import PchipInterpolator
    ns = np.array([2.0, 4.0, 10.0, 25.0, 50.0, 75.0])
    tn = 1.0 - (1.0 - t10) ** ((9.0 / (ns - 1.0)) ** 0.62)
    sieves = [top_mm]
    while sieves[-1] / 2 ** 0.5 > 1.72 * (1 + 1e-12):
        sieves.append(sieves[-1] / 2 ** 0.5)
    sieves = np.array(sieves + ([1.72] if sieves[-1] > 1.72 * (1 + 1e-9) else []))
    x = sieves[parent_class]
    spl = PchipInterpolator(np.log(np.r_[x / ns[::-1], x]), np.r_[tn[::-1], 1.0])
    P = spl(np.log(sieves[parent_class + 1:]))
    B = np.log(1.0 - P) / np.log(1.0 - P[0])
    return -np.diff(B), B[-1]


@pytest.mark.parametrize("t10,cls,top", [(0.2, 0, 6.675), (0.05, 0, 6.675), (0.5, 1, 6.675), (0.3, 0, 9.44),
                                         (0.8, 2, 9.44)])
def test_progeny_bii_against_independent_computation(t10, cls, top):
    frac, below = _bii_reference(t10, cls, top)
    pf = progeny_mass_fractions(t10, cls, top, lump_fines=False)            # BII is the default
    assert np.max(np.abs(pf.fractions - frac)) < 1e-12 and abs(pf.fines - below) < 1e-12
    lumped = progeny_mass_fractions(t10, cls, top)                          # fines kept in the last class
    assert np.max(np.abs(lumped.fractions[:-1] - frac[:-1])) < 1e-12
    assert lumped.fractions[-1] == pytest.approx(frac[-1] + below, abs=1e-12) and lumped.fines == 0.0


def test_progeny_bii_and_bi_differ_as_the_thesis_reading_says():
    bii = progeny_mass_fractions(0.2, 0, 6.675, lump_fines=False)
    bi = progeny_mass_fractions(0.2, 0, 6.675, lump_fines=False, method="BI")
    assert np.allclose(bii.fractions, [0.395, 0.187, 0.104], atol=5e-4) and bii.fines == pytest.approx(0.314, abs=5e-4)
    assert np.allclose(bi.fractions, [0.238, 0.170, 0.116], atol=5e-4) and bi.fines == pytest.approx(0.477, abs=5e-4)
    # t10 = 1 (everything passes the lower sieves): all mass goes to the finest class, none is lost
    full = progeny_mass_fractions(1.0, 0, 6.675)
    assert full.fractions.sum() == pytest.approx(1.0, abs=1e-12) and np.all(np.isfinite(full.fractions))
    with pytest.raises(BreakageParameterError, match="progeny method"):
        progeny_mass_fractions(0.2, 0, 6.675, method="BIII")


@pytest.mark.parametrize("field,value", [("chi", 0.0), ("chi", -0.5), ("x0f_mm", 0.0), ("x0f_mm", -1.0)])
def test_size_strength_parameters_must_be_positive(field, value):
    with pytest.raises(BreakageParameterError, match=field):
        Material(strength="size", **{field: value})
