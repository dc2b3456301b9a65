"""Force law of the reference DEM against hand-computed contacts (Eqs. 2.39-2.40, 2.49) and drum geometry."""
import math

import numpy as np
import pytest

from pygrind.config import MillConfig
from pygrind.geometry import DrumGeometry
from pygrind.refdem.contact import (cross3, cross_rows, dot_rows, normal_force, relative_velocity,
                                    relative_velocity_rows, rolling_torque_cdt, rolling_torque_rows,
                                    tangential_force, tangential_force_rows)
from pygrind.refdem.walls import CAP0, CAP1, LIFTER0, SHELL, AnalyticDrum, shell_facet_deviation_m


def a1(*v):
    return np.array([v], float)


def test_normal_force_spring_plus_dashpot():
    # kn delta - cn vn: 1000 N/m * 1 mm + 2 N s/m * 0.5 m/s approaching = 1 + 1 N
    assert normal_force(np.array([1000.0]), np.array([2.0]), np.array([1e-3]), np.array([-0.5]))[0] == \
        pytest.approx(2.0, rel=1e-14)
    # separating fast at small overlap: attractive (limitForce off, as in the deck)
    assert normal_force(np.array([1000.0]), np.array([2.0]), np.array([1e-4]), np.array([0.5]))[0] == \
        pytest.approx(0.1 - 1.0, rel=1e-14)


def test_relative_velocity_includes_rotation_at_contact_point():
    # i at +x of j; contact point of i at -cr_i en; w_i = 2 z_hat gives it -0.02 y_hat
    en = a1(1, 0, 0)
    vn, vt = relative_velocity(a1(-0.3, 1, 0), a1(0, 0, 0), a1(0, 0, 2), a1(0, 0, 0), np.array([0.01]),
                               np.array([0.0]), en)
    assert vn[0] == pytest.approx(-0.3)
    np.testing.assert_allclose(vt[0], [0, 0.98, 0], atol=1e-15)
    # partner's spin adds the same way: contact point of j at +cr_j en moves with w_j x (cr_j en)
    vn, vt = relative_velocity(a1(0, 0, 0), a1(0, 0, 0), a1(0, 0, 0), a1(0, 0, 3), np.array([0.0]),
                               np.array([0.01]), en)
    np.testing.assert_allclose(vt[0], [0, -0.03, 0], atol=1e-15)


def test_tangential_sticking_spring_plus_viscous():
    ft, s, slide = tangential_force(a1(0, 0, 0), a1(0, 1, 0), a1(1, 0, 0), 1e-3, np.array([100.0]),
                                    np.array([0.5]), np.array([0.5]), np.array([10.0]))
    np.testing.assert_allclose(s[0], [0, 1e-3, 0])
    np.testing.assert_allclose(ft[0], [0, -0.1 - 0.5, 0])     # -kt s - ct vt
    assert not slide[0]


def test_tangential_sliding_caps_at_mu_fn_and_rescales_history():
    ft, s, slide = tangential_force(a1(0, 0.2, 0), a1(0, 0, 0), a1(1, 0, 0), 1e-3, np.array([100.0]),
                                    np.array([0.5]), np.array([0.5]), np.array([10.0]))
    assert slide[0]
    np.testing.assert_allclose(ft[0], [0, -5.0, 0])            # mu |Fn|, no viscous part
    np.testing.assert_allclose(s[0], [0, 0.05, 0])             # s = -F_t / kt
    # attractive normal force: the cap uses |Fn|
    ft, _, _ = tangential_force(a1(0, 0.2, 0), a1(0, 0, 0), a1(1, 0, 0), 1e-3, np.array([100.0]),
                                np.array([0.5]), np.array([0.5]), np.array([-4.0]))
    np.testing.assert_allclose(ft[0], [0, -2.0, 0])


def test_shear_history_is_projected_on_tangent_plane():
    en = a1(0, 0, 1)
    _, s, _ = tangential_force(a1(1e-4, 0, 3e-4), a1(0, 0, 0), en, 1e-3, np.array([100.0]), np.array([0.0]),
                               np.array([0.5]), np.array([10.0]))
    np.testing.assert_allclose(s[0], [1e-4, 0, 0], atol=1e-18)


