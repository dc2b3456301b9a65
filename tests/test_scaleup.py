"""Scale-up: Austin's relations, sweep files, sweep-folder state, analysis on synthetic energies.

The runs with the real engine are in tests/test_scaleup_liggghts.py.
"""
from __future__ import annotations

import argparse
import os
import json
import math
import shlex
from pathlib import Path

import numpy as np
import pytest

from pygrind.breakage.histories import load_histories
from pygrind.breakage.synthetic import SyntheticSpec, write_synthetic
from pygrind.config import ConfigError
from pygrind.errors import UserError
from pygrind.scaleup import austin
from pygrind.scaleup.analysis import energy_distribution, material_grid, scaleup
from pygrind.scaleup.austin import AustinError, Condition
from pygrind.cli.sweep import register
from pygrind.scaleup.jobs import emit_jobs
from pygrind.scaleup.spec import load_sweep, parse_sweep
from pygrind.scaleup.status import move_aside, point_status, prepare_sweep_dir, write_status

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts" / "sweeps"


# ----------------------------------------------------------------------------- Austin, Eqs. 3.26-3.28
def test_eq326_reference_values():
    # exp(-1.2 * 0.5) / (1 + 6.6 * 0.2**2.3) = 0.548812 / 1.162896
    assert float(austin.filling_factor(0.2, 0.5)) == pytest.approx(0.4719348872, rel=1e-9)
    # J 0.3 and 0.4 against 0.2 (U = 0.5): 1.162896 / 1.413852 and 1.162896 / 1.802201
    assert austin.relative_S(Condition(J=0.3), Condition()) == pytest.approx(0.8224594850, rel=1e-9)
    assert austin.relative_S(Condition(J=0.4), Condition()) == pytest.approx(0.6452656887, rel=1e-9)
    # U only enters through exp(-c dU): dry c = 1.2, wet c = 1.32
    assert austin.relative_S(Condition(U=0.7), Condition(U=0.5)) == pytest.approx(math.exp(-0.24), rel=1e-12)
    assert austin.relative_S(Condition(U=0.9), Condition(U=0.5), c="wet") == pytest.approx(0.5897833576, rel=1e-9)
    assert austin.wet_dry_coefficient("dry") == 1.2 and austin.wet_dry_coefficient("wet") == 1.32


def test_eq327_reference_values():
    assert austin.relative_S(Condition(D_m=0.4), Condition(D_m=0.2)) == pytest.approx(math.sqrt(2), rel=1e-12)
    assert austin.relative_S(Condition(D_m=0.3), Condition(D_m=0.2)) == pytest.approx(1.2247448714, rel=1e-9)
    assert austin.relative_S(Condition(d_mm=25.4), Condition(d_mm=19.05)) == pytest.approx(0.75, rel=1e-12)
    # units cancel: D in m and d in mm give the same ratio as any other consistent units
    assert float(austin.diameter_factor(0.2, 25.4) / austin.diameter_factor(0.8, 50.8)) == pytest.approx(1.0)


def test_eq328_reference_values_and_maximum():
    # (0.7 - 0.1) / (1 + exp(15.7 * (0.7 - 0.94))) = 0.6 / 1.023078
    assert float(austin.speed_factor(0.7)) == pytest.approx(0.5864539612, rel=1e-9)
    rel = austin.relative_curve("phi", [0.5, 0.6, 0.8, 0.9], Condition(phi=0.7))
    np.testing.assert_allclose(rel, [0.6813842582, 0.8485043805, 1.0743363984, 0.8894622572], rtol=1e-9)
    phi_max = austin.speed_optimum()
    assert 0.75 < phi_max < 0.85                      # Austin: the maximum near 0.8 of critical
    h = 1e-5                                          # a stationary point: zero derivative
    d = (austin.speed_factor(phi_max + h) - austin.speed_factor(phi_max - h)) / (2 * h)
    assert abs(float(d)) < 1e-6
    assert float(austin.speed_factor(0.1 + 1e-9)) == pytest.approx(1e-9, rel=1e-3)   # S -> 0 at phi = 0.1


def test_relative_curve_matches_pointwise_and_reference_is_one():
    ref = Condition(J=0.3, U=0.7, D_m=0.3, d_mm=31.75, phi=0.6)
    for var, vals in (("J", [0.2, 0.3, 0.45]), ("U", [0.5, 0.7, 1.1]), ("D_m", [0.2, 0.3, 2.0]),
                      ("d_mm", [19.05, 31.75, 60.0]), ("phi", [0.5, 0.6, 0.9])):
        curve = austin.relative_curve(var, vals, ref)
        import dataclasses
        pts = [austin.relative_S(dataclasses.replace(ref, **{var: v}), ref) for v in vals]
        np.testing.assert_allclose(curve, pts, rtol=1e-12)
        assert curve[1] == pytest.approx(1.0)
    # monotone limits: S falls with J and U, rises with D, falls with d
    assert np.all(np.diff(austin.relative_curve("J", np.linspace(0.05, 0.9, 20), ref)) < 0)
    assert np.all(np.diff(austin.relative_curve("d_mm", np.linspace(10, 90, 20), ref)) < 0)
    assert np.all(np.diff(austin.relative_curve("D_m", np.linspace(0.1, 5, 20), ref)) > 0)


