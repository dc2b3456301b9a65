"""Sweeps on a real SLURM cluster: a one-node cluster on this machine (scripts/slurm_local.sh up:
munged, slurmctld and slurmd of their own on 127.0.0.1, state in a temporary folder, SLURM_CONF
pointing there), a tiny sweep submitted as a job array and gathered by `pygrind scaleup`, then a
task cancelled with scancel: reported killed, and a re-submission sends only that point.

Tiny points (as tests/test_scaleup_liggghts.py): an 80 mm mill, 9.44 mm feed, 0.15 s settling,
0.05 s stabilisation, 0.15 s record, one rank each, the two points side by side on the node's 2 CPUs.
Inside the jobs LIGGGHTS is launched by the --launcher given at submission (mpirun: OpenMPI's
mpirun runs inside a SLURM allocation; the local cluster has no PMI for `srun` to start MPI ranks).

If the cluster cannot be started (no slurm-wlm/munge and no apt, a port taken, ...) the tests skip
with the reason, and fail with it under PYGRIND_REQUIRE_LIGGGHTS=1 (CI; .ci/run installs the packages).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

from conftest import REQUIRE_ENV, require_liggghts
from pygrind.cli import main as cli_main
from pygrind.scaleup.jobs import sweep_status
from pygrind.scaleup.status import point_status

pytestmark = pytest.mark.liggghts

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "slurm_local.sh"
LAUNCHER = "mpirun --allow-run-as-root -np {n}"

TINY = """
name = "{name}"
cores = 2
procs_per_point = 1
[base.mill]
length_mm = 80.0
[base.rock]
top_size_mm = 9.44
[base.sim]
settle_time_s = 0.15
stabilization_time_s = 0.05
record_time_s = {record}
snapshot_interval_s = 0.1
thermo_interval_s = 0.01
[base.energy]
mode = "{mode}"
[vary]
"mill.speed_fraction" = [0.6, 0.7]
[reference]
"mill.speed_fraction" = 0.7
[analysis]
xE0 = [0.0, 2.0, 6.0]
Eb = [8.1, 16.2]
[cluster]
partition = "local"
time = "00:10:00"
"""


def _unavailable(why: str):
    if os.environ.get(REQUIRE_ENV) == "1":
        pytest.fail(f"the local SLURM cluster is needed ({REQUIRE_ENV}=1): {why}")
    pytest.skip(f"no local SLURM cluster: {why}")


def _free_port_pair() -> int:
    """A port p with p and p + 1 free on 127.0.0.1 (slurmctld and slurmd)."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            p = s.getsockname()[1]
        if p >= 65535:
            continue
        try:
            with socket.socket() as a, socket.socket() as b:
                a.bind(("127.0.0.1", p))
                b.bind(("127.0.0.1", p + 1))
            return p
        except OSError:
            continue
    raise RuntimeError("no two free neighbouring ports")


@pytest.fixture(scope="module")
def cluster():
    """SLURM_CONF of a one-node cluster started for these tests, stopped (exactly its daemons) after."""
    require_liggghts()
    if shutil.which("bash") is None:
        _unavailable("bash not found")
    state = Path(tempfile.mkdtemp(prefix="pgslurm-", dir="/tmp"))      # short: munge's socket path
    env = {**os.environ, "SLURM_LOCAL_DIR": str(state / "s"), "SLURM_LOCAL_PORT": str(_free_port_pair())}
    try:
        r = subprocess.run(["bash", str(SCRIPT), "up"], env=env, capture_output=True, text=True, timeout=900)
    except subprocess.TimeoutExpired:
        r = None
    try:
        if r is None or r.returncode != 0:
            why = "timed out" if r is None else f"exit {r.returncode}: {r.stderr.strip()[-1500:]}"
            _unavailable(f"bash scripts/slurm_local.sh up failed ({why})")
        yield state / "s" / "slurm.conf"
    finally:
        d = subprocess.run(["bash", str(SCRIPT), "down"], env=env, capture_output=True, text=True, timeout=180)
        shutil.rmtree(state, ignore_errors=True)
        assert d.returncode == 0, d.stderr


def _cli(argv, capsys) -> tuple[int, str]:
    capsys.readouterr()
    rc = cli_main([str(a) for a in argv])
    return rc, capsys.readouterr().out


def _sweep_file(tmp_path: Path, name: str, mode: str, record: float) -> Path:
    f = tmp_path / f"{name}.toml"
    f.write_text(TINY.format(name=name, mode=mode, record=record))
    return f


def _wait(sd: Path, cond, timeout_s: float, what: str):
    t0 = time.monotonic()
    while True:
        res = sweep_status(sd, write=False)
        if cond(res):
            return res
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}:\n{res.report()}")
        time.sleep(1.0)


def _slurm_state(res, point: str) -> str | None:
    return next((p.get("slurm") or {}).get("state") for p in res.points if p["name"] == point)


def _submissions(sd: Path) -> list[dict]:
    return json.loads((sd / "jobs" / "submissions.json").read_text())["submissions"]