def test_rolling_torque_constant_directional_without_torsion():
    en = a1(1, 0, 0)
    m = rolling_torque_cdt(a1(0, 0, 3.0), en, np.array([0.02]), np.array([1e4]), np.array([1e-4]),
                           np.array([5e-3]))
    # -mu_r R* kn delta w/|w| = -0.02 * 5e-3 * 1 N
    np.testing.assert_allclose(m[0], [0, 0, -1e-4], rtol=1e-13)
    # independent of |w| (constant torque) and zero for pure torsion about en
    m2 = rolling_torque_cdt(a1(0, 0, 300.0), en, np.array([0.02]), np.array([1e4]), np.array([1e-4]),
                            np.array([5e-3]))
    np.testing.assert_allclose(m2, m, rtol=1e-13)
    mt = rolling_torque_cdt(a1(5.0, 0, 0), en, np.array([0.02]), np.array([1e4]), np.array([1e-4]),
                            np.array([5e-3]))
    np.testing.assert_allclose(mt, 0, atol=1e-20)
    assert np.all(rolling_torque_cdt(a1(0, 0, 0), en, np.array([0.02]), np.array([1e4]), np.array([1e-4]),
                                     np.array([5e-3])) == 0)


def test_component_major_law_equals_the_row_per_contact_law():
    """The integrator's (3, m) versions give what pygrind.contact_law gives for (m, 3) rows."""
    rng = np.random.default_rng(11)
    m = 500
    vi, vj, wi, wj, sh = (rng.standard_normal((m, 3)) for _ in range(5))
    en = rng.standard_normal((m, 3))
    en /= np.linalg.norm(en, axis=1)[:, None]
    wi[:5] = 0.0                                   # no spin: no rolling torque
    cr_i, cr_j, kt, ct, mu, kn, mu_r, delta, r_star = (rng.uniform(0.1, 1.0, m) for _ in range(9))
    fn = rng.uniform(-1.0, 3.0, m)                 # some rows slide, some stick
    T = lambda a: np.ascontiguousarray(a.T)
    tight = dict(rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(dot_rows(T(vi), T(en)), np.einsum("ij,ij->i", vi, en), **tight)
    np.testing.assert_allclose(cross_rows(T(vi), T(en)).T, cross3(vi, en), **tight)
    vn, vt = relative_velocity(vi, vj, wi, wj, cr_i, cr_j, en)
    vn_r, vt_r = relative_velocity_rows(T(vi), T(vj), T(wi), T(wj), cr_i, cr_j, T(en))
    np.testing.assert_allclose(vn_r, vn, **tight)
    np.testing.assert_allclose(vt_r.T, vt, **tight)
    ft, s, slide = tangential_force(sh, vt, en, 1e-3, kt, ct, mu, fn)
    ft_r, s_r, slide_r = tangential_force_rows(T(sh), T(vt), T(en), 1e-3, kt, ct, mu, fn)
    assert 0 < slide.sum() < m and np.array_equal(slide_r, slide)
    np.testing.assert_allclose(ft_r.T, ft, **tight)
    np.testing.assert_allclose(s_r.T, s, **tight)
    mr = rolling_torque_cdt(wi - wj, en, mu_r, kn, delta, r_star)
    np.testing.assert_allclose(rolling_torque_rows(T(wi - wj), T(en), mu_r, kn, delta, r_star).T, mr, **tight)


def test_drum_contacts_of_a_subset_are_those_of_all_particles_in_key_order():
    g = DrumGeometry.from_config(MillConfig())
    drum = AnalyticDrum(g)
    rng = np.random.default_rng(5)
    n = 3000
    ang, rho = rng.uniform(-np.pi, np.pi, n), rng.uniform(0.0, 0.1, n)
    x = np.c_[rho * np.cos(ang), rng.uniform(0.0, 0.16, n), rho * np.sin(ang)]
    r = rng.uniform(0.002, 0.0127, n)
    x[0] = [0.0, 0.001, 0.0]                       # on the axis, touching the cap y = 0
    drum.set_max_radius(r.max())
    every = drum.contacts(x, r, 0.7, 1.5)
    key = every.pid * drum.n_elem + every.elem
    assert np.all(np.diff(key) > 0) and (0, CAP0) in set(zip(every.pid, every.elem))
    sub = np.sort(rng.choice(n, 1000, replace=False))
    part = drum.contacts(x, r, 0.7, 1.5, subset=sub)
    keep = np.isin(every.pid, sub)
    np.testing.assert_array_equal(part.pid, every.pid[keep])
    np.testing.assert_array_equal(part.elem, every.elem[keep])
    for f in ("delta", "en", "point", "v_wall"):
        np.testing.assert_array_equal(getattr(part, f), getattr(every, f)[keep])
    np.testing.assert_allclose(np.linalg.norm(every.en, axis=1), 1.0, rtol=1e-12)


def test_drum_shell_caps_and_lifter_contacts():
    cfg = MillConfig()
    g = DrumGeometry.from_config(cfg)
    drum = AnalyticDrum(g)
    R, L, r = g.radius_m, g.length_m, 0.005
    a = math.radians(22.5)          # between lifters at 0 and 45 deg
    x = np.array([[(R - r + 1e-4) * math.cos(a), 0.08, (R - r + 1e-4) * math.sin(a)],   # shell, 0.1 mm
                  [0.0, r - 2e-4, 0.0],                                                 # cap y = 0
                  [0.0, L - r + 3e-4, 0.0]])                                            # cap y = L
    # a sphere on the top face of lifter 0 (at angle 0, top chord at x = r_top) from the inside
    rt = g.base_distance_m - g.lifter_height_m
    x = np.vstack([x, [rt - r + 5e-5, 0.08, 0.0]])
    wc = drum.contacts(x, np.full(4, r), 0.0, 0.0)
    got = {(int(p), int(e)): (d, n) for p, e, d, n in zip(wc.pid, wc.elem, wc.delta, wc.en)}
    assert set(got) == {(0, SHELL), (1, CAP0), (2, CAP1), (3, LIFTER0)}
    assert got[(0, SHELL)][0] == pytest.approx(1e-4, rel=1e-9)
    np.testing.assert_allclose(got[(0, SHELL)][1], [-math.cos(a), 0, -math.sin(a)], atol=1e-12)
    assert got[(1, CAP0)][0] == pytest.approx(2e-4, rel=1e-9)
    assert got[(2, CAP1)][0] == pytest.approx(3e-4, rel=1e-9)
    assert got[(3, LIFTER0)][0] == pytest.approx(5e-5, rel=1e-6)
    np.testing.assert_allclose(got[(3, LIFTER0)][1], [-1, 0, 0], atol=1e-12)
    # rotating the drum by 90 deg moves lifter 0 to the top: the same sphere no longer touches it,
    # while one at the top (x = 0, z = rt - r) does; the wall velocity there is omega x (-omega z, 0, omega x)
    wc = drum.contacts(np.array([[0.0, 0.08, rt - r + 5e-5]]), np.array([r]), math.pi / 2, 2.0)
    assert list(wc.elem) == [LIFTER0]
    np.testing.assert_allclose(wc.v_wall[0], [-2.0 * rt, 0, 0], rtol=1e-12)


def test_shell_facet_deviation_base_case():
    # 8 mm edges on R = 100 mm: n = ceil(2 pi 100 / 8) = 79 facets, R (1 - cos(pi/79)) = 0.079 mm
    assert shell_facet_deviation_m(0.1, 0.008) == pytest.approx(0.1 * (1 - math.cos(math.pi / 79)))
    assert shell_facet_deviation_m(0.1, 0.008) < 1e-4


def test_vectorised_lifter_corners_match_geometry():
    g = DrumGeometry.from_config(MillConfig())
    drum = AnalyticDrum(g)
    for rot in (0.0, 0.3, -2.0):
        np.testing.assert_allclose(drum.lifter_polygons(rot), g.lifter_polygons(rot), atol=1e-15)