@pytest.mark.parametrize("call, name", [
    (lambda: austin.filling_factor(1.2, 0.5), "J = 1.2"),
    (lambda: austin.filling_factor(0.2, -0.1), "U = -0.1"),
    (lambda: austin.diameter_factor(0.0, 25.4), "D = 0.0"),
    (lambda: austin.diameter_factor(0.2, float("nan")), "d = nan"),
    (lambda: austin.speed_factor(0.05), "phi = 0.05"),
    (lambda: austin.speed_factor([0.5, 1.2]), "phi = 1.2"),
    (lambda: austin.wet_dry_coefficient("moist"), "'moist'"),
    (lambda: austin.relative_curve("L", [1], Condition()), "variable = 'L'"),
])
def test_austin_bad_input_names_parameter_and_range(call, name):
    with pytest.raises(AustinError, match="allowed") as e:
        call()
    assert name in str(e.value)


# ----------------------------------------------------------------------------- sweep files
def test_example_sweeps_cover_the_thesis_ranges():
    want = {"J": ("balls.filling_J", [0.2, 0.3, 0.4]), "U": ("rock.filling_U", [0.5, 0.7, 0.9]),
            "D": ("mill.diameter_mm", [200.0, 300.0, 400.0]),
            "d": ("balls.diameter_mm", [19.05, 25.4, 31.75, 38.1, 44.45]),
            "phi": ("mill.speed_fraction", [0.5, 0.6, 0.7, 0.8, 0.9])}
    for name, (key, vals) in want.items():
        spec = load_sweep(SCRIPTS / f"{name}.toml")
        quick = load_sweep(SCRIPTS / f"{name}.toml", quick=True)
        assert spec.vary_keys[0] == key
        assert spec.lifters == [8.0, 12.0, 16.0]
        assert len(spec.points) == 3 * len(vals)
        got = sorted({p.overrides[key] for p in spec.points})
        assert got == vals
        for p in spec.points:   # every point is a validated MillConfig with the varied value
            sec, k = key.split(".")
            assert getattr(getattr(p.cfg, sec), k) == p.overrides[key]
            assert "run" not in p.cfg.to_dict()        # machine settings are the points' profile's
        # the thesis's stage times (base.toml): 5 s of stabilisation, 5 s recorded (>= 4 revolutions
        # at every speed and diameter of the sweeps, so the headline's blocks are whole revolutions)
        c0 = spec.points[0].cfg
        assert (c0.sim.settle_time_s, c0.sim.stabilization_time_s, c0.sim.record_time_s) == (0.6, 5.0, 5.0)
        q = quick.points[0].cfg.sim
        assert (q.settle_time_s, q.stabilization_time_s, q.record_time_s) == (0.5, 1.5, 2.0)
    # D sweep keeps the lifter width constant: R sin(half angle) the same for all D
    D = load_sweep(SCRIPTS / "D.toml")
    widths = {round(p.cfg.mill.diameter_mm / 2 * math.sin(math.radians(p.cfg.mill.lifter_half_angle_deg)), 3)
              for p in D.points}
    assert len(widths) == 1


def test_sweep_points_grid_and_references():
    spec = parse_sweep({"name": "s", "vary": {"balls.filling_J": [0.2, 0.3], "rock.filling_U": [0.5, 0.9]},
                        "lifters": [8, 16], "reference": {"balls.filling_J": 0.2}})
    assert len(spec.points) == 8
    p = spec.point("J0.3_U0.9_lift16")
    assert (p.cfg.balls.filling_J, p.cfg.rock.filling_U, p.cfg.mill.lifter_height_mm) == (0.3, 0.9, 16.0)
    assert p.reference == "J0.2_U0.9_lift16"            # same U and lifter, reference J
    z = parse_sweep({"vary": {"balls.filling_J": [0.2, 0.3], "rock.filling_U": [0.5, 0.9]}, "grid": "zip"})
    assert [q.name for q in z.points] == ["J0.2_U0.5", "J0.3_U0.9"]
    e = parse_sweep({"points": [{"mill.speed_fraction": 0.6}, {"mill.speed_fraction": 0.7}],
                     "reference": {"mill.speed_fraction": 0.7}})
    assert [q.reference for q in e.points] == ["phi0.7", "phi0.7"]


@pytest.mark.parametrize("data, match", [
    ({"vary": {"balls.filling_J": [0.2, 1.5]}}, r"point J1\.5: balls\.filling_J = 1\.5 is out of range"),
    ({"vary": {"balls.filing_J": [0.2]}}, "unknown key 'balls.filing_J'"),
    ({"vary": {"mils.diameter_mm": [200]}}, "unknown section 'mils'"),
    ({"vary": {"run.n_procs": [1, 2]}}, "cannot vary"),
    ({"vary": {"balls.filling_J": [0.2]}, "cores": 1, "procs_per_point": 2}, "procs_per_point = 2 exceeds"),
    ({"vary": {"balls.filling_J": [0.2]}, "reference": {"rock.filling_U": 0.5}}, "is not varied"),
    ({"vary": {"balls.filling_J": [0.2, 0.3]}, "reference": {"balls.filling_J": 0.25}}, "no reference point"),
    ({"vary": {"balls.filling_J": [0.2, 0.3], "rock.filling_U": [0.5]}, "grid": "zip"}, "equal length"),
    ({"vary": {"balls.filling_J": [0.2]}, "lifters": [8, 100]}, "lifter_height_mm = 100.0 must be below"),
    ({"vary": {"balls.filling_J": [0.2]}, "colour": 1}, "unknown key"),
    ({"vary": {"balls.filling_J": [0.2]}, "cluster": {"launcher": "srun -n 4; rm"}}, "launcher"),
    ({"vary": {"balls.filling_J": [0.2]}, "cluster": ["partition"]}, r"\[cluster\] must be a table"),
    ({"vary": {"balls.filling_J": [0.2]}, "analysis": {"xE0": "two"}}, "analysis.xE0"),
    ({"name": "a b", "vary": {"balls.filling_J": [0.2]}}, "sweep name"),
])
def test_sweep_validation_names_the_field(data, match):
    with pytest.raises(ConfigError, match=match):
        parse_sweep(data)


