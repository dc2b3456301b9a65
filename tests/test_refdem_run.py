"""Short staged reference-DEM run of a tiny mill: run-folder format, energy.h5 contract, metrics,
and the global energy balance of the engine in a turning drum."""
import json
import math

import numpy as np
import pandas as pd
import pytest

from pygrind.config import MillConfig, load_config
from pygrind.energy.store import load_energy
from pygrind.quantities import mill_quantities
from pygrind.refdem import metrics
from pygrind.refdem.run import SERIES_COLUMNS, Schedule, build_engine, drum_motion_fn, insert_particles, run_refdem
from pygrind.refdem.walls import shell_facet_deviation_m
from pygrind.runfolder import RunSummary

TINY = MillConfig().replace(
    name="tiny",
    mill={"diameter_mm": 80.0, "length_mm": 30.0, "n_lifters": 4, "lifter_height_mm": 5.0, "speed_fraction": 0.8},
    balls={"diameter_mm": 10.0, "filling_J": 0.15},
    rock={"top_size_mm": 3.0, "n_sizes": 2, "filling_U": 0.3},
    sim={"dt_fraction": 0.1, "settle_time_s": 0.05, "stabilization_time_s": 0.02, "record_time_s": 0.03,
         "snapshot_interval_s": 0.02, "thermo_interval_s": 0.005})


def test_insertion_has_no_overlaps_and_right_counts():
    d = mill_quantities(TINY)
    p = insert_particles(TINY, d)
    assert (p.ptype == 1).sum() == d.n_balls
    np.testing.assert_array_equal(np.bincount(p.ptype)[2:], d.rock_counts)
    dx = p.x[:, None, :] - p.x[None, :, :]
    dist = np.sqrt((dx ** 2).sum(-1)) + np.eye(p.n)
    assert np.all(dist > p.radius[:, None] + p.radius[None, :])
    # inside the lifter-top circle, within the caps, and in the lower part of the drum
    rho = np.hypot(p.x[:, 0], p.x[:, 2])
    assert np.all(rho + p.radius < 0.04 - 0.005)
    assert np.all(p.x[:, 1] > p.radius) and np.all(p.x[:, 1] < 0.03 - p.radius)
    assert p.x[:, 2].mean() < 0


