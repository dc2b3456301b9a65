"""Hostile-but-realistic use of the command line: every bad input gives one line on stderr (no
traceback), exit code 2, and leaves what was there before untouched (the folder tree hashed before
and after).  The CLI runs in-process (pygrind.cli.main) on synthetic run folders; only the SIGKILL
test needs LIGGGHTS."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from pygrind.breakage.synthetic import write_synthetic
from pygrind.cli import main
from pygrind.config import MillConfig, dump_toml
from pygrind.runfolder import LOCK_FILE

SMALL = ["--set", "mill.diameter_mm=80", "--set", "mill.length_mm=40", "--set", "balls.diameter_mm=12",
         "--set", "rock.top_size_mm=4", "--set", "rock.n_sizes=1", "--set", "mill.lifter_height_mm=6",
         "--set", "sim.settle_time_s=0.05", "--set", "sim.stabilization_time_s=0.05",
         "--set", "sim.record_time_s=0.1", "--np", "1", "--no-progress"]
ROOT = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------- helpers
def tree_hash(root: Path) -> str:
    """Hash of a folder tree: names, kinds, link targets and file contents (links never followed)."""
    h = hashlib.sha256()
    for dirpath, dirs, files in os.walk(root, followlinks=False):
        dirs.sort()
        for name in sorted(dirs + files):
            p = Path(dirpath) / name
            h.update(str(p.relative_to(root)).encode())
            if p.is_symlink():
                h.update(b"L" + os.readlink(p).encode())
            elif p.is_file():
                h.update(b"F" + p.read_bytes())
            else:
                h.update(b"D")
    return h.hexdigest()


def cli(argv, capsys) -> tuple[int, str, str]:
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:           # argparse's own refusals
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_clean_error(rc, err, code=2, match=None):
    assert "Traceback" not in err, err
    assert rc == code, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("usage:", "       "))]
    errors = [ln for ln in lines if "error" in ln]
    assert len(errors) == 1, err
    if match:
        assert match in err, err


def synthetic_run(path: Path, complete: bool = True, status: str = "complete") -> Path:
    write_synthetic(path, rocks_per_size=3, rate_per_s=30, median_J_per_kg=0.1, sigma_ln=1.0, seed=3)
    if not complete:
        with h5py.File(path / "energy.h5", "a") as f:
            f.attrs["complete"] = False
    cfg = MillConfig().replace(name="synthetic", energy={"mode": "default"})
    (path / "config.toml").write_text(dump_toml(cfg))
    (path / "summary.json").write_text(json.dumps({"status": status, "condition": cfg.to_dict()}))
    return path


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Every bad file and folder the cases use, made once."""
    w = tmp_path_factory.mktemp("world")
    synthetic_run(w / "run")
    (w / "folder.toml").mkdir()
    (w / "binary.toml").write_bytes(bytes(range(256)) * 8)
    (w / "utf16.toml").write_bytes('name = "x"\n[mill]\nspeed_fraction = 0.5\n'.encode("utf-16"))
    (w / "big.toml").write_text("# padding\n" * 150_000)
    (w / "empty.toml").write_text("")
    (w / "nan_int.toml").write_text("[rock]\nn_sizes = nan\n")
    (w / "inf_int.toml").write_text("[mill]\nn_lifters = inf\n")
    (w / "str_num.toml").write_text('[mill]\ndiameter_mm = "big"\n')
    (w / "bad_toml.toml").write_text("[mill\n")
    (w / "launcher.toml").write_text('[run]\nlauncher = "touch /tmp/pygrind-pwned"\n')
    h5 = (w / "run" / "energy.h5").read_bytes()
    for name, data in (("truncated", h5[: len(h5) // 2]), ("garbage", b"not hdf5 at all" * 100),
                       ("empty", b"")):
        (w / name).mkdir()
        (w / name / "energy.h5").write_bytes(data)
    (w / "noenergy").mkdir()
    (w / "noenergy" / "config.toml").write_text(dump_toml(MillConfig()))
    (w / "h5dir" / "energy.h5").mkdir(parents=True)
    synthetic_run(w / "nocol")
    with h5py.File(w / "nocol" / "energy.h5", "a") as f:
        del f["events"]["energy_J_per_kg"]
    synthetic_run(w / "killed")
    (w / "killed" / LOCK_FILE).write_text(json.dumps({"pid": _dead_pid(), "host": socket.gethostname(),
                                                      "started_at": "2026-01-01T00:00:00"}))
    synthetic_run(w / "linked")
    (w / "outside").mkdir()
    (w / "linked" / "analysis").symlink_to(w / "outside")
    _specs(w)
    (w / "grind").mkdir()
    (w / "grind" / "state.json").write_text("{not json")
    (w / "grind2").mkdir()
    (w / "grind2" / "state.json").write_text('["a list"]')
    (w / "sw").mkdir()
    (w / "sw" / "sweep.json").write_text("{not json")
    (w / "sweepdir.toml").mkdir()
    (w / "sweepbad.toml").write_text("[[points\n")
    return w


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _specs(w: Path) -> None:
    good_k = (ROOT / "examples" / "kinetics_feed.toml").read_text()
    good_l = (ROOT / "examples" / "liberate_feed.toml").read_text()
    for name, old, new in (("k_str", "A_per_min = ", 'A_per_min = "fast" #'),
                           ("k_nan", "n = ", "n = nan #"), ("k_inf", "n = ", "n = inf #"),
                           ("k_big", "n = ", "n = 100000 #"), ("k_neg", "n = ", "n = -3 #")):
        assert old in good_k, (name, old)
        (w / f"{name}.toml").write_text(good_k.replace(old, new, 1))
    (w / "k_dt.toml").write_text(good_k + "\n[time]\nt_end_min = 64\ndt_min = 1e-4\n"
                                 if "[time]" not in good_k else _set_time(good_k))
    (w / "l_dt.toml").write_text(_set_time(good_l))
    (w / "l_str.toml").write_text(good_l.replace("delta0 = ", 'delta0 = "x" #', 1))
    (w / "l_ndlib.toml").write_text(good_l.replace("eta = ", "eta = nan #", 1))


def _set_time(text: str) -> str:
    out, skip = [], False
    for ln in text.splitlines():
        if ln.strip().startswith("["):
            skip = ln.strip() == "[time]"
            if skip:
                out += ["[time]", "t_end_min = 64.0", "dt_min = 1e-4"]
                continue
        if not skip:
            out.append(ln)
    if "[time]" not in text:
        out += ["[time]", "t_end_min = 64.0", "dt_min = 1e-4"]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- the cases
def _cases():
    R = "{w}/run"
    c = []
    # configuration files and --set values
    for f, m in (("folder.toml", "is a folder"), ("binary.toml", "not"), ("utf16.toml", "not"),
                 ("big.toml", "larger than"), ("nan_int.toml", "rock.n_sizes"), ("inf_int.toml", "mill.n_lifters"),
                 ("str_num.toml", "mill.diameter_mm"), ("bad_toml.toml", "invalid TOML"), ("missing.toml", "does not exist")):
        c.append((f"config:{f}", ["config", "{w}/" + f], m))
    c.append(("config:/dev/zero", ["config", "/dev/zero"], "not a regular file"))
    for kv, m in (("sim.dt_fraction=1e-300", "sim.dt_fraction"), ("rock.n_sizes=nan", "rock.n_sizes"),
                  ("rock.n_sizes=inf", "rock.n_sizes"), ("rock.n_sizes=1e300", "rock.n_sizes"),
                  ("mill.n_lifters=2.5", "mill.n_lifters"), ("sim.seed=-1", "sim.seed"),
                  ("mill.diameter_mm=nan", "mill.diameter_mm"), ("energy.mode=fast", "energy.mode"),
                  ("run.launcher=evil", "machine settings"), ("name=a;b", "name"), ("mill=3", "section.key")):
        c.append((f"config --set {kv}", ["config", "--set", kv], m))
    # run: refused before anything runs (no LIGGGHTS needed)
    c.append(("run into a finished run", ["run", *SMALL, "--out", R], "already holds a run folder"))
    c.append(("run into a file", ["run", *SMALL, "--out", R + "/config.toml"], "is a file"))
    c.append(("run into a killed run", ["run", *SMALL, "--out", "{w}/killed"], "already holds"))
    c.append(("run --overwrite over foreign files", ["run", *SMALL, "--overwrite", "--out", "{w}/noenergy/.."],
              "did not write"))
    c.append(("run 10 m mill", ["run", "--set", "mill.diameter_mm=10000", "--set", "mill.length_mm=10000",
                                "--out", "{w}/huge"], "without --force"))
    c.append(("run dt_fraction 1e-300", ["run", "--set", "sim.dt_fraction=1e-300", "--out", "{w}/dt"],
              "sim.dt_fraction"))
    c.append(("run --np 0", ["run", *SMALL[:-3], "--np", "0", "--out", "{w}/np0"], "--np"))
    c.append(("run config folder", ["run", "{w}/folder.toml", "--out", "{w}/cf"], "is a folder"))
    # energy
    for name, argv, m in (("energy --size-class 99", ["energy", R, "--size-class", "99"], "size"),
                          ("energy --size-class -5", ["energy", R, "--size-class", "-5"], "size"),
                          ("energy truncated", ["energy", "{w}/truncated"], "HDF5"),
                          ("energy garbage", ["energy", "{w}/garbage"], "HDF5"),
                          ("energy empty file", ["energy", "{w}/empty"], "HDF5"),
                          ("energy no file", ["energy", "{w}/noenergy"], "does not exist"),
                          ("energy h5 is a folder", ["energy", "{w}/h5dir"], "energy.h5"),
                          ("energy missing column", ["energy", "{w}/nocol"], "energy_J_per_kg"),
                          ("energy missing folder", ["energy", "{w}/nowhere"], "does not exist"),
                          ("energy killed run", ["energy", "{w}/killed"], "killed")):
        c.append((name, argv, m))
    # rate
    for name, argv, m in (("rate truncated", ["rate", "{w}/truncated"], "HDF5"),
                          ("rate garbage", ["rate", "{w}/garbage"], "HDF5"),
                          ("rate missing column", ["rate", "{w}/nocol"], "energy_J_per_kg"),
                          ("rate no energy", ["rate", "{w}/noenergy"], "does not exist"),
                          ("rate missing folder", ["rate", "{w}/nowhere"], "does not exist"),
                          ("rate --class 99", ["rate", R, "--class", "99"], "size class 99"),
                          ("rate --block-s -1", ["rate", R, "--block-s", "-1"], "--block-s"),
                          ("rate --block-s nan", ["rate", R, "--block-s", "nan"], "--block-s"),
                          ("rate --wall-share 2", ["rate", R, "--wall-share", "2"], "wall share"),
                          ("rate --gammaD nan", ["rate", R, "--gammaD", "nan"], "gamma_D"),
                          ("rate --gammaD -1", ["rate", R, "--gammaD", "-1"], "gamma_D"),
                          ("rate --xE0 inf", ["rate", R, "--xE0", "inf"], "xE0"),
                          ("rate --M 5", ["rate", R, "--M", "5"], "M"),
                          ("rate --Eb and --Einf", ["rate", R, "--Eb", "8", "--Einf", "3"], "exclude"),
                          ("rate --class abc", ["rate", R, "--class", "abc"], "invalid int"),
                          ("rate killed run", ["rate", "{w}/killed"], "killed run"),
                          ("rate analysis is a link", ["rate", "{w}/linked"], "symbolic link")):
        c.append((name, argv, m))
    # replay
    for name, argv, m in (("replay --n-times 0", ["replay", R, "--seed", "1", "--n-times", "0"], "--n-times"),
                          ("replay --n-times 1", ["replay", R, "--seed", "1", "--n-times", "1"], "--n-times"),
                          ("replay --n-times huge", ["replay", R, "--seed", "1", "--n-times", "1000000000"],
                           "--n-times"),
                          ("replay --seed -1", ["replay", R, "--seed", "-1"], "--seed"),
                          ("replay --class 99", ["replay", R, "--seed", "1", "--class", "99"], "size class 99"),
                          ("replay truncated", ["replay", "{w}/truncated", "--seed", "1"], "HDF5"),
                          ("replay killed", ["replay", "{w}/killed", "--seed", "1"], "killed")):
        c.append((name, argv, m))
    # kinetics / liberate specs
    for name, spec, m in (("kinetics str", "k_str", "A_per_min"), ("kinetics n nan", "k_nan", "n"),
                          ("kinetics n inf", "k_inf", "n"), ("kinetics n 1e5", "k_big", "n"),
                          ("kinetics n -3", "k_neg", "n"), ("kinetics dt 1e-4", "k_dt", "time grid"),
                          ("kinetics folder", "folder", "is a folder"), ("kinetics binary", "binary", "not"),
                          ("kinetics missing", "missing", "does not exist")):
        c.append((name, ["kinetics", "{w}/" + spec + ".toml", "--out", "{w}/kout"], m))
    for name, spec, m in (("liberate dt 1e-4", "l_dt", "time grid"), ("liberate str", "l_str", "delta0"),
                          ("liberate eta nan", "l_ndlib", "eta"), ("liberate /dev/zero", "/dev/zero", "regular")):
        path = spec if spec.startswith("/") else "{w}/" + spec + ".toml"
        c.append((name, ["liberate", path, "--out", "{w}/lout", "--no-figures"], m))
    c.append(("liberate target nan", ["liberate", str(ROOT / "examples" / "liberate_feed.toml"), "--out",
                                      "{w}/lout2", "--target-liberation", "nan"], "liberation"))
    # grind and sweep state
    c.append(("grind corrupt state", ["grind", "--report", "--out", "{w}/grind"], "state.json"))
    c.append(("grind state a list", ["grind", "--report", "--out", "{w}/grind2"], "state.json"))
    c.append(("grind resume corrupt", ["grind", *SMALL[:-3], "--out", "{w}/grind"], "state.json"))
    c.append(("sweep spec folder", ["sweep", "{w}/sweepdir.toml", "--list"], "is a folder"))
    c.append(("sweep spec bad TOML", ["sweep", "{w}/sweepbad.toml", "--list"], "invalid TOML"))
    c.append(("sweep spec missing", ["sweep", "{w}/nosweep.toml", "--list"], "does not exist"))
    c.append(("scaleup not a sweep", ["scaleup", "{w}/run"], "sweep"))
    c.append(("scaleup corrupt sweep.json", ["scaleup", "{w}/sw"], "not valid JSON"))
    return c


CASES = _cases()


@pytest.mark.parametrize("name,argv,match", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(world, capsys, name, argv, match):
    before = tree_hash(world)
    rc, out, err = cli([a.format(w=world) for a in argv], capsys)
    assert_clean_error(rc, err, match=match)
    assert tree_hash(world) == before, f"{name} changed the folder"


# ----------------------------------------------------------------------------- what works must work
def test_empty_config_is_the_defaults_with_a_note(world, capsys):
    with pytest.warns(UserWarning, match="empty"):
        rc, out, err = cli(["config", world / "empty.toml"], capsys)
    assert rc == 0 and 'name = "base"' in out


def test_a_condition_launcher_is_never_executed(world, capsys, tmp_path):
    with pytest.warns(UserWarning, match="never executes"):
        rc, out, err = cli(["config", world / "launcher.toml"], capsys)
    assert rc == 0 and "touch" not in out and not Path("/tmp/pygrind-pwned").exists()


def test_rate_of_the_energy_file_itself_and_of_an_incomplete_one(tmp_path, capsys):
    run = synthetic_run(tmp_path / "r", complete=False)
    rc, out, err = cli(["rate", run / "energy.h5", "--no-weakening", "--json"], capsys)
    assert rc == 0 and "Traceback" not in err and "complete = False" in err
    d = json.loads((run / "analysis" / "rate.json").read_text())
    assert d["energy_complete"] is False and d["run_dir"] == str(run)


def test_two_rates_with_other_materials_keep_both(tmp_path, capsys):
    run = synthetic_run(tmp_path / "r")
    assert cli(["rate", run, "--no-weakening", "--json"], capsys)[0] == 0
    rc, out, err = cli(["rate", run, "--no-weakening", "--xE0", "3", "--json"], capsys)
    assert rc == 0 and "held another analysis" in err
    tagged = sorted((run / "analysis").glob("rate-*.json"))
    assert len(tagged) == 2
    mats = {json.loads(f.read_text())["material"]["xE0_Jmm_per_kg"] for f in tagged}
    assert mats == {2.0, 3.0}
    latest = json.loads((run / "analysis" / "rate.json").read_text())
    assert latest["material"]["xE0_Jmm_per_kg"] == 3.0


def test_rate_reads_only_the_recorded_events_it_needs(tmp_path):
    from pygrind.breakage.histories import histories_from_energy, load_histories
    from pygrind.energy.store import RATE_EVENT_COLUMNS, load_energy
    run = synthetic_run(tmp_path / "r")
    full = load_energy(run)
    part = load_energy(run, columns=RATE_EVENT_COLUMNS, recorded_only=True)
    assert set(part.events.columns) == set(RATE_EVENT_COLUMNS) and len(part.events) < len(full.events)
    for basis in ("total", "normal"):
        a, b = histories_from_energy(full, basis, 0.5), load_histories(run, basis, 0.5)
        np.testing.assert_array_equal(a.ev_E, b.ev_E)
        np.testing.assert_array_equal(a.ev_rock, b.ev_rock)


# ----------------------------------------------------------------------------- run folders
def _finished_copy(tmp_path) -> Path:
    run = synthetic_run(tmp_path / "old")
    (run / "figures").mkdir()
    (run / "figures" / "power.png").write_bytes(b"old figure")
    (run / "analysis").mkdir()
    (run / "analysis" / "rate.json").write_text("{}")
    return run


@pytest.mark.parametrize("damage", ["no-summary", "interrupted"])
def test_run_refuses_a_folder_of_an_old_run_whatever_its_summary(tmp_path, capsys, damage):
    run = _finished_copy(tmp_path)
    if damage == "no-summary":
        (run / "summary.json").unlink()
    else:
        (run / "summary.json").write_text(json.dumps({"status": "interrupted"}))
    before = tree_hash(run)
    rc, out, err = cli(["run", *SMALL, "--out", run], capsys)
    assert_clean_error(rc, err, match="--overwrite")
    assert tree_hash(run) == before


def test_overwrite_clears_only_pygrinds_outputs_and_never_follows_links(tmp_path):
    from pygrind.runfolder import claim_run_dir, release_run_dir
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("keep me")
    run = _finished_copy(tmp_path)
    (run / "post").symlink_to(outside)                     # a planted link to elsewhere
    (run / "settle.in").symlink_to(outside / "precious.txt")
    (run / "restart_forced_liggghts_100.data").write_text("x")
    out_before = tree_hash(outside)
    claim_run_dir(run, overwrite=True)
    assert sorted(os.listdir(run)) == [LOCK_FILE]
    assert tree_hash(outside) == out_before
    lock = json.loads((run / LOCK_FILE).read_text())
    assert lock["pid"] == os.getpid()
    release_run_dir(run)
    assert os.listdir(run) == []


def test_a_folder_in_use_is_refused_even_with_overwrite(tmp_path):
    from pygrind.runfolder import RunFolderBusy, claim_run_dir
    run = synthetic_run(tmp_path / "busy")
    (run / LOCK_FILE).write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
    before = tree_hash(run)
    with pytest.raises(RunFolderBusy, match="in use"):
        claim_run_dir(run, overwrite=True)
    assert tree_hash(run) == before


def test_concurrent_claims_of_one_folder(tmp_path):
    """Two processes claiming one fresh folder: their locks never mix (each sees a whole lock)."""
    from pygrind.runfolder import read_lock
    run = tmp_path / "c"
    code = ("import sys; from pygrind.runfolder import claim_run_dir; claim_run_dir(sys.argv[1]); "
            "import time; time.sleep(1.5)")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", code, str(run)], env=env, stderr=subprocess.PIPE)
             for _ in range(2)]
    t0 = time.monotonic()
    while time.monotonic() - t0 < 10 and read_lock(run) is None:
        time.sleep(0.05)
    lock = read_lock(run)
    assert lock is not None and lock["state"] == "running" and lock["pid"] in {p.pid for p in procs}
    errs = [p.communicate()[1].decode() for p in procs]
    assert sorted(p.returncode != 0 for p in procs) == [False, True]      # one gets it, one is refused
    assert any("RunFolderBusy" in e or "already holds" in e for e in errs)


def test_api_run_refuses_too(tmp_path):
    import pygrind
    from pygrind.errors import UserError
    run = _finished_copy(tmp_path)
    before = tree_hash(run)
    with pytest.raises(UserError, match="already holds"):
        pygrind.run(MillConfig(), run)
    assert tree_hash(run) == before


def _fake_engine(tmp_path: Path, script: str) -> Path:
    exe = tmp_path / "fake_liggghts"
    exe.write_text("#!/bin/sh\n" + script)
    exe.chmod(0o755)
    prof = tmp_path / "profile.toml"
    prof.write_text(f'[liggghts]\nexecutable = "{exe}"\nlauncher = ""\nn_ranks = 1\nprogress = false\n')
    return prof


def test_a_settle_failure_keeps_the_engines_error_in_summary_json(tmp_path, capsys):
    prof = _fake_engine(tmp_path, 'echo "LIGGGHTS (fake)"\necho "ERROR: Illegal time step (fake)"\nexit 1\n')
    out = tmp_path / "run"
    rc, o, err = cli(["run", *SMALL[:-3], "--set", "energy.mode=off", "--profile", prof, "--out", out], capsys)
    assert rc == 1 and "Traceback" not in err and "Illegal time step" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and "Illegal time step" in s["error"]
    assert not (out / LOCK_FILE).exists()


def test_overwrite_leaves_nothing_of_the_old_run(tmp_path, capsys):
    """The old run's rate.json, figures and VTUs never sit beside a new run's results."""
    prof = _fake_engine(tmp_path, 'echo "ERROR: stop here (fake)"\nexit 1\n')
    run = _finished_copy(tmp_path)
    (run / "post" / "vtk").mkdir(parents=True)
    (run / "post" / "vtk" / "particles_0000000001.vtu").write_text("old")
    rc, o, err = cli(["run", *SMALL[:-3], "--set", "energy.mode=off", "--profile", prof, "--overwrite",
                      "--out", run], capsys)
    assert rc == 1 and "Traceback" not in err
    assert not (run / "analysis").exists() and not (run / "energy.h5").exists()
    assert not (run / "post" / "vtk").exists() and not (run / "figures" / "power.png").exists()
    assert json.loads((run / "summary.json").read_text())["status"] == "failed"


def test_symlinked_outputs_are_replaced_not_followed(tmp_path):
    """prepare_run into a folder whose config.toml, settle.in and meshes are planted links."""
    from pygrind.engine.dumps import contact_dump_lines
    from pygrind.engine.profile import LiggghtsProfile
    from pygrind.engine.runner import prepare_run
    from pygrind.quantities import mill_quantities
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    run = tmp_path / "run"
    (run / "meshes").mkdir(parents=True)
    for rel in ("config.toml", "settle.in", "meshes/drum.stl", "meshes/shell.stl", "deck_columns.json"):
        (run / rel).symlink_to(victim)
    cfg = MillConfig().replace(mill={"diameter_mm": 80, "length_mm": 40, "lifter_height_mm": 6},
                               balls={"diameter_mm": 12}, rock={"top_size_mm": 4, "n_sizes": 1})
    prepare_run(cfg, run, mill_quantities(cfg), LiggghtsProfile(), energy_lines=contact_dump_lines)
    assert victim.read_text() == "keep me"
    assert not (run / "config.toml").is_symlink() and "[mill]" in (run / "config.toml").read_text()


# ----------------------------------------------------------------------------- SIGKILL (LIGGGHTS)
def _procs_in(folder: Path) -> list[int]:
    """Processes whose working folder is `folder` (LIGGGHTS, mpirun and the extractor run there)."""
    out, want = [], str(folder.resolve())
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if os.readlink(d / "cwd") == want and (d / "stat").read_text().split()[2] != "Z":
                    out.append(int(d.name))
            except OSError:
                continue
    return out


@pytest.mark.liggghts
def test_sigkill_of_pygrind_takes_the_engine_and_extractor_along(liggghts, tmp_path):
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "pygrind", "run", *SMALL, "--set", "sim.record_time_s=5", "--out", str(out)]
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 25 and not (out / "log.rotate").exists():
        time.sleep(0.2)
    assert (out / "log.rotate").exists(), "the rotate stage did not start"
    time.sleep(0.5)
    assert len(_procs_in(out)) >= 2, "LIGGGHTS and the extractor should be running"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    t1 = time.monotonic()
    while time.monotonic() - t1 < 3 and _procs_in(out):
        time.sleep(0.1)
    assert not _procs_in(out), "engine or extractor outlived pygrind"
    assert time.monotonic() - t1 < 2.5
    r = subprocess.run([sys.executable, "-m", "pygrind", "rate", str(out)], env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "killed run" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "killed" in r.stderr and "Traceback" not in r.stderr