def test_base_file_relative_to_sweep_and_set_overrides(tmp_path):
    (tmp_path / "b.toml").write_text("[mill]\nspeed_fraction = 0.6\n[rock]\ntop_size_mm = 9.44\n")
    (tmp_path / "s.toml").write_text('name = "x"\nbase = "b.toml"\n[vary]\n"balls.filling_J" = [0.2, 0.3]\n')
    spec = load_sweep(tmp_path / "s.toml", base_overrides={"sim.record_time_s": 1.5})
    assert all(p.cfg.mill.speed_fraction == 0.6 and p.cfg.rock.top_size_mm == 9.44 for p in spec.points)
    assert all(p.cfg.sim.record_time_s == 1.5 for p in spec.points)
    (tmp_path / "s2.toml").write_text('base = "missing.toml"\n')
    with pytest.raises(ConfigError, match="missing.toml"):
        load_sweep(tmp_path / "s2.toml")


# ----------------------------------------------------------------------------- sweep folder state
def _fake_complete(pdir: Path, cfg, energy: SyntheticSpec | None = None, status: str = "complete",
                   run_code: str | None = "0123456789abcdef") -> None:
    """A run folder as the runner leaves it (summary.json, energy.h5 from known synthetic energies)."""
    pdir.mkdir(parents=True, exist_ok=True)
    if energy is not None:
        write_synthetic(pdir, energy)
    summ = {"status": status, "condition": cfg.to_dict(), "wall_time_s": {"settle": 1.0, "rotate": 2.0},
            "durations_s": {"settle": 0.5, "stabilization": 1.0, "record": 2.0}}
    if run_code is not None:
        summ["code"] = {"pygrind": "0.1.0", "engine": "liggghts", "run_code": run_code, "git": None}
    (pdir / "summary.json").write_text(json.dumps(summ))


def test_point_status_move_aside_and_status_file(tmp_path):
    spec = parse_sweep({"name": "s", "vary": {"balls.filling_J": [0.2, 0.3, 0.4]}})
    sd = prepare_sweep_dir(spec, tmp_path / "sw")
    a, b, c = spec.points
    _fake_complete(sd / "points" / a.name, a.cfg, SyntheticSpec(rocks_per_size=4))
    _fake_complete(sd / "points" / b.name, b.cfg, SyntheticSpec(rocks_per_size=4), status="interrupted")
    assert point_status(sd / "points" / a.name, a.cfg) == "complete"
    assert point_status(sd / "points" / b.name, b.cfg) == "interrupted"
    assert point_status(sd / "points" / c.name, c.cfg) == "missing"
    (sd / "points" / c.name).mkdir()
    assert point_status(sd / "points" / c.name, c.cfg) == "no-summary"      # killed before the summary
    # complete summary but energy.h5 missing -> not complete
    (sd / "points" / a.name / "energy.h5").rename(sd / "points" / a.name / "energy.h5.bak")
    assert point_status(sd / "points" / a.name, a.cfg) == "energy-incomplete"
    (sd / "points" / a.name / "energy.h5.bak").rename(sd / "points" / a.name / "energy.h5")
    # a complete run of another condition is refused (the sweep file changed), never overwritten
    with pytest.raises(UserError, match="different condition"):
        point_status(sd / "points" / a.name, b.cfg)
    dest1 = move_aside(sd / "points" / b.name)
    (sd / "points" / b.name).mkdir()
    dest2 = move_aside(sd / "points" / b.name)
    assert (dest1.name, dest2.name) == ("J0.3.failed-1", "J0.3.failed-2")
    assert (dest1 / "energy.h5").exists()                                   # nothing deleted
    doc = write_status(spec, sd)
    st = {p["name"]: p for p in doc["points"]}
    assert st["J0.2"]["status"] == "complete" and st["J0.3"]["status"] == "missing"
    assert st["J0.3"]["attempts"] == ["points/J0.3.failed-1", "points/J0.3.failed-2"]
    assert json.loads((sd / "sweep.json").read_text())["counts"] == {"complete": 1, "missing": 1, "no-summary": 1}
    assert not list(sd.glob(".sweep.json.*.part"))                           # atomic write left nothing