def test_submitted_sweep_runs_on_slurm_and_scaleup_gathers_it(cluster, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SLURM_CONF", str(cluster))
    f = _sweep_file(tmp_path, "slphi", "default", 0.15)
    sd = tmp_path / "sw"
    rc, out = _cli(["sweep", f, "--out", sd, "--submit", "--launcher", LAUNCHER], capsys)
    assert rc == 0 and "submitted job" in out and "2 array task(s)" in out, out
    (sub,) = _submissions(sd)
    assert sub["points"] == {"0": "phi0.6", "1": "phi0.7"} and sub["array"] == "0,1"
    res = _wait(sd, lambda r: all(_slurm_state(r, n) == "COMPLETED" for n in r.status), 240,
                "both tasks to complete")
    assert res.states == {"phi0.6": "done", "phi0.7": "done"}, res.report()
    rc, out = _cli(["sweep", sd, "--status"], capsys)
    assert rc == 0 and len(re.findall(r"(?m)^  phi0\.[67] +done +points/", out)) == 2, out
    assert f"task {sub['job_id']}_1 COMPLETED" in out and "states: done 2" in out, out
    for name in ("phi0.6", "phi0.7"):
        pdir = sd / "points" / name
        s = json.loads((pdir / "summary.json").read_text())
        assert s["status"] == "complete" and s["energy"]["complete"] is True
        # the programs: the profile of the task (here the --launcher of the submission), one rank
        assert f'launcher = "{LAUNCHER}"' in (pdir / "profile.toml").read_text()
        assert s["engine"]["n_ranks"] == 1
        log = sd / "jobs" / "logs" / f"pg-slphi-{sub['job_id']}_{0 if name == 'phi0.6' else 1}.out"
        assert f"runs point {name}" in log.read_text()
    rc, out = _cli(["scaleup", sd, "--no-figures"], capsys)
    assert rc == 0 and "relative S vs mill.speed_fraction (reference phi0.7)" in out, out
    t = pd.read_csv(sd / "scaleup" / "scaleup.csv")
    assert len(t) == 2 * 6 and set(t["point"]) == {"phi0.6", "phi0.7"}
    ref = t[t["point"] == "phi0.7"]
    assert (ref["rel_S"].dropna() == 1.0).all() and (t[t["xE0_Jmm_per_kg"] == 0.0]["S_per_min"] > 0).all()
    assert t[t["point"] == "phi0.6"]["austin_rel"].iloc[0] == pytest.approx(0.8485043805, rel=1e-9)  # Eq. 3.28
    assert {"S_ci95_lo_per_min", "S_ci95_hi_per_min", "rel_S_lo", "rel_S_hi"} <= set(t.columns)


def test_cancelled_task_is_killed_and_resubmitted_alone(cluster, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SLURM_CONF", str(cluster))
    f = _sweep_file(tmp_path, "slcancel", "off", 0.3)
    sd = tmp_path / "sw"
    rc, out = _cli(["sweep", f, "--out", sd, "--submit", "--launcher", LAUNCHER], capsys)
    assert rc == 0, out
    job = _submissions(sd)[0]["job_id"]
    target = sd / "points" / "phi0.7"
    t0 = time.monotonic()
    while not (target / "run.lock").exists():        # the point's run holds its folder
        assert time.monotonic() - t0 < 120, sweep_status(sd, write=False).report()
        time.sleep(0.2)
    subprocess.run(["scancel", f"{job}_1"], check=True, timeout=30)
    res = _wait(sd, lambda r: r.states.get("phi0.7") == "killed" and r.states.get("phi0.6") == "done"
                and _slurm_state(r, "phi0.6") == "COMPLETED", 180, "phi0.7 killed and phi0.6 done")
    assert _slurm_state(res, "phi0.7").startswith("CANCELLED")
    assert point_status(target) in ("interrupted", "killed")        # the folder: not complete
    rc, out = _cli(["sweep", sd, "--status"], capsys)
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("phi0.7"))
    assert " killed " in line and f"task {job}_1 CANCELLED" in line
    assert f"log {sd.resolve()}/jobs/logs/pg-slcancel-{job}_1.out" in line, out
    assert next(ln for ln in out.splitlines() if ln.strip().startswith("phi0.6")).split()[1] == "done"
    # a re-submission sends only the killed point; its old folder is kept aside
    rc, out = _cli(["sweep", f, "--out", sd, "--submit", "--launcher", LAUNCHER], capsys)
    assert rc == 0 and "1 array task(s) (phi0.7)" in out, out
    again = _submissions(sd)[-1]
    assert len(_submissions(sd)) == 2 and again["points"] == {"1": "phi0.7"} and again["array"] == "1"
    assert (sd / "points" / "phi0.7.failed-1").is_dir()
    res = _wait(sd, lambda r: _slurm_state(r, "phi0.7") == "COMPLETED", 180, "the re-submitted phi0.7")
    assert res.states == {"phi0.6": "done", "phi0.7": "done"}, res.report()
    rc, out = _cli(["sweep", f, "--out", sd, "--submit"], capsys)
    assert rc == 0 and "nothing to submit" in out and len(_submissions(sd)) == 2
