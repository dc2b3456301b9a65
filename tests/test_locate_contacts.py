"""scripts/locate_contacts.py: the replay deck it derives from a run's rotate deck, the placement of a
contact point on a lifter (analytic points on the trapezoid of geometry.py), and end to end on a
small real LIGGGHTS run: every lifter contact point lies on the turned lifter profile and every
contact left to the shell cylinder has its rock at the shell."""
import importlib.util
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import TINY_PROFILE, tiny_config
from pygrind.config import MillConfig
from pygrind.engine.dumps import contact_dump_lines
from pygrind.engine.profile import LiggghtsProfile
from pygrind.engine.runner import prepare_run, run_condition
from pygrind.geometry import DrumGeometry
from pygrind.quantities import mill_quantities

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "locate_contacts.py"
_spec = importlib.util.spec_from_file_location("locate_contacts", SCRIPT)
lc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(lc)


@pytest.mark.parametrize("n_ranks", [1, 2])
def test_replay_deck_continues_the_record_with_location_dumps(tmp_path, n_ranks):
    """One rank: rotate.in holds the stabilisation and the record; two: only the record."""
    cfg = MillConfig()
    run = prepare_run(cfg, tmp_path / "run", mill_quantities(cfg), LiggghtsProfile(n_ranks=n_ranks),
                      energy_lines=contact_dump_lines)
    rotate = (run.run_dir / "rotate.in").read_text()
    assert len(re.findall(r"^run\s", rotate, re.M)) == 3 - n_ranks
    deck = lc.replay_deck(rotate, 5000, 10)
    lines = deck.splitlines()
    assert "read_restart    post/final.restart" in lines and "post/settled.restart" not in deck
    assert [w for w in lines if w.startswith("run")] == ["run             5000"]
    assert not any(w.startswith("write_restart") for w in lines)
    assert any(w.startswith("compute cwgl all wall/gran/local pos id ") for w in lines)
    # the run's wall dump reads the same quantities, 6 columns further on
    old = [int(k) for k in re.findall(r"c_cwgl\[(\d+)\]", next(w for w in rotate.splitlines() if "dump dcwall" in w))]
    new = [int(k) for k in re.findall(r"c_cwgl\[(\d+)\]", next(w for w in lines if "dump dcwall" in w))]
    assert new == [k + 6 for k in old]
    assert any(w.startswith("dump dloc all local 10 post/wall_loc.txt c_cwgl[1] ") for w in lines)
    assert any(w.startswith("dump dpos all custom 100 post/positions.txt id x y z") for w in lines)
    # the dumps come before the run that writes them
    assert lines.index(next(w for w in lines if w.startswith("dump dloc"))) < lines.index("run             5000")
    with pytest.raises(SystemExit, match="want 1 or 2"):
        lc.replay_deck("read_restart post/settled.restart\nrun 10\n", 10, 10)


def test_lifter_place_on_the_trapezoid():
    geo = DrumGeometry.from_config(MillConfig())
    (rb, hb), (rt, ht) = geo.lifter_local()[0], geo.lifter_local()[1]
    ht, hb = abs(ht), abs(hb)
    rot = 0.3 + 2 * math.pi / geo.n_lifters * 3          # lifter 3 of a turned drum
    # points in the lifter's own frame (r radial, s tangential, +s leading): top middle, both top
    # corners, the middle of each side, and a point 1 mm off the top
    mid_r = 0.5 * (rb + rt)
    mid_s = 0.5 * (hb + ht)
    pts = np.array([[rt, 0.0], [rt, ht], [rt, -ht], [mid_r, mid_s], [mid_r, -mid_s], [rt - 1e-3, 0.0]])
    c, s = math.cos(rot), math.sin(rot)
    x = pts[:, 0] * c - pts[:, 1] * s
    z = pts[:, 0] * s + pts[:, 1] * c
    place, dist = lc.lifter_place(x, z, np.full(len(x), 0.3), geo)
    assert list(place[:5]) == ["top", "leading edge", "trailing edge", "leading", "trailing"]
    assert np.all(dist[:5] < 1e-12)
    assert dist[5] == pytest.approx(1e-3, rel=1e-9)


@pytest.mark.liggghts
def test_locate_contacts_end_to_end(tmp_path, liggghts):
    cfg = tiny_config(energy={"mode": "default", "samples_per_contact": 3})
    run = tmp_path / "tiny"
    run_condition(cfg, run, profile=TINY_PROFILE)
    p = subprocess.run([sys.executable, str(SCRIPT), str(run), "--window-s", "0.03", "--top", "20"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    out = p.stdout
    m = re.search(r"lifter contact points: (\d+) samples, at most ([\d.]+) mm from the turned lifter profile", out)
    assert m and int(m.group(1)) > 0 and float(m.group(2)) < 0.05
    m = re.search(r"placed on the shell cylinder: (\d+) of (\d+); .*?: ([\d.]+)%", out)
    assert m and 0 < int(m.group(1)) < int(m.group(2)) and float(m.group(3)) == 100.0
    assert "strongest ball-rock events" in out
    rep = tmp_path / "tiny-locate"
    assert (rep / "energy.h5").exists() and (rep / "post" / "wall_loc.txt").stat().st_size > 0