def test_emit_jobs_writes_one_command_per_point_and_a_job_array(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('name = "jobs"\nprocs_per_point = 2\ncores = 4\nlifters = [8, 12]\n'
                 '[vary]\n"mill.speed_fraction" = [0.6, 0.7]\n'
                 '[cluster]\npartition = "compute"\naccount = "mill-lab"\ntime = "01:00:00"\n'
                 'modules = ["openmpi/4.1.5"]\nmax_parallel = 3\n')
    spec = load_sweep(f, quick=True)
    files = emit_jobs(spec, tmp_path / "sw", tmp_path / "jobs", launcher="srun -n {n}")
    lines = files["commands"].read_text().strip().splitlines()
    assert len(lines) == 4
    for line, p in zip(lines, spec.points):
        argv = shlex.split(line)
        assert argv[argv.index("--only") + 1] == p.name
        assert argv[argv.index("--launcher") + 1] == "srun -n {n}"      # from the command line
        assert "--quick" in argv and argv[argv.index("--cores") + 1] == "2" and argv[argv.index("--np") + 1] == "2"
    sb = files["sbatch"].read_text()
    for line in ("#SBATCH --array=0-3%3", "#SBATCH --ntasks=2", "#SBATCH --time=01:00:00",
                 "#SBATCH --partition=compute", "#SBATCH --account=mill-lab", "module load openmpi/4.1.5"):
        assert line in sb, line
    assert "eval" not in sb
    assert files["points"].read_text().splitlines()[1] == "1\tphi0.7_lift8"
    assert (tmp_path / "sw" / "conditions" / "phi0.6_lift8.toml").exists()
    assert not (tmp_path / "sw" / "points" / "phi0.6_lift8").exists()       # nothing was run


def test_job_array_task_runs_its_point_and_evaluates_nothing(tmp_path):
    """Task i of the array runs point i with the command line's Python, profile and launcher; a point
    name is a plain word, so nothing in the script is evaluated (run here with a stand-in Python
    that records its arguments)."""
    import os
    import subprocess
    f = tmp_path / "s.toml"
    f.write_text('name = "arr"\n[vary]\n"mill.speed_fraction" = [0.6, 0.7, 0.8]\n')
    fake = tmp_path / "fakepy"
    fake.write_text('#!/bin/sh\nfor a in "$@"; do echo "$a"; done > "$ARGS_OUT"\n')
    fake.chmod(0o755)
    prof = tmp_path / "prof.toml"
    prof.write_text("[liggghts]\nlauncher = \"srun -n {n}\"\n")
    files = emit_jobs(load_sweep(f), tmp_path / "sw", python=str(fake), profile_file=prof)
    env = {**os.environ, "SLURM_ARRAY_TASK_ID": "2", "SLURM_ARRAY_JOB_ID": "77", "ARGS_OUT": str(tmp_path / "args")}
    r = subprocess.run(["bash", str(files["sbatch"])], env=env, capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "runs point phi0.8" in r.stdout
    argv = (tmp_path / "args").read_text().splitlines()
    assert argv[:4] == ["-m", "pygrind.cli.sweep", "sweep", str(f.resolve())]
    assert argv[argv.index("--only") + 1] == "phi0.8"
    assert argv[argv.index("--out") + 1] == str((tmp_path / "sw").resolve())
    assert argv[argv.index("--profile") + 1] == str(prof.resolve())


@pytest.mark.parametrize("cluster, match", [
    ({"launcher": "srun -n {n}"}, "launcher.*LIGGGHTS profile"),
    ({"python": "/usr/bin/python3"}, "python"),
    ({"sbatch": ["--time=01:00:00"]}, "sbatch"),
    ({"partition": "a;b"}, "cluster.partition"),
    ({"partition": "gpu\n#SBATCH --uid=0"}, "cluster.partition"),
    ({"account": "$(touch /tmp/x)"}, "cluster.account"),
    ({"time": "2h"}, "cluster.time"),
    ({"modules": ["openmpi; rm -rf ~"]}, "cluster.modules"),
    ({"modules": "openmpi"}, "cluster.modules"),
    ({"modules": ["../../bin/sh"]}, "cluster.modules"),
    ({"max_parallel": -1}, "max_parallel"),
    ({"qos": "high"}, "unknown key 'qos'"),
])
def test_cluster_table_names_no_program_and_passes_no_shell_text(cluster, match):
    with pytest.raises(ConfigError, match=match):
        parse_sweep({"vary": {"balls.filling_J": [0.2]}, "cluster": cluster})
    ok = parse_sweep({"vary": {"balls.filling_J": [0.2]},
                      "cluster": {"partition": "short,long", "time": "1-12:00", "modules": ["liggghts/3.8.0-gcc12"]}})
    assert ok.cluster["time"] == "1-12:00"
    tiny = load_sweep(SCRIPTS / "phi_tiny.toml")          # docs/cluster.md's example
    assert tiny.cluster == {"partition": "local", "time": "00:15:00"} and len(tiny.points) == 3


def test_point_names_are_plain_folder_names():
    with pytest.raises(ConfigError, match=r"point 'mode../x' .*a point's name"):
        parse_sweep({"vary": {"energy.mode": ["../x"]}})


def test_points_run_with_the_sweeps_profile_on_procs_per_point_ranks(tmp_path):
    """The points' machine settings: the sweep's profile (file, environment, --launcher) on
    procs_per_point ranks without progress bars, handed to each point as its own profile file."""
    from pygrind.engine.profile import LiggghtsProfile, ProfileError, resolve_profile
    from pygrind.scaleup.scheduler import PROFILE_FILE, point_command, point_profile
    spec = parse_sweep({"name": "s", "procs_per_point": 2, "cores": 4, "vary": {"balls.filling_J": [0.2]}})
    mine = LiggghtsProfile(executable="/opt/lig/liggghts", extractor_core=False)
    p = point_profile(spec, mine, launcher="srun -n {n}")
    assert p == LiggghtsProfile(executable="/opt/lig/liggghts", launcher="srun -n {n}", n_ranks=2,
                                extractor_core=False, progress=False)
    with pytest.raises(ProfileError, match="--launcher"):
        point_profile(spec, mine, launcher="srun -n {n}; rm -rf ~")
    argv = point_command(tmp_path / "c.toml", tmp_path / "pt", "python", p)
    assert argv[argv.index("--profile") + 1] == str(tmp_path / "pt" / PROFILE_FILE)
    assert argv[argv.index("--np") + 1] == "2" and "--no-progress" in argv and "--set" not in argv
    (tmp_path / "pt").mkdir()
    (tmp_path / "pt" / PROFILE_FILE).write_text(p.to_toml())
    assert resolve_profile(tmp_path / "pt" / PROFILE_FILE, n_ranks=2) == p   # what the point resolves


def test_sweep_np_overrides_procs_per_point_in_the_jobs(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('name = "jobs"\nprocs_per_point = 1\ncores = 4\n[vary]\n"mill.speed_fraction" = [0.6, 0.7]\n')
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers(dest="command"))
    a = ap.parse_args(["sweep", str(f), "--out", str(tmp_path / "sw"), "--emit-jobs", str(tmp_path / "jobs"),
                       "--np", "2"])
    assert a.func(a) == 0
    line = (tmp_path / "jobs" / "commands.txt").read_text().splitlines()[0]
    argv = shlex.split(line)
    assert argv[argv.index("--np") + 1] == "2" and argv[argv.index("--cores") + 1] == "2"
    assert "#SBATCH --ntasks=2" in (tmp_path / "jobs" / "sweep_array.sbatch").read_text()


# ----------------------------------------------------------------------------- analysis
def _synthetic_sweep(tmp_path, median_for, lifters=None, reference=0.2, **spec_kw):
    data = {"name": "syn", "vary": {"balls.filling_J": [0.2, 0.3, 0.4]}, "reference": {"balls.filling_J": reference},
            "analysis": {"xE0": [0.0, 2.0], "Eb": [8.1, 16.2]}}
    if lifters:
        data["lifters"] = list(lifters)
    spec = parse_sweep(data)
    sd = prepare_sweep_dir(spec, tmp_path / "sw")
    for p in spec.points:
        kw = dict(rocks_per_size=30, seed=7, **spec_kw)
        kw["median_J_per_kg"] = median_for(p)
        _fake_complete(sd / "points" / p.name, p.cfg, SyntheticSpec(**kw))
    write_status(spec, sd)
    return spec, sd


def test_relative_S_energy_scaling_equals_strength_scaling(tmp_path):
    """xE0 = 0: multiplying every collision energy by a is the same as dividing E_b by a (Eq. 3.20),
    so S(point with energies x a, E_b) / S(ref, E_b) = S(ref, E_b / a) / S(ref, E_b) exactly."""
    scale = {0.2: 1.0, 0.3: 2.0, 0.4: 0.5}
    # energies all far above e_min = 0.1 J/kg, so the e_min cut does not depend on the scaling
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 2.0 * scale[p.cfg.balls.filling_J], sigma_ln=0.2,
                                rate_per_s=0.5, pre_events_per_rock=0)
    res = scaleup(sd, xE0=[0.0], Eb=[8.1, 16.2, 4.05])
    t = res.table.set_index(["point", "Eb_J_per_kg"])
    assert t.loc[("J0.2", 8.1), "rel_S"] == 1.0
    S_ref = t.loc[("J0.2", 8.1), "S_per_min"]
    assert t.loc[("J0.3", 8.1), "rel_S"] == pytest.approx(t.loc[("J0.2", 4.05), "S_per_min"] / S_ref, rel=1e-10)
    assert t.loc[("J0.3", 16.2), "S_per_min"] == pytest.approx(S_ref, rel=1e-10)
    assert t.loc[("J0.4", 4.05), "S_per_min"] == pytest.approx(S_ref, rel=1e-10)
    # Austin's column is Eq. 3.26 for the points' J at the reference U
    assert t.loc[("J0.3", 8.1), "austin_rel"] == pytest.approx(0.8224594850, rel=1e-9)
    # the headline S carries its interval; the relative S of a non-reference point too
    tt = res.table
    assert (tt["S_ci95_lo_per_min"] < tt["S_per_min"]).all() and (tt["S_per_min"] < tt["S_ci95_hi_per_min"]).all()
    other = tt[tt["point"] != tt["reference"]]
    assert (other["rel_S_lo"] < other["rel_S"]).all() and (other["rel_S"] < other["rel_S_hi"]).all()
    assert "S_eq320_per_min" in tt and (tt["S_eq320_per_min"] > 0).all()


def test_analysis_outputs_report_figures_and_energy_distribution(tmp_path):
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 0.05 * (1.0 if p.cfg.balls.filling_J < 0.35 else 0.6),
                                lifters=(8, 12))
    res = scaleup(sd)
    assert not (sd / "scaleup").exists()                     # computing writes nothing
    assert res.save() == sd / "scaleup" / "scaleup.json"
    for f in ("scaleup.csv", "scaleup.json", "energy_distribution.csv", "relative_S_filling_J.png",
              "energy_filling_J.png", "first_order_filling_J.png", "lifters_filling_J.png"):
        assert (sd / "scaleup" / f).exists(), f
    t = res.table
    assert len(t) == 6 * 4                                   # 6 points x (2 xE0 x 2 E_b)
    assert np.allclose(t[t["point"] == t["reference"]]["rel_S"], 1.0)
    # lower energies at J = 0.4 -> lower S for every material
    assert (t[t["J"] == 0.4]["rel_S"] < 1).all()
    # across lifters the 12 mm reference point is the global reference
    assert np.allclose(t[t["point"] == "J0.2_lift12"]["rel_S_global"], 1.0)
    a = t[t["point"] == "J0.4_lift8"].set_index(["xE0_Jmm_per_kg", "Eb_J_per_kg"])
    b = t[t["point"] == "J0.2_lift12"].set_index(["xE0_Jmm_per_kg", "Eb_J_per_kg"])
    np.testing.assert_allclose(a["rel_S_global"], a["S_per_min"] / b["S_per_min"], rtol=1e-12)
    rep = res.report()
    assert "lifter 8 mm" in rep and "J0.3_lift12" in rep and "Austin" in rep
    # energy distribution: frequency * rocks * T_rec counts every recorded event inside the bins
    h = load_histories(sd / "points" / "J0.2_lift12")
    e, f, cum = energy_distribution(h)
    inside = ((h.ev_E >= 1e-4) & (h.ev_E <= 100)).sum()
    assert f.sum() * h.n_rocks * h.T_rec_s == pytest.approx(inside)
    assert cum[0] == pytest.approx(f.sum()) and np.all(np.diff(cum) <= 0)


