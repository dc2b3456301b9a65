"""Integration: the real LIGGGHTS on a tiny condition (well under a minute)."""
import json

import numpy as np
import pandas as pd
import pytest
from conftest import TINY_PROFILE, tiny_config

import pygrind
from pygrind.cli import main
from pygrind.engine.readers import read_snapshots
from pygrind.engine.runner import run_condition
from pygrind.errors import EngineError
from pygrind.quantities import mill_quantities
from pygrind.runfolder import RunSummary

pytestmark = pytest.mark.liggghts


def test_tiny_run_folder(tmp_path, liggghts):
    cfg = tiny_config()
    folder = pygrind.run(cfg, tmp_path / "run", profile=TINY_PROFILE)
    run = folder.path
    s = json.loads((run / "summary.json").read_text())
    assert RunSummary.read(run).to_dict() == s and folder.summary.status == "complete"
    assert s["status"] == "complete"
    assert s["engine"]["profile"] == TINY_PROFILE.to_dict() and s["engine"]["ranks_per_stage"] == {"settle": 1, "stabilize": 1, "rotate": 1}
    assert "[run]" not in (run / "config.toml").read_text()
    for f in ("config.toml", "settle.in", "rotate.in", "deck_columns.json", "meshes/drum.stl", "meshes/shell.stl",
              "meshes/lifters.stl", "log.settle", "log.rotate", "post/initial.dump", "post/particles.dump",
              "series.csv", "figures/charge_snapshot.png", "figures/mean_speed.png", "figures/power.png"):
        assert (run / f).exists(), f
    assert s["files"]["vtk_count"] >= 2
    assert s["engine"]["version"].startswith("LIGGGHTS-PUBLIC")
    # every requested particle was inserted, per type
    expected = [s["counts"]["n_balls_expected"]] + s["counts"]["rock_counts_expected"]
    assert [s["counts"]["per_type_inserted"][str(t)] for t in range(1, len(expected) + 1)] == expected
    # particles stay inside the drum in every snapshot
    for step, df in read_snapshots(run / "post" / "particles.dump"):
        r = np.hypot(df["x"], df["z"]) + df["radius"]
        assert r.max() < 0.1 + 1e-3 and df["y"].min() > 0 and df["y"].max() < 0.16
    ser = pd.read_csv(run / "series.csv")
    rot = ser[ser["stage"] == "rotate"]
    # power from the interval-mean torque (post/torque.txt); only the rows before the first complete
    # interval after the restart (at most two) have none, and the row of the run's last step when that
    # step ends no averaging interval (fix ave/time writes at multiples of the interval)
    assert len(rot) > 5 and np.isfinite(rot["power_W"].iloc[2:-1]).all()
    last_step = int(round(rot["t_s"].iloc[-1] / s["dt_s"]))
    every = int(round(cfg.sim.thermo_interval_s / s["dt_s"]))
    assert np.isfinite(rot["power_W"].iloc[-1]) == (last_step % every == 0)
    from pygrind.engine.logparse import parse_thermo_file
    th = parse_thermo_file(run / "log.rotate")
    single = th[list(th.columns)[5:]].sum(axis=1).to_numpy()
    # means over ~1000 steps scatter less than single-step samples (second halves: after the
    # start-up transient of the rotation)
    means = rot["torque_Nm"].dropna().to_numpy()
    assert np.std(means[len(means) // 2:]) < np.std(single[len(single) // 2:])
    # the charge resists rotation: mean torque opposes it, so the drive delivers positive power
    assert rot["power_W"].mean() > 0
    assert ser["mean_ball_speed_m_s"].max() > 0.05
    assert s["durations_s"]["stabilization"] == cfg.sim.stabilization_time_s


def test_stabilisation_on_both_ranks_then_the_record_beside_the_extractor(tmp_path, liggghts):
    """Two ranks with the extractor on one core: the stabilisation is a stage of its own on both
    ranks (stabilize.in, to a restart at the first dumped step), the record continues from it on one
    rank; the series, the snapshots and the lifters run on across the restart, and the energy books
    of the record close."""
    from pygrind.engine.profile import LiggghtsProfile
    cfg = tiny_config(sim={"stabilization_time_s": 0.1, "record_time_s": 0.1},
                      energy={"mode": "default", "samples_per_contact": 3})
    run = tmp_path / "split"
    s = pygrind.run(cfg, run, profile=LiggghtsProfile(n_ranks=2, progress=False)).summary.to_dict()
    assert s["status"] == "complete", s.get("error")
    assert s["engine"]["ranks_per_stage"] == {"settle": 2, "stabilize": 2, "rotate": 1}
    assert {"settle", "stabilize", "rotate"} <= set(s["wall_time_s"])
    cols = json.loads((run / "deck_columns.json").read_text())
    first = cols["energy"]["first_step"]
    assert cols["steps"]["settle"] + cols["steps"]["stabilize"] == first
    for f in ("stabilize.in", "log.stabilize", "post/stabilized.restart", "post/torque_stabilize.txt"):
        assert (run / f).exists(), f
    assert "Loop time of" in (run / "log.stabilize").read_text() and "on 2 procs" in (run / "log.stabilize").read_text()
    assert "on 1 procs" in (run / "log.rotate").read_text()
    # one rotation series over both stages: increasing times, no step twice, power throughout
    ser = pd.read_csv(run / "series.csv")
    rot = ser[ser["stage"] == "rotate"]
    t = rot["t_s"].to_numpy()
    dt_th = cfg.sim.thermo_interval_s
    assert np.all(np.diff(t) > 0) and np.diff(t).max() < 1.01 * dt_th
    assert t[0] < first * s["dt_s"] < t[-1]
    # the interval-mean power everywhere but where a run begins mid-interval (LIGGGHTS' thermo line at
    # a run's first step: the record's, as in a single deck's second run) and at the very ends
    from pygrind.engine.logparse import parse_thermo_file
    t_rec0 = parse_thermo_file(run / "log.rotate").iloc[0, 0] * s["dt_s"]
    p = rot["power_W"].to_numpy()[2:-1]
    assert np.all(np.isfinite(p) | (np.abs(t[2:-1] - t_rec0) < 0.5 * s["dt_s"]))
    assert np.nanmean(p) > 0
    # the snapshots of both stages in one file, in order, each particle inside the drum
    steps = [st for st, df in read_snapshots(run / "post" / "particles.dump")]
    assert steps == sorted(set(steps)) and steps[0] < first < steps[-1]
    # events are recorded from the first dumped step on, and the record's energy books close
    assert s["energy"]["events"] > 0
    bal = s["energy_balance"]
    assert abs(bal["closure"] - 1) < 0.03, bal
    # every file of the split run is pygrind's own: --overwrite may clear the folder
    from pygrind.runfolder import claim_run_dir, release_run_dir
    claim_run_dir(run, overwrite=True)
    assert sorted(p.name for p in run.iterdir()) == ["run.lock"]
    release_run_dir(run)


def test_liggghts_error_is_quoted_and_folder_kept(tmp_path, liggghts):
    cfg = tiny_config()
    # a launcher that runs liggghts on a deck with a command LIGGGHTS rejects
    from pygrind.engine import runner
    runner.prepare_run(cfg, tmp_path / "bad", mill_quantities(cfg), TINY_PROFILE)
    (tmp_path / "bad" / "settle.in").write_text("atom_style granular\nthis_is_not_a_command\n")
    with pytest.raises(EngineError) as e:
        runner.execute_stage(TINY_PROFILE, tmp_path / "bad", "settle.in", "log.settle", 10, 0, 1e-5, "settle")
    assert "ERROR" in str(e.value) and "log.settle" in str(e.value)
    assert (tmp_path / "bad" / "config.toml").exists() and (tmp_path / "bad" / "log.settle").exists()


def test_missing_engine_gives_install_hint(tmp_path):
    cfg = tiny_config()
    with pytest.raises(EngineError, match="apt-get install"):
        run_condition(cfg, tmp_path / "r", profile=TINY_PROFILE.with_(executable="liggghts-not-installed-xyz"))
    assert (tmp_path / "r" / "settle.in").exists()


def test_cli_set_unknown_key_fails(capsys):
    assert main(["run", "--set", "mill.speedfraction=0.5"]) == 2
    assert "unknown key mill.speedfraction" in capsys.readouterr().err


def test_cli_config_defaults(capsys):
    assert main(["config", "--defaults"]) == 0
    out = capsys.readouterr().out
    assert "speed_fraction = 0.7" in out and "filling_J = 0.2" in out


def _processes_in(folder) -> list[int]:
    """Pids of this machine's processes whose working directory is `folder` (LIGGGHTS runs there)."""
    import os
    want, pids = os.path.realpath(folder), []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.path.realpath(f"/proc/{d}/cwd") == want:
                    pids.append(int(d))
            except OSError:
                pass
    return pids


@pytest.mark.parametrize("when", ["before_start", "while_running"])
def test_engine_stopped_when_extractor_dies(tmp_path, liggghts, when):
    """LIGGGHTS would block forever on a FIFO nobody reads: a dead extractor stops the engine, with an
    error naming the extractor, and the folder keeps what was written. The companion dies either
    before LIGGGHTS has written anything (the watcher may stop it before its log exists: only the
    screen file, which pygrind opens first, is certain) or once LIGGGHTS has written its log (which
    then stays). Nothing here depends on which process reaches the disk first."""
    import subprocess
    import sys

    from pygrind.engine import runner
    cfg = tiny_config(sim={"settle_time_s": 2.0})
    run = tmp_path / "w"
    deck = runner.prepare_run(cfg, run, mill_quantities(cfg), TINY_PROFILE).deck
    code = ("import sys" if when == "before_start" else
            "import os, sys, time\n"
            "t = time.time() + 120\n"
            "while time.time() < t and not (os.path.exists('log.settle') and os.path.getsize('log.settle') > 0):\n"
            "    time.sleep(0.05)")
    companion = subprocess.Popen([sys.executable, "-c", code + "\nsys.exit(3)"], cwd=run)
    if when == "before_start":
        companion.wait()
    with pytest.raises(EngineError, match=r"extractor exited \(code 3\)"):
        runner.execute_stage(TINY_PROFILE, run, "settle.in", "log.settle", deck.steps["settle"], 0,
                             1e-5, "settle", companion=companion)
    assert companion.returncode == 3
    assert not _processes_in(run)                                  # LIGGGHTS was stopped
    assert not (run / "post" / "settled.restart").exists()         # ... before the stage ended
    assert (run / "settle.in").exists() and (run / "log.settle.screen").exists()
    if when == "while_running":
        assert (run / "log.settle").stat().st_size > 0              # the log written so far is kept


def test_sigterm_keeps_everything(tmp_path, liggghts):
    """A killed run (SIGTERM) stops LIGGGHTS, closes energy.h5 as incomplete and says so in summary.json."""
    import signal
    import subprocess
    import sys
    import time

    import h5py
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "pygrind", "run", "--no-progress", "--out", str(out),
           "--set", "rock.top_size_mm=9.44", "--np", "1", "--set", "sim.settle_time_s=0.1",
           "--set", "sim.stabilization_time_s=0.0", "--set", "sim.record_time_s=5.0"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "log.rotate").exists():
        time.sleep(0.5)
    time.sleep(4)
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=120)
    assert p.returncode == 130
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted"
    with h5py.File(out / "energy.h5") as f:
        assert not f.attrs["complete"] and f["events"]["particle_id"].shape[0] > 0
    assert not (out / "energy.h5.part").exists()
    assert (out / "rotate.in").exists() and (out / "log.rotate").exists()
    left = subprocess.run(["pgrep", "-f", f"{out}"], capture_output=True, text=True).stdout.split()
    assert left == []
