import math
import tomllib

import pytest

from pygrind.config import ConfigError, MillConfig, changed_fields, dump_toml, from_dict, load_config
from pygrind.quantities import (ball_count, contact_duration, critical_speed_rpm, damping_coefficient,
                                effective_modulus, feed_sizes_m, kn_linear, mill_quantities, rock_mass_kg)


def test_defaults_are_thesis_tables_3_1_and_3_2():
    c = MillConfig()
    assert (c.mill.diameter_mm, c.mill.length_mm, c.mill.n_lifters, c.mill.lifter_height_mm) == (200, 160, 8, 12)
    assert c.mill.speed_fraction == 0.7 and c.mill.lifter_half_angle_deg == 1.8 and c.mill.lifter_top_ratio == 0.8
    assert (c.balls.diameter_mm, c.balls.filling_J, c.rock.filling_U) == (25.4, 0.2, 0.5)
    k = c.contact
    assert (k.restitution_rock_rock, k.restitution_rock_steel, k.restitution_steel_steel) == (0.3, 0.5, 0.8)
    assert (k.friction, k.rolling_friction) == (0.5, 0.02)
    assert (c.rock.poisson, c.balls.poisson) == (0.2, 0.2)
    assert (c.rock.youngs_modulus_MPa, c.balls.youngs_modulus_MPa) == (500, 2000)
    assert (c.rock.density_g_cm3, c.balls.density_g_cm3) == (3.5, 7.8)
    assert c.rock.top_size_mm == 6.675 and c.rock.n_sizes == 5
    assert c.sim.stabilization_time_s == 5.0


def test_critical_speed_eq_3_2():
    # 42.2 / sqrt(D - d) with D - d in m
    assert critical_speed_rpm(0.2, 0.0254) == pytest.approx(42.3 / math.sqrt(0.2 - 0.0254), rel=3e-3)
    assert critical_speed_rpm(0.2, 0.0254) == pytest.approx(101.2, abs=0.3)


def test_seventy_balls_at_J_0_2():
    assert ball_count(0.2, 0.2, 0.16, 0.0254, 0.4) == 70
    assert mill_quantities(MillConfig()).n_balls == 70
    assert ball_count(0.4, 0.2, 0.16, 0.0254, 0.4) == 141


def test_feed_split_and_rock_mass():
    s = feed_sizes_m(6.675e-3, 5)
    assert s[0] == pytest.approx(6.675e-3) and s[-1] == pytest.approx(6.675e-3 * 2 ** -0.4)
    assert s.min() > 6.675e-3 / math.sqrt(2)  # stays inside the sqrt(2) class
    d = mill_quantities(MillConfig())
    m = d.rock_masses * d.rock_counts
    assert m / m.sum() == pytest.approx([0.2] * 5, abs=0.01)  # 20 % by mass each
    assert d.rock_mass_total == pytest.approx(rock_mass_kg(0.5, 0.2, 0.2, 0.16, 3500), rel=0.01)
    assert 500 <= d.n_rocks <= 10000  # thesis: 500-10 000 rocks


def test_contact_law_eq_2_41_to_2_46_per_pair():
    c = MillConfig()
    d = mill_quantities(c)
    t = d.contacts
    r = d.rock_sizes / 2
    es = effective_modulus(5e8, 0.2, 5e8, 0.2)
    rs = r[0] * r[1] / (r[0] + r[1])
    assert t.kn[1, 2] == pytest.approx(0.094 * es * rs)
    m0, m1 = d.rock_masses[0], d.rock_masses[1]
    ms = m0 * m1 / (m0 + m1)
    beta = math.pi / math.log(0.3)
    assert t.cn[1, 2] == pytest.approx(math.sqrt(4 * ms * t.kn[1, 2] / (1 + beta ** 2)))
    # wall pair: R* = particle radius, m* = particle mass, rock-steel restitution
    assert t.kn[1, -1] == pytest.approx(kn_linear(effective_modulus(5e8, 0.2, 2e9, 0.2), r[0]))
    assert t.restitution[0, 0] == 0.8 and t.restitution[0, 1] == 0.5 and t.restitution[0, -1] == 0.8
    assert (t.kn == t.kn.T).all() and (t.cn == t.cn.T).all()