def test_analysis_refuses_missing_reference_and_skips_incomplete(tmp_path):
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 0.05)
    move_aside(sd / "points" / "J0.4")
    write_status(spec, sd)
    res = scaleup(sd)
    assert "J0.4" in res.skipped and set(res.table["point"]) == {"J0.2", "J0.3"}
    move_aside(sd / "points" / "J0.2")
    write_status(spec, sd)
    with pytest.raises(UserError, match="reference point J0.2 of J0.3"):
        scaleup(sd)
    with pytest.raises(UserError, match="not a sweep folder"):
        scaleup(tmp_path / "nothing")


def test_cli_scaleup_and_list(tmp_path, capsys):
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 0.05)
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers())
    a = ap.parse_args(["scaleup", str(sd), "--xE0", "2", "6", "--Eb", "8.1", "--no-figures", "--json"])
    assert a.func(a) == 0
    out = json.loads(capsys.readouterr().out)
    assert {(m["xE0_Jmm_per_kg"], m["Eb_J_per_kg"]) for m in out["materials"]} == {(2.0, 8.1), (6.0, 8.1)}
    assert len(out["rows"]) == 6
    a = ap.parse_args(["sweep", str(SCRIPTS / "phi.toml"), "--list"])
    assert a.func(a) == 0
    assert "phi0.5_lift16" in capsys.readouterr().out
    with pytest.raises(Exception, match="xE0"):
        material_grid([-1.0], [8.1])