def test_energy_balance_in_turning_drum():
    """KE + PE change = drum work - (dashpot + tangential + rolling) - stored contact energy, to 2 %."""
    d = mill_quantities(TINY)
    eng = build_engine(TINY, d)
    eng.drum_motion = drum_motion_fn(0.0, d.omega)
    eng.rot, eng.omega = eng.drum_motion(eng.t)
    e0 = eng.half_step_kinetic_energy() + eng.potential_energy()
    eng.step(3000)
    tot = eng.totals
    assert tot.e_normal > 0 and tot.e_tangential > 0 and tot.drum_work != 0
    # elastic energy still stored in the springs at the end (normal: kn d^2/2, tangential: kt s^2/2)
    tb, p = eng.table, eng.p
    c = np.nonzero(eng.pstate.active)[0]
    i, j = eng.pi[c], eng.pj[c]
    dl = p.radius[i] + p.radius[j] - np.linalg.norm(p.x[i] - p.x[j], axis=1)
    ti, tj = eng.ti[i], eng.ti[j]
    stored = 0.5 * (tb.kn[ti, tj] * dl ** 2).sum() + 0.5 * (tb.kt[ti, tj] * (eng.pstate.shear[c] ** 2).sum(1)).sum()
    wc = eng.drum.contacts(p.x, p.radius, eng.rot, eng.omega)
    stored += 0.5 * (tb.kn[eng.ti[wc.pid], -1] * wc.delta ** 2).sum()
    stored += 0.5 * (tb.kt[eng.ti[eng.wstate.keys // eng.n_elem], -1] * (eng.wstate.shear ** 2).sum(1)).sum()
    e1 = eng.half_step_kinetic_energy() + eng.potential_energy() + stored
    sinks = tot.e_normal + tot.e_tangential + tot.e_rolling
    assert e1 - e0 == pytest.approx(tot.drum_work - sinks, abs=0.02 * (sinks + abs(tot.drum_work)))
    # every joule of dashpot and tangential work belongs to exactly one contact episode
    eng.flush_active()
    ep = eng.pop_episodes()
    assert ep["e_n"].sum() == pytest.approx(tot.e_normal, rel=1e-9)
    assert ep["e_t"].sum() == pytest.approx(tot.e_tangential, rel=1e-9)
    assert np.all(ep["t_end"] >= ep["t_start"]) and ep["open_at_end"].any()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("refdem_tiny")
    run_refdem(TINY, out, progress=False)
    return out


def test_run_folder_outputs(run_dir):
    d = mill_quantities(TINY)
    sch = Schedule.from_config(TINY, d)
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["engine"]["name"] == "refdem" and s["status"] == "complete" and s["steps"]["total"] == sch.n_steps
    assert s["counts"]["n_balls"] == d.n_balls and s["counts"]["n_rocks"] == d.n_rocks and s["dt_s"] == d.dt
    assert s["engine"]["shell_facet_deviation_m"] == 0.0           # LIGGGHTS' shell cylinder is this circle
    assert s["energy"]["complete"] and s["energy"]["events"] > 0 and RunSummary.read(run_dir).complete
    assert 0 < shell_facet_deviation_m(0.04, TINY.mill.mesh_max_edge_mm * 1e-3) < 0.04 * (1 - math.cos(math.pi / 4))
    ser = pd.read_csv(run_dir / "series.csv")
    assert tuple(ser.columns) == SERIES_COLUMNS
    rot = ser["t_s"] > TINY.sim.settle_time_s + 2 * d.dt
    np.testing.assert_allclose(ser.loc[rot, "power_W"], ser.loc[rot, "torque_Nm"] * d.omega, rtol=1e-9)
    assert np.all(ser.loc[~rot, "power_W"] == 0)
    # a turning drum lifting its charge draws positive mean power after stabilization
    assert s["mean_power_W_after_stabilization"] > 0
    frames = list(metrics.read_dump(run_dir / "post" / "particles.dump"))
    assert len(frames) == sch.n_steps // sch.snap_every + 1
    step, fr = frames[-1]
    assert list(fr.columns) == ["id", "type", "radius", "mass", "x", "y", "z", "vx", "vy", "vz"]
    assert len(fr) == d.n_balls + d.n_rocks and step == (sch.n_steps // sch.snap_every) * sch.snap_every
    # particles stay inside the drum
    assert np.all(np.hypot(fr["x"], fr["z"]) + fr["radius"] < 0.04 + 1e-4)


def test_energy_h5_contract(run_dir):
    data = load_energy(run_dir, require_complete=True)
    a = data.attrs
    t_rec = TINY.sim.settle_time_s + TINY.sim.stabilization_time_s
    assert a["engine"] == "refdem" and a["mode"] == "exact" and a["sample_every_steps"] == 1
    assert a["t_record_start_s"] == pytest.approx(t_rec) and a["t_stabilization_s"] == pytest.approx(t_rec)
    assert a["t_record_end_s"] == pytest.approx(t_rec + TINY.sim.record_time_s, abs=2 * a["dt_s"])
    assert load_config_from_text(a["config_toml"]) == TINY
    ev = data.events
    assert len(ev) > 50
    assert np.all(np.diff(ev["t_start_s"].to_numpy()) >= 0)
    assert np.all(ev["t_end_s"] >= ev["t_start_s"])
    np.testing.assert_array_equal(ev["stabilized"], ev["t_start_s"] >= t_rec)
    np.testing.assert_allclose(ev["energy_J"], ev["share"] * (ev["e_normal_J"] + ev["e_tangential_J"]))
    mass = data.particles.set_index("id").loc[ev["particle_id"], "mass_kg"].to_numpy()
    np.testing.assert_allclose(ev["energy_J_per_kg"], ev["energy_J"] / mass)
    kinds = data.particles.set_index("id")["kind"]
    assert np.all(kinds.loc[ev["particle_id"]].to_numpy() == 0)          # only rocks receive energy
    share = {0: 0.5, 1: TINY.energy.ball_share_rock, 2: TINY.energy.wall_share_rock}
    np.testing.assert_allclose(ev["share"], ev["partner_kind"].map(share))
    assert np.all(ev.loc[ev["partner_kind"] == 2, "partner_id"] == -1)
    # exact discrete work: a grazing one-step contact can return a few nJ; nothing else is negative
    e = ev["e_normal_J"] + ev["e_tangential_J"]
    assert -e[e < 0].sum() < 1e-4 * e[e > 0].sum()
    assert np.all(ev["delta_max_m"] > 0)
    assert ev["stabilized"].any() and (~ev["stabilized"]).any()
    if "open_at_end" in ev:   # contacts still going on at the end are closed there and flagged
        op = ev[ev["open_at_end"]]
        assert len(op) and np.allclose(op["t_end_s"], ev["t_end_s"].max())


def load_config_from_text(text, tmp=None):
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as td:
        p = Path(td) / "c.toml"
        p.write_text(text)
        return load_config(p)


def test_metrics_on_run(run_dir):
    d = mill_quantities(TINY)
    pw = metrics.mean_power_W(run_dir)
    assert pw == pytest.approx(json.loads((run_dir / "summary.json").read_text())["mean_power_W_after_stabilization"], rel=0.2)
    vb, vr = metrics.mean_speeds_m_s(run_dir)
    assert 0 < vb < 2 * d.omega * 0.04 and 0 < vr < 2 * d.omega * 0.04 + 1.0
    ang = metrics.charge_angles(run_dir, 0.04, d.d_ball, d.dt)
    assert ang.n_snapshots >= 1
    assert -180 <= ang.toe_deg < ang.shoulder_deg <= 180
    cs = metrics.collision_stats(run_dir)
    data = load_energy(run_dir)
    rec = data.recorded()
    assert cs["rate_per_rock_per_s"] == pytest.approx(len(rec) / (d.n_rocks * data.record_duration_s))
    assert cs["n_above_0.1_J_per_kg"] >= cs["n_above_1_J_per_kg"] >= cs["n_above_3_J_per_kg"]
    assert cs["n_above_0.1_J_per_kg"] == (rec["energy_J_per_kg"] > 0.1).sum()


def test_charge_angle_definition_on_synthetic_snapshot():
    # a dense charge on the shell from -40 deg (toe) to +70 deg (shoulder), measured from the bottom,
    # plus sparse lifter-carried particles up to 170 deg and over the top, and one particle in flight
    R, db = 0.1, 0.02
    rng = np.random.default_rng(3)
    phi = np.concatenate([rng.uniform(-40, 70, 2000), rng.uniform(75, 170, 40), rng.uniform(-170, -120, 10)])
    rr = R - rng.uniform(0.005, 0.02, len(phi))
    ph = np.radians(phi)
    fr = pd.DataFrame({"x": rr * np.sin(ph), "z": -rr * np.cos(ph), "radius": 0.004})
    fr = pd.concat([fr, pd.DataFrame({"x": [0.0], "z": [0.05], "radius": [0.005]})])
    sh, toe = metrics.charge_angles_deg(fr, R, db, bin_deg=5.0)
    assert sh == pytest.approx(70, abs=5) and toe == pytest.approx(-40, abs=5)
    sh10, toe10 = metrics.charge_angles_deg(fr, R, db)
    assert sh10 == pytest.approx(70, abs=10) and toe10 == pytest.approx(-40, abs=10)
    # a longer charge gives a larger shoulder angle: the measure follows the charge
    ph2 = np.radians(np.concatenate([rng.uniform(-40, 100, 2000)]))
    fr2 = pd.DataFrame({"x": (R - 0.01) * np.sin(ph2), "z": -(R - 0.01) * np.cos(ph2), "radius": 0.004})
    assert metrics.charge_angles_deg(fr2, R, db, bin_deg=5.0)[0] == pytest.approx(100, abs=5)
    # a charge carried over the top: the shoulder is reported beyond 180 deg
    ph3 = np.radians(rng.uniform(-60, 200, 3000))
    fr3 = pd.DataFrame({"x": (R - 0.01) * np.sin(ph3), "z": -(R - 0.01) * np.cos(ph3), "radius": 0.004})
    sh3, toe3 = metrics.charge_angles_deg(fr3, R, db, bin_deg=5.0)
    assert sh3 == pytest.approx(200, abs=5) and toe3 == pytest.approx(-60, abs=5)
    with pytest.raises(ValueError, match="frac"):
        metrics.charge_angles_deg(fr, R, db, frac=1.5)


def test_cli_refdem_command(tmp_path, capsys):
    import argparse

    from pygrind.cli import refdem as commands
    ap = argparse.ArgumentParser()
    commands.register(ap.add_subparsers())
    cfg_file = tmp_path / "tiny.toml"
    from pygrind.config import dump_toml
    cfg_file.write_text(dump_toml(TINY))
    out = tmp_path / "run"
    args = ap.parse_args(["refdem", str(cfg_file), "--out", str(out), "--max-steps", "300", "--no-progress"])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "run folder" in text and (out / "energy.h5").exists() and (out / "series.csv").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"]["total"] == 300
    off = tmp_path / "off"
    args = ap.parse_args(["refdem", str(cfg_file), "--out", str(off), "--max-steps", "50", "--no-progress",
                          "--set", "energy.mode=off"])
    assert args.func(args) == 0
    assert (off / "series.csv").exists() and not (off / "energy.h5").exists()
    assert metrics.record_start_s(off) == pytest.approx(0.07)
    bad = ap.parse_args(["refdem", str(cfg_file), "--out", str(out), "--max-steps", "0"])
    from pygrind.errors import UserError
    with pytest.raises(UserError, match="max-steps"):
        bad.func(bad)


def test_nearest_lifter_search_equals_full_search():
    from pygrind.geometry import DrumGeometry
    from pygrind.refdem.walls import AnalyticDrum
    g = DrumGeometry.from_config(MillConfig())
    rng = np.random.default_rng(7)
    n = 4000
    ang = rng.uniform(-np.pi, np.pi, n)
    rho = rng.uniform(0.07, 0.1, n)
    r = rng.uniform(0.002, 0.0127, n)
    x = np.c_[rho * np.cos(ang), rng.uniform(0.02, 0.14, n), rho * np.sin(ang)]
    fast, two, full = AnalyticDrum(g), AnalyticDrum(g), AnalyticDrum(g)
    fast.set_max_radius(r.max())
    two.set_max_radius(r.max())
    two.n_near = 2
    assert fast.n_near == 1 and full.n_near == g.n_lifters
    for rot in (0.0, 1.234, -3.0):
        b = full.contacts(x, r, rot, 1.0)
        kb = np.sort(b.pid * 100 + b.elem)
        for eng in (fast, two):
            a = eng.contacts(x, r, rot, 1.0)
            np.testing.assert_array_equal(np.sort(a.pid * 100 + a.elem), kb)
        assert (b.elem >= 3).sum() > 100


def test_particle_outside_drum_is_an_engine_error():
    from pygrind.errors import EngineError
    from pygrind.geometry import DrumGeometry
    from pygrind.refdem.run import check_inside
    p = insert_particles(TINY, mill_quantities(TINY))
    g = DrumGeometry.from_config(TINY)
    check_inside(p, g, 0.0)
    p.x[3] = [0.0, 0.015, -0.05]
    with pytest.raises(EngineError, match="id 4"):
        check_inside(p, g, 0.1)


def test_run_metrics_bundle(run_dir):
    m = metrics.run_metrics(run_dir)
    assert metrics.run_config(run_dir) == TINY
    assert m["power_W"] == pytest.approx(metrics.mean_power_W(run_dir))
    assert m["rate_per_rock_per_s"] == pytest.approx(metrics.collision_stats(run_dir)["rate_per_rock_per_s"])
    assert set(m) >= {"ball_speed_m_s", "rock_speed_m_s", "shoulder_deg", "toe_deg", "n_above_3_J_per_kg"}


def test_a_settled_bed_of_other_atom_types_is_refused_before_anything_is_written(tmp_path):
    """run_refdem(settled=...) (and so `pygrind refdem --settled`) checks the bed's atom types
    against the condition's contact table and writes nothing when they do not fit."""
    from pygrind.errors import UserError
    from pygrind.refdem.engine import Particles
    n_types = mill_quantities(TINY).contacts.n_types - 1
    bed = Particles.make(np.zeros((2, 3)), 0.005, 0.001, [1, n_types + 1])
    with pytest.raises(UserError, match=rf"settled bed: atom types 1-{n_types + 1}, but this condition has "
                                        rf"types 1-{n_types}"):
        run_refdem(TINY, tmp_path / "run", progress=False, settled=bed)
    assert not (tmp_path / "run").exists()
