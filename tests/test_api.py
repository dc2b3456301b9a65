"""The library interface: RunFolder, pygrind.rate -> RateResult, solve_kinetics / solve_liberation,
the CLI's registration and material defaults; one real-LIGGGHTS run of examples/api_walkthrough.py."""
import argparse
import dataclasses
import importlib.util
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

import pygrind
from pygrind.breakage.histories import load_histories
from pygrind.breakage.synthetic import SyntheticSpec, synthetic_data, write_synthetic
from pygrind.cli import rate as rate_commands
from pygrind.config import dump_toml
from pygrind.energy.store import write_energy
from pygrind.errors import UserError
from pygrind.geometry import DrumGeometry
from pygrind.kinetics.fit import predict
from pygrind.kinetics.model import BreakageParams, RateParams, sqrt2_sieves

ROOT = Path(__file__).resolve().parents[1]


def synthetic_run(path: Path, two_classes: bool = False, status: str = "complete", complete: bool = True) -> Path:
    """A run folder without LIGGGHTS: synthetic energy.h5, config.toml, summary.json, series.csv."""
    p, e, a = synthetic_data(SyntheticSpec(rocks_per_size=8, rate_per_s=40, median_J_per_kg=0.1, sigma_ln=1.0,
                                           seed=12))
    if two_classes:                               # the second half of the rocks one sqrt(2) class down
        sc = np.asarray(p["size_class"]).copy()
        rocks = np.flatnonzero(sc >= 0)
        sc[rocks[len(rocks) // 2:]] = 1
        p["size_class"] = sc
    path.mkdir(parents=True)
    write_energy(path / "energy.h5", p, e, a)
    if not complete:
        import h5py
        with h5py.File(path / "energy.h5", "a") as f:
            f.attrs["complete"] = False
    cfg = pygrind.MillConfig().replace(name="synthetic", energy={"mode": "default"})
    (path / "config.toml").write_text(dump_toml(cfg))
    (path / "summary.json").write_text(json.dumps({"status": status, "condition": cfg.to_dict()}))
    pd.DataFrame({"t_s": [0.0, 0.01], "stage": ["settle", "rotate"], "power_W": [np.nan, 12.5]}) \
        .to_csv(path / "series.csv", index=False)
    return path


# ---------------------------------------------------------------- RunFolder
def test_run_folder_reads_what_the_run_wrote(tmp_path):
    run = pygrind.RunFolder(synthetic_run(tmp_path / "run"))
    assert run.config.name == "synthetic" and run.config.energy.mode == "default"
    assert run.summary.status == "complete" and run.complete
    assert list(run.series.columns) == ["t_s", "stage", "power_W"] and run.series["power_W"].iloc[1] == 12.5
    data = run.energy()
    assert len(data.events) > 0 and data.attrs["complete"]
    h, ref = run.histories(), load_histories(tmp_path / "run")
    assert h.n_events == ref.n_events > 0 and np.array_equal(h.ev_E, ref.ev_E)
    assert run.histories("normal").ev_E.sum() < h.ev_E.sum()
    assert run.histories(wall_share=0.0).n_events < h.n_events


def test_run_folder_errors_and_status(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        pygrind.RunFolder(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="not a run folder: none of config.toml, summary.json, energy.h5"):
        pygrind.RunFolder(tmp_path / "empty")
    write_synthetic(tmp_path / "energy_only", rocks_per_size=2, seed=1)
    only = pygrind.RunFolder(tmp_path / "energy_only")
    assert not only.complete and only.status == "no-summary"
    with pytest.raises(UserError, match="config.toml does not exist"):
        only.config
    bad = pygrind.RunFolder(synthetic_run(tmp_path / "interrupted", status="interrupted"))
    assert bad.status == "interrupted" and not bad.complete
    part = pygrind.RunFolder(synthetic_run(tmp_path / "partial", complete=False))
    assert part.status == "energy-incomplete" and not part.complete


# ---------------------------------------------------------------- rate
def _cli_rate(run: Path, *argv) -> dict:
    p = argparse.ArgumentParser()
    rate_commands.register(p.add_subparsers())
    a = p.parse_args(["rate", str(run), *argv])
    assert a.func(a) == 0
    return json.loads((run / "analysis" / "rate.json").read_text())


def test_rate_result_is_what_the_cli_writes(tmp_path, capsys):
    run = synthetic_run(tmp_path / "run", two_classes=True)
    cli = _cli_rate(run, "--no-weakening", "--block-s", "1.0")
    res = pygrind.rate(str(run), pygrind.Material(), block_s=1.0)
    d = res.to_dict()
    assert list(d) == list(cli)
    assert {k: v for k, v in d.items() if k != "figures"} == {k: v for k, v in cli.items() if k != "figures"}
    assert json.loads(res.to_json()) == d
    assert capsys.readouterr().out.startswith(res.report())
    # the table: one row per class, the headline and the secondary estimators, units in the names
    t = res.table
    assert list(t.index) == [0, 1] and t.index.name == "size_class"
    for c, row in t.iterrows():
        hd = next(r for r in cli["headline"] if r["size_class"] == c)
        assert row["S_per_min"] == hd["no_weakening"]["S_per_min"] == res.S(c)
        assert row["S_ci95_low_per_min"] < row["S_per_min"] < row["S_ci95_high_per_min"]
        sec = next(r for r in cli["classes"] if r["size_class"] == c)
        assert row["S_eq320_per_min"] == sec["S_eq320"] and row["S_slope_per_min"] == sec["S_slope"]
    assert all(c.endswith(("_per_min", "_mm", "_drift", "_converged")) or c == "n_rocks" for c in t.columns)
    assert "S_weak_per_min" not in t.columns and np.isnan(t["S_slope_weak_per_min"]).all()
    assert t.loc[0, "size_mm"] == pytest.approx(6.675) and t.loc[1, "size_mm"] == pytest.approx(6.675 / 2 ** 0.5)


def test_rate_from_histories_run_folder_and_errors(tmp_path):
    run = pygrind.RunFolder(synthetic_run(tmp_path / "run"))
    full = run.rate()                                  # = pygrind.rate(run): no weakening by default
    assert full.rival["energy_basis"] == "normal" and full.energy_complete is True and full.warning is None
    assert "S_weak_per_min" not in full.table.columns and full.material == pygrind.Material()
    bare = pygrind.rate(run.histories())
    assert bare.S() == full.S() and bare.rival is None and bare.energy_complete is None
    assert bare.run_dir == str(run.path) and bare.to_dict()["headline_rival_basis"] is None
    assert "normal energy basis" not in bare.report() and "normal energy basis" in full.report()
    with pytest.raises(UserError, match="wall_share"):
        pygrind.rate(run.histories(), wall_share=0.5)
    with pytest.raises(UserError, match="size class 3 was not analysed"):
        full.S(3)
    with pytest.raises(UserError, match="gamma_D = None"):
        full.S(weakening=True)
    assert pygrind.rate(run, classes=0).table.shape[0] == 1
    part = pygrind.rate(synthetic_run(tmp_path / "partial", complete=False))
    assert part.energy_complete is False and "interrupted" in part.warning


def test_rate_save_and_plot(tmp_path):
    run = pygrind.RunFolder(synthetic_run(tmp_path / "run"))
    res = pygrind.rate(run, pygrind.Material(gamma_D=2.0))
    path = res.save()                                  # default: RUN_DIR/analysis
    assert path == run.path / "analysis" / "rate.json"
    saved = json.loads(path.read_text())
    assert saved == res.to_dict() and [Path(f).name for f in saved["figures"]] == ["first_order.png", "survival.png"]
    assert all(Path(f).stat().st_size > 1000 for f in saved["figures"])
    row = res.table.loc[0]
    assert row["S_weak_per_min"] == saved["headline"][0]["weakening"]["S_per_min"] == res.S(weakening=True)
    assert row["S_weak_per_min"] > row["S_per_min"] and row["S_slope_weak_per_min"] == saved["classes"][0]["S_slope_weak"]
    fig = Figure()
    ax = fig.subplots()
    assert res.plot(ax) is ax and len(ax.lines) >= 4 and ax.get_yscale() == "log"
    figs = res.plot()
    assert len(figs) == 2 and all(isinstance(f, Figure) and f.axes[0].lines for f in figs)
    a1, a2 = Figure().subplots(1, 2)
    res.plot((a1, a2))
    assert a1.get_title().startswith("First-order") and a2.lines
    with pytest.raises(TypeError, match="plot target"):
        res.plot(42)
    anonymous = pygrind.rate(dataclasses.replace(run.histories(), source=""))     # histories of no folder
    assert anonymous.run_dir is None
    with pytest.raises(UserError, match="give a folder"):
        anonymous.save()


# ---------------------------------------------------------------- CLI registration and material defaults
def test_material_options_take_their_defaults_from_material():
    p = argparse.ArgumentParser()
    rate_commands.register(p.add_subparsers())
    a = p.parse_args(["rate", "somewhere"])
    assert rate_commands.material_from_args(a) == pygrind.Material(gamma_D=rate_commands.CLI_GAMMA_D)
    helptext = p._subparsers._group_actions[0].choices["rate"].format_help()
    d = pygrind.Material()
    for flag, name, _ in rate_commands.MATERIAL_FLAGS:
        assert getattr(a, flag[2:]) is None                  # an omitted flag leaves the field at its default
        assert f"(default {getattr(d, name):g})" in " ".join(helptext.split())
    a = p.parse_args(["rate", "x", "--Einf", "3", "--no-weakening"])
    m = rate_commands.material_from_args(a)
    assert (m.strength, m.Einf_J_per_kg, m.x0f_mm, m.chi, m.gamma_D) == ("size", 3.0, d.x0f_mm, d.chi, None)


def test_cli_runs_a_chosen_set_of_commands(tmp_path, capsys):
    from pygrind import cli
    from pygrind.cli import grind as grind_commands
    p = cli.build_parser([grind_commands.register])
    assert set(p._subparsers._group_actions[0].choices) == {"grind"}
    assert set(cli.build_parser()._subparsers._group_actions[0].choices) >= {"run", "rate", "grind", "kinetics"}
    before = cli.build_parser
    assert grind_commands.main(["grind", "--report", "--out", str(tmp_path)]) == 2
    assert cli.build_parser is before
    err = capsys.readouterr().err
    assert err.startswith("pygrind: error: --report needs --out") and err.count("\n") == 1


def test_top_level_names_and_subpackages():
    for name in pygrind.__all__:
        assert getattr(pygrind, name) is not None
    import pygrind.kinetics.model as km  # the functions do not shadow the packages
    import pygrind.liberation.model as lm
    assert km.sqrt2_sieves and lm.SizeGradeModel
    with pytest.raises(UserError, match="condition: a MillConfig"):
        pygrind.run(42, None)


# ---------------------------------------------------------------- kinetics and liberation
def test_solve_kinetics_from_object_and_file(tmp_path):
    x, t = sqrt2_sieves(0.59, 9), np.array([0.0, 1.0, 4.0, 16.0])
    rate, brk = RateParams(0.2, 0.7), BreakageParams(0.5, 0.7, 3.0)
    spec = pygrind.KineticsSpec(x, rate, brk, np.eye(9)[0], t)
    k = pygrind.solve_kinetics(spec)
    assert np.allclose(k.w, predict(x, rate, brk, np.eye(9)[0], t), atol=1e-12)
    assert np.allclose(k.table.groupby("time_min")["mass_fraction"].sum(), 1.0)
    assert list(k.p80.columns) == ["time_min", "P80_mm"] and k.p80["P80_mm"].is_monotonic_decreasing
    with pytest.raises(UserError, match="give a folder"):
        k.save()
    d = k.save(tmp_path / "k")
    assert json.loads((d / "summary.json").read_text()) == json.loads(json.dumps(k.summary))
    assert pd.read_csv(d / "size_distribution.csv").shape == k.table.shape
    assert (d / "size_distributions.png").stat().st_size > 1000 and not (d / "fit.json").exists()
    ax = Figure().subplots()
    k.plot(ax)
    assert len(ax.lines) == t.size and ax.get_xscale() == "log"
    f = pygrind.solve_kinetics(ROOT / "examples" / "kinetics_feed.toml")
    assert f.source == ROOT / "examples" / "kinetics_feed.toml" and f.fit is None
    assert f.report().splitlines()[0].startswith("rate law: x0 = the top class")
    with pytest.raises(UserError, match="KineticsSpec or the path"):
        pygrind.solve_kinetics({"sizes": {}})


def test_solve_liberation_leaves_the_spec_and_gives_tables(tmp_path):
    spec = pygrind.load_liberate_spec(ROOT / "examples" / "liberate_middling.toml")
    spec = dataclasses.replace(spec, times_min=np.arange(0.0, 65.0, 4.0))
    r = pygrind.solve_liberation(spec, target=0.5)
    assert spec.target_liberation == 0.8 and r.spec.target_liberation == 0.5 == r.target.target_liberation
    tab = r.table
    assert list(tab.columns) == ["time_min", "degree_of_liberation", "P_passing_mm", "total_mass", "mineral_mass"]
    assert tab["degree_of_liberation"].is_monotonic_increasing and np.allclose(tab["total_mass"], 1.0)
    assert np.allclose(r.size_grade.groupby("time_min")["mass_fraction"].sum(), 1.0)
    assert np.interp(r.target.time_min, tab.time_min, tab.degree_of_liberation) == pytest.approx(0.5, abs=0.03)
    assert "time to 50% liberation" in r.report()
    axes = Figure().subplots(1, 5)
    r.plot(axes)
    assert axes[0].lines and axes[1].patches and axes[3].get_ylim() == (0.0, 1.0)
    files = r.plot(tmp_path / "figs")
    assert [Path(f).name for f in files] == ["size_distributions.png", "grade_by_size.png", "andrews_mika.png",
                                             "liberation.png"]
    r.save(tmp_path / "o", figures=False)
    saved = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert saved["target"]["liberation"] == 0.5 and (tmp_path / "o" / "liberation.csv").exists()


# ---------------------------------------------------------------- the walk-through, with LIGGGHTS
@pytest.mark.liggghts
def test_walkthrough_runs_condition_to_kinetics(tmp_path, liggghts, capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("api_walkthrough", ROOT / "examples" / "api_walkthrough.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    # derive once: within pygrind.run (this process; the extractor is a process of its own that
    # reads the folder) the drum geometry is built from the condition exactly once
    in_run, built = [False], []
    from_config, api_run = DrumGeometry.from_config.__func__, pygrind.run

    def counted(cls, cfg):
        built.append(in_run[0])
        return from_config(cls, cfg)

    def traced_run(*a, **kw):
        in_run[0] = True
        try:
            return api_run(*a, **kw)
        finally:
            in_run[0] = False
    monkeypatch.setattr(DrumGeometry, "from_config", classmethod(counted))
    monkeypatch.setattr(pygrind, "run", traced_run)
    run, S, k = mod.main(tmp_path)
    assert built.count(True) == 1, f"pygrind.run built the drum geometry {built.count(True)} times"
    assert run.complete and run.config.energy.mode == "default" and len(run.energy().recorded()) > 0
    saved = json.loads((run.path / "analysis" / "rate.json").read_text())
    assert saved["energy_complete"] is True and saved["headline"][0]["size_class"] == 0
    assert list(S.table.index) == sorted(run.histories().classes().tolist())
    assert S.S() > 0 and k.summary["S_per_min"][0] == pytest.approx(S.S())
    assert k.spec.sieves_mm[0] == pytest.approx(9.44)
    assert (tmp_path / "kinetics" / "summary.json").exists()
    out = capsys.readouterr().out
    assert "S_per_min" in out and "P80_mm" in out