def test_status_file_keeps_points_of_other_specs_of_the_same_folder(tmp_path):
    """Two sweeps (e.g. one lifter each) sharing a folder: neither drops the other's points from sweep.json."""
    a = parse_sweep({"name": "s", "vary": {"balls.filling_J": [0.2, 0.3]}, "lifters": [12]})
    b = parse_sweep({"name": "s", "vary": {"balls.filling_J": [0.2, 0.3]}, "lifters": [8]})
    sd = prepare_sweep_dir(a, tmp_path / "sw")
    prepare_sweep_dir(b, sd)
    _fake_complete(sd / "points" / "J0.2_lift12", a.points[0].cfg, SyntheticSpec(rocks_per_size=2))
    write_status(a, sd)
    doc = write_status(b, sd)
    st = {p["name"]: p["status"] for p in doc["points"]}
    assert st == {"J0.2_lift8": "missing", "J0.3_lift8": "missing", "J0.2_lift12": "complete",
                  "J0.3_lift12": "missing"}


def test_broken_energy_data_is_skipped_with_the_reason(tmp_path):
    import h5py
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 0.05)
    with h5py.File(sd / "points" / "J0.3" / "energy.h5", "r+") as f:
        e = f["events"]["energy_J_per_kg"]
        e[e.shape[0] - 1] = 3e11                      # a recorded event far above any mill collision
    res = scaleup(sd)
    assert "J0.3" in res.skipped and "plausible bound" in res.skipped["J0.3"]
    assert set(res.table["point"]) == {"J0.2", "J0.4"}


def test_top_class_by_diameter_not_by_stored_label(tmp_path):
    """Labelling each of the five feed sizes as its own class must not change S of the top sqrt(2) class."""
    import h5py
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 0.05)
    before = scaleup(sd).table.set_index(["point", "xE0_Jmm_per_kg", "Eb_J_per_kg"])
    with h5py.File(sd / "points" / "J0.3" / "energy.h5", "r+") as f:
        d = f["particles"]["diameter_m"][...]
        kind = f["particles"]["kind"][...]
        sizes = np.unique(d[kind == 0])[::-1]
        f["particles"]["size_class"][...] = np.where(kind == 0, np.searchsorted(-sizes, -d), -1)
    after = scaleup(sd).table.set_index(["point", "xE0_Jmm_per_kg", "Eb_J_per_kg"])
    assert (after["n_rocks"] == 5 * 30).all()
    np.testing.assert_allclose(after["S_per_min"], before["S_per_min"], rtol=1e-12)


def test_analysis_refuses_points_of_different_run_code(tmp_path):
    """A table compares points of one run-code version (pygrind.provenance): a point run by other
    code, or one whose summary records none, is refused with the points named; the fingerprint and
    each point's wall time and stabilisation reach the table."""
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 0.05)
    res = scaleup(sd)
    assert set(res.table["run_code"]) == {"0123456789abcdef"}
    assert (res.table["wall_time_s"] == 3.0).all() and (res.table["stabilization_s"] == 1.0).all()
    assert "+-" in res.report() and "1/min" in res.report()
    p = spec.points[1]
    _fake_complete(sd / "points" / p.name, p.cfg, run_code="fedcba9876543210")
    with pytest.raises(UserError, match=rf"different versions.*fedcba9876543210: {p.name}"):
        scaleup(sd)
    _fake_complete(sd / "points" / p.name, p.cfg, run_code=None)
    with pytest.raises(UserError, match=rf"none recorded: {p.name}"):
        scaleup(sd)