def test_damped_restitution_is_recovered():
    # linear spring-dashpot: e = exp(-zeta pi / sqrt(1 - zeta^2)) with zeta = C / (2 sqrt(m k))
    for e in (0.3, 0.5, 0.8):
        m, k = 1e-3, 1e4
        cn = damping_coefficient(m, k, e)
        z = cn / (2 * math.sqrt(m * k))
        assert math.exp(-z * math.pi / math.sqrt(1 - z * z)) == pytest.approx(e, rel=1e-12)


def test_time_step_is_one_thirtieth_of_shortest_contact():
    d = mill_quantities(MillConfig())
    shortest = min(contact_duration(d.contacts.m_star[i, j], d.contacts.kn[i, j])
                   for i in range(d.contacts.n_types - 1) for j in range(d.contacts.n_types))
    assert d.dt == pytest.approx(shortest / 30)


def test_toml_round_trip_and_overrides(tmp_path):
    text = dump_toml(MillConfig())
    assert "# formal ball filling J" in text
    p = tmp_path / "c.toml"
    p.write_text(text)
    c = load_config(p, ["mill.speed_fraction=0.5", "rock.top_size_mm=4.72"])
    assert c.mill.speed_fraction == 0.5 and c.rock.top_size_mm == 4.72
    assert "[run]" not in text and "n_procs" not in text and "launcher" not in text
    assert from_dict(tomllib.loads(text)) == MillConfig()


@pytest.mark.parametrize("override, needle", [
    ("mill.speed_fraction=1.2", "mill.speed_fraction = 1.2 is out of range; allowed (0, 1)"),
    ("rock.top_size_mm=-1", "rock.top_size_mm = -1.0 is out of range; allowed [0.1, inf) mm"),
    ("rock.top_size_mm=nan", "rock.top_size_mm = nan is not finite"),
    ("rock.top_size_mm=inf", "rock.top_size_mm = inf is not finite"),
    ("rock.top_size_mm=true", "expected a number"),
    ("rock.n_sizes=1e300", "rock.n_sizes = 1e+300 is too large; allowed an integer in [1, 10]"),
    ("rock.n_sizes=11", "rock.n_sizes = 11 is out of range; allowed an integer in [1, 10]"),
    ("sim.seed=nan", "expected an integer"),
    ("balls.filling_J=0", "balls.filling_J"),
    ("rock.filling_U=2.5", "rock.filling_U"),
    ("rock.top_size_mm=30", "smaller than the balls"),
    ("mill.lifter_height_mm=120", "below the mill radius"),
    ("mill.nonsense=1", "unknown key mill.nonsense"),
    ("bogus.x=1", "unknown section"),
    ("mill.n_lifters=2.5", "expected an integer"),
    ("name=a;b", "name"),
    ("run.n_procs=4", "use --np N"),
    ("run.launcher=srun -n {n}", "machine settings are not part of the condition"),
    ("energy.mode=fast", "energy.mode = 'fast' is not allowed; allowed: 'default', 'reference', 'off'"),
])
def test_bad_input_names_field_and_range(override, needle):
    with pytest.raises(ConfigError) as e:
        load_config(None, [override])
    assert needle in str(e.value)


def test_unknown_toml_key_is_an_error(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[mill]\ndiameter_mm = 300\nspeed = 0.7\n")
    with pytest.raises(ConfigError, match="unknown key mill.speed"):
        load_config(p)


def test_size_class_of_feed_and_fragments():
    from pygrind.energy.store import size_class_of
    top = 6.675e-3
    assert (size_class_of(feed_sizes_m(top, 5), top) == 0).all()  # the five feed sizes: one sqrt(2) class
    assert size_class_of([top / 2 ** 0.5 * 0.99, top / 2 * 0.99, top / 2 ** 1.5 * 0.99], top).tolist() == [1, 2, 3]


def test_changed_fields_names_each_differing_field_with_both_values():
    base = MillConfig().to_dict()
    other = MillConfig().replace(name="other", mill={"speed_fraction": 0.6},
                                 contact={"friction": 0.4}).to_dict()
    assert changed_fields(base, other) == [("mill.speed_fraction", 0.7, 0.6), ("contact.friction", 0.5, 0.4)]
    assert changed_fields(base, other, skip=("contact",)) == [("mill.speed_fraction", 0.7, 0.6)]
    assert changed_fields(base, base) == []
    # a field the base lacks (an older summary) counts as changed, against None
    del base["mill"]["speed_fraction"]
    assert ("mill.speed_fraction", None, 0.6) in changed_fields(base, other)
