"""Sweeps with the real LIGGGHTS engine: a tiny J sweep end to end, and kill-and-resume.

Tiny points: half the base mill's length (80 mm: half the charge; J and U are fractions, so the
sweep's physics is the same), coarse feed (9.44 mm), settle 0.15 s, stabilization 0.05 s, record
0.15 s, one rank each, two at a time.  Without LIGGGHTS skipped, or failed with an install hint under PYGRIND_REQUIRE_LIGGGHTS=1
(conftest.require_liggghts).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import require_liggghts
from pygrind.scaleup.analysis import scaleup
from pygrind.scaleup.scheduler import run_sweep
from pygrind.scaleup.spec import load_sweep
from pygrind.scaleup.status import point_status

pytestmark = pytest.mark.liggghts

TINY = """
name = "tinyJ"
cores = 2
procs_per_point = 1
[base.mill]
length_mm = 80.0
[base.rock]
top_size_mm = 9.44
[base.sim]
settle_time_s = 0.15
stabilization_time_s = 0.05
record_time_s = 0.15
snapshot_interval_s = 0.1
thermo_interval_s = 0.01
[base.energy]
mode = "{mode}"
[vary]
"balls.filling_J" = [0.2, 0.3, 0.4]
[reference]
"balls.filling_J" = 0.2
[analysis]
xE0 = [0.0, 2.0, 6.0]
Eb = [8.1, 16.2]
"""


def _sweep_file(tmp_path: Path, mode: str) -> Path:
    f = tmp_path / f"tiny_{mode}.toml"
    f.write_text(TINY.replace("{mode}", mode))
    return f


def test_tiny_J_sweep_end_to_end(tmp_path):
    require_liggghts()
    spec = load_sweep(_sweep_file(tmp_path, "default"))
    res = run_sweep(spec, tmp_path / "sw", progress=False)
    assert res.ok, res.doc
    assert sorted(res.ran) == ["J0.2", "J0.3", "J0.4"]
    # what it costs: nothing measured before the first point; then the rest, from the finished points
    assert "no finished point" in res.cost[0] and "3 point(s)" in res.cost[0]
    assert len(res.cost) == 2 and "finished after" in res.cost[1] and "finished point(s) of" in res.cost[1]
    doc = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert doc["counts"] == {"complete": 3}
    for p in spec.points:   # each point is a normal run folder of its own condition
        s = json.loads((tmp_path / "sw" / "points" / p.name / "summary.json").read_text())
        assert s["condition"]["balls"]["filling_J"] == p.cfg.balls.filling_J
        assert s["energy"]["complete"] is True and s["energy"]["events"] > 0
        # the sweep's profile on procs_per_point ranks, written beside the run and used by it
        assert s["engine"]["n_ranks"] == 1 and s["engine"]["profile"]["progress"] is False
        assert "n_ranks = 1" in (tmp_path / "sw" / "points" / p.name / "profile.toml").read_text()
        # the run code that made it (pygrind.provenance), which scaleup requires to be one version
        from pygrind.provenance import run_code_fingerprint
        assert s["code"]["run_code"] == run_code_fingerprint("liggghts") and s["code"]["engine"] == "liggghts"
    out = scaleup(tmp_path / "sw")
    out.save()
    assert set(out.table["run_code"]) == {run_code_fingerprint("liggghts")}
    t = out.table
    assert set(t["point"]) == {"J0.2", "J0.3", "J0.4"} and len(t) == 3 * 6
    ref = t[t["point"] == "J0.2"]
    assert np.allclose(ref["rel_S"].dropna(), 1.0)
    S0 = t[t["xE0_Jmm_per_kg"] == 0.0]
    assert (S0["S_per_min"] > 0).all()              # every rock collides: S > 0 without a threshold
    # S falls with the threshold and with the strength for every point (Eq. 3.20 is monotone)
    for _, g in t.groupby(["point", "Eb_J_per_kg"]):
        assert np.all(np.diff(g.sort_values("xE0_Jmm_per_kg")["S_per_min"].to_numpy()) <= 0)
    for _, g in t.groupby(["point", "xE0_Jmm_per_kg"]):
        assert np.all(np.diff(g.sort_values("Eb_J_per_kg")["S_per_min"].to_numpy()) <= 0)
    assert np.allclose(t[t["point"] == "J0.3"]["austin_rel"], 0.8224594850)
    assert (tmp_path / "sw" / "scaleup" / "relative_S_filling_J.png").exists()
    # a second call finds everything complete and runs nothing
    again = run_sweep(spec, tmp_path / "sw", progress=False)
    assert again.ran == [] and sorted(again.skipped) == ["J0.2", "J0.3", "J0.4"]


def _wait(cond, timeout_s: float, what: str):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.2)


def _processes_in(folder: Path) -> list[int]:
    """Processes whose working directory is inside folder."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cwd = os.readlink(d / "cwd")
            except OSError:
                continue
            if cwd.startswith(str(folder)):
                out.append(int(d.name))
    return out


def test_kill_and_resume_reruns_only_unfinished_points(tmp_path):
    require_liggghts()
    f = _sweep_file(tmp_path, "off")
    sd = tmp_path / "sw"
    # started as a shell starts a background job: SIGINT ignored (inherited by the sweep's children
    # unless the sweep resets it), stopped with SIGTERM
    proc = subprocess.Popen([sys.executable, "-m", "pygrind.cli.sweep", "sweep", str(f), "--out", str(sd),
                             "--cores", "1", "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        # first point finished, second one inside LIGGGHTS
        _wait(lambda: point_status(sd / "points" / "J0.2") == "complete", 120, "J0.2 to complete")
        _wait(lambda: (sd / "points" / "J0.3" / "log.settle").exists(), 60, "J0.3 to start")
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out
    assert _processes_in(sd) == []                                     # no LIGGGHTS or extractor left behind
    spec = load_sweep(f)
    assert point_status(sd / "points" / "J0.2", spec.point("J0.2").cfg) == "complete"
    assert point_status(sd / "points" / "J0.3") == "interrupted"      # the runner recorded the stop
    assert not (sd / "points" / "J0.4").exists()
    assert not list(sd.glob("points/*/.sweep-lock.json"))
    doc = json.loads((sd / "sweep.json").read_text())
    assert {p["name"]: p["status"] for p in doc["points"]} == {"J0.2": "complete", "J0.3": "interrupted",
                                                               "J0.4": "missing"}
    finished = (sd / "points" / "J0.2" / "summary.json").read_bytes()
    mtime = (sd / "points" / "J0.2" / "summary.json").stat().st_mtime_ns
    # restart: only the unfinished points run; the interrupted folder is kept aside
    res = run_sweep(spec, sd, progress=False)
    assert res.ok
    assert sorted(res.ran) == ["J0.3", "J0.4"] and res.skipped == ["J0.2"]
    assert "2 point(s)" in res.cost[0] and f"the median of the 1 finished point(s) of {sd}" in res.cost[0]
    assert Path(res.moved["J0.3"]).name == "J0.3.failed-1"
    assert json.loads((sd / "points" / "J0.3.failed-1" / "summary.json").read_text())["status"] == "interrupted"
    assert (sd / "points" / "J0.2" / "summary.json").read_bytes() == finished
    assert (sd / "points" / "J0.2" / "summary.json").stat().st_mtime_ns == mtime
    doc = json.loads((sd / "sweep.json").read_text())
    assert doc["counts"] == {"complete": 3}
    assert next(p for p in doc["points"] if p["name"] == "J0.3")["attempts"] == ["points/J0.3.failed-1"]