def test_run_code_fingerprint_follows_the_engines_files(tmp_path, monkeypatch):
    """The fingerprint changes with a run-code file of its engine, not with the other engine's."""
    import shutil

    import pygrind.provenance as prov
    pkg = tmp_path / "pygrind"
    shutil.copytree(prov.PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(prov, "PACKAGE", pkg)
    prov.run_code_fingerprint.cache_clear()
    lig, ref = prov.run_code_fingerprint("liggghts"), prov.run_code_fingerprint("refdem")
    assert lig != ref and len(lig) == 16
    (pkg / "refdem" / "engine.py").write_text((pkg / "refdem" / "engine.py").read_text() + "\n# changed\n")
    prov.run_code_fingerprint.cache_clear()
    assert prov.run_code_fingerprint("liggghts") == lig and prov.run_code_fingerprint("refdem") != ref
    (pkg / "energy" / "store.py").write_text((pkg / "energy" / "store.py").read_text() + "\n# changed\n")
    prov.run_code_fingerprint.cache_clear()
    assert prov.run_code_fingerprint("liggghts") != lig
    prov.run_code_fingerprint.cache_clear()


# ----------------------------------------------------------------------------- one lock protocol
def _dead_pid() -> int:
    import subprocess
    import sys
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _lock(folder: Path, pid: int) -> None:
    import socket
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "run.lock").write_text(json.dumps({"pid": pid, "host": socket.gethostname(),
                                                 "started_at": "2026-01-01T00:00:00+0000"}))


def test_a_point_is_locked_only_by_its_run_lock(tmp_path):
    """A point's state comes from the run.lock its own `pygrind run` keeps (pygrind.runfolder): a
    live owner is 'running' (another sweep leaves it alone), a dead one 'killed' (moved aside and
    re-run); the sweep keeps no lock of its own in the point's folder."""
    import os
    from pygrind.scaleup.status import point_state
    spec = parse_sweep({"name": "s", "vary": {"balls.filling_J": [0.2, 0.3]}})
    sd = prepare_sweep_dir(spec, tmp_path / "sw")
    a, b = spec.points
    _lock(sd / "points" / a.name, os.getpid())
    _lock(sd / "points" / b.name, _dead_pid())
    assert point_status(sd / "points" / a.name, a.cfg) == "running"
    assert point_status(sd / "points" / b.name, b.cfg) == "killed"
    doc = write_status(spec, sd)
    assert {p["name"]: p["state"] for p in doc["points"]} == {"J0.2": "running", "J0.3": "killed"}
    assert sorted(x.name for x in (sd / "points" / a.name).iterdir()) == ["run.lock"]
    assert not list(sd.rglob(".sweep-lock.json")) and not (sd / ".sweep.lock").exists()
    assert not (sd / "lock" / "run.lock").exists()          # the folder's lock is let go after writing
    # the state of a point with its SLURM task
    assert point_state("missing", "PENDING") == "queued"
    assert point_state("interrupted", "PENDING") == "queued"          # a failed attempt re-queued
    assert point_state("missing", "RUNNING") == "running"
    assert point_state("complete", "COMPLETING") == "done"
    assert point_state("interrupted", "CANCELLED by 0") == "killed"
    assert point_state("failed", "TIMEOUT") == "killed"
    assert point_state("failed", "FAILED") == "failed" and point_state("missing", "COMPLETED") == "failed"
    assert point_state("running", "CANCELLED", lock_host="node17") == "killed"   # stale lock of another node
    assert point_state("running", None, lock_host="node17") == "running"
    assert point_state("missing") == "missing" and point_state("no-summary") == "failed"


def test_sweep_folder_lock_is_the_run_folder_protocol(tmp_path):
    import os
    import subprocess
    import sys
    from pygrind.errors import RunFolderBusy
    from pygrind.runfolder import read_lock
    from pygrind.scaleup.status import SweepLock
    sd = tmp_path / "sw"
    sd.mkdir()
    with SweepLock(sd):
        assert read_lock(sd / "lock")["pid"] == os.getpid() and read_lock(sd / "lock")["state"] == "running"
        with SweepLock(sd):                      # re-entrant within the process
            pass
        assert (sd / "lock" / "run.lock").exists()
    assert read_lock(sd / "lock") is None
    _lock(sd / "lock", _dead_pid())              # a stale lock of a dead sweep is taken over
    with SweepLock(sd, timeout_s=1.0):
        assert read_lock(sd / "lock")["pid"] == os.getpid()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        _lock(sd / "lock", holder.pid)
        with pytest.raises(RunFolderBusy, match=rf"busy: pygrind pid {holder.pid}"):
            with SweepLock(sd, timeout_s=0.3):
                pass
        assert read_lock(sd / "lock")["pid"] == holder.pid       # a live holder's lock is left alone
    finally:
        holder.kill()
        holder.wait()


def test_sweep_result_table_save_plot_and_report(tmp_path):
    import re
    from matplotlib.figure import Figure
    from pygrind.scaleup.status import SweepResult, refresh_status
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 0.05)
    move_aside(sd / "points" / "J0.4")
    (sd / "points" / "J0.4").mkdir()
    (sd / "points" / "J0.4" / "summary.json").write_text(json.dumps({"status": "failed", "error": "engine: boom"}))
    res = SweepResult(sd, refresh_status(sd))
    t = res.table
    assert list(t["point"]) == ["J0.2", "J0.3", "J0.4"] and list(t["state"]) == ["done", "done", "failed"]
    assert {"run_dir", "lifter_mm", "wall_time_s", "balls.filling_J", "task_log"} <= set(t.columns)
    assert t.loc[2, "error"] == "engine: boom" and t.loc[2, "attempts"] == 1
    assert res.run_dir("J0.3") == sd / "points" / "J0.3"
    assert re.search(r"J0.4 +failed +points/J0.4 - engine: boom", res.report())
    json.dumps(res.to_dict())
    out = res.save(tmp_path / "copy")
    assert json.loads(out.read_text())["points"][2]["status"] == "failed"
    assert [Path(f).name for f in res.plot(tmp_path / "fig")] == ["sweep_points.png"]
    fig = Figure()
    ax = fig.subplots()
    assert res.plot(ax) is ax and len(ax.patches) >= 3


def test_scaleup_result_plots_without_pyplot(tmp_path):
    """ScaleupResult.plot draws through pygrind.figures: into a folder, into Axes, as new Figures;
    pyplot is never imported (a notebook's backend stays as it is)."""
    import subprocess
    import sys
    spec, sd = _synthetic_sweep(tmp_path, lambda p: 0.05, lifters=(8, 12))
    code = f"""
import sys
from pygrind.scaleup import scaleup
res = scaleup({str(sd)!r})
files = res.plot({str(tmp_path / 'figs')!r})
figs = res.plot()
from matplotlib.figure import Figure
fig = Figure()
axs = fig.subplots(1, 2)
res.plot(list(axs))
d = res.to_dict()
assert d["units"]["S_*_per_min"] == "1/min" and len(d["rows"]) == len(res.table)
for c in ("xE0_Jmm_per_kg", "Eb_J_per_kg", "S_per_min", "S_ci95_lo_per_min", "S_ci95_hi_per_min",
          "S_se_per_min", "rel_S", "rel_S_lo", "rel_S_hi", "austin_rel"):
    assert c in res.table.columns, c
assert set(res.survival.columns) >= set(["point", "lifter_mm", "t_min", "w1_rel"])
print(len(files), len(figs), len(axs[0].lines) > 0, "matplotlib.pyplot" in sys.modules)
"""
    import os
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["4", "4", "True", "False"]


def test_submit_and_status_with_stand_in_slurm_commands(tmp_path, monkeypatch):
    """--submit sends one array task per point not done, queued or running, and records the job;
    --status reads the tasks' states (stand-in sbatch/squeue/sacct here; tests/test_slurm.py has
    the real cluster)."""
    import stat
    from pygrind.scaleup.jobs import submit_sweep, sweep_status
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    scripts = {
        "sbatch": 'echo "$@" >> "$FAKE/sbatch.args"; n=$(cat "$FAKE/next" 2>/dev/null || echo 41); '
                  'echo $((n + 1)) > "$FAKE/next"; echo "$((n + 1));cluster"',
        "squeue": 'job=""; while [ $# -gt 0 ]; do [ "$1" = -j ] && job=$2; shift; done; '
                  'grep "^$job|" "$FAKE/queue" 2>/dev/null || { echo "slurm_load_jobs error: Invalid job id" >&2; exit 1; }',
        "sacct": 'echo "Slurm accounting storage is disabled" >&2; exit 1',
    }
    for name, body in scripts.items():
        (bin_ / name).write_text("#!/bin/sh\n" + body + "\n")
        (bin_ / name).chmod((bin_ / name).stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{bin_}:{os.environ['PATH']}")
    monkeypatch.setenv("FAKE", str(tmp_path))
    f = tmp_path / "s.toml"
    f.write_text('name = "fk"\n[vary]\n"balls.filling_J" = [0.2, 0.3, 0.4]\n[cluster]\nmax_parallel = 2\n')
    spec = load_sweep(f)
    sd = tmp_path / "sw"
    res = submit_sweep(spec, sd)
    assert res.submitted["job_id"] == "42" and res.submitted["points"] == {"0": "J0.2", "1": "J0.3", "2": "J0.4"}
    assert "--array=0,1,2%2" in (tmp_path / "sbatch.args").read_text()
    assert set(res.states.values()) == {"queued"}
    # task 0 finished its point, 1 runs, 2 was cancelled before it started
    _fake_complete(sd / "points" / "J0.2", spec.points[0].cfg, SyntheticSpec(rocks_per_size=2))
    (tmp_path / "queue").write_text("42|0|COMPLETED\n42|1|RUNNING\n42|2|CANCELLED\n")
    st = sweep_status(sd)
    assert st.states == {"J0.2": "done", "J0.3": "running", "J0.4": "killed"}
    assert str(sd.resolve() / "jobs" / "logs" / "pg-fk-42_2.out") in st.report()
    assert json.loads((sd / "sweep.json").read_text())["points"][2]["state"] == "killed"
    again = submit_sweep(spec, sd)
    assert again.submitted["points"] == {"2": "J0.4"} and "--array=2%2" in (tmp_path / "sbatch.args").read_text()
    # a job squeue forgot (MinJobAge) and no accounting: the folders tell
    (tmp_path / "queue").write_text("")
    st = sweep_status(sd)
    assert st.states == {"J0.2": "done", "J0.3": "missing", "J0.4": "missing"}
    assert submit_sweep(spec, sd).submitted["points"] == {"1": "J0.3", "2": "J0.4"}
