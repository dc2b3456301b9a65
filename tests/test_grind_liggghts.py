"""Integration: a tiny in-DEM grind with the real LIGGGHTS (two cycles, one rank, huge breakage), and
the same grind killed while LIGGGHTS runs its second cycle, then resumed."""
import json
import re
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from pygrind.breakage.params import Material
from pygrind.grind.cycle import GrindSettings, load_segment_energy, run_grind
from pygrind.grind.population import Population, representative_mm

from conftest import TINY_PROFILE, require_liggghts, tiny_config

pytestmark = pytest.mark.liggghts


def _tiny():
    cfg = tiny_config(name="tiny-grind", rock={"top_size_mm": 9.44, "filling_U": 0.1},
                      sim={"settle_time_s": 0.15, "stabilization_time_s": 0.05, "record_time_s": 0.25},
                      energy={"mode": "default", "samples_per_contact": 3.0})
    s = GrindSettings(until=0.5, cycle_fraction=0.7, seed=2, x_min_mm=4.72, min_record_s=0.1, max_segments=3,
                      material=Material(xE0_Jmm_per_kg=0.02, Eb_J_per_kg=0.05, gamma_D=2.0))
    return cfg, s


@pytest.fixture(scope="module")
def tiny_grind(tmp_path_factory):
    require_liggghts()
    cfg, s = _tiny()
    g = tmp_path_factory.mktemp("grind") / "grind"
    return g, run_grind(cfg, g, s, figures=True, profile=TINY_PROFILE)


def test_tiny_grind_two_cycles_with_liggghts(tiny_grind):
    g, st = tiny_grind
    assert st.status == "complete" and st.cycles_done == 2
    summ = json.loads((g / "summary.json").read_text())
    assert summ["w_top"] <= 0.5 and summ["mass_balance"]["max_abs_rel_error"] <= 1e-9
    assert summ["first_order"]["S_grind_per_min"] > 0 and summ["basic_energy_data"]["S_compare_per_min"] > 0
    assert (g / "figures" / "first_order.png").exists() and (g / "figures" / "snapshots.png").exists()
    # cycle 2 runs the regenerated charge: unbroken feed rocks + fragments of the 5.61 mm class
    pop2 = json.loads((g / "cycle_002" / "population.json").read_text())
    deck_pop = [tuple(x) for x in pop2["deck_population"]]
    rep = representative_mm(Population.from_dict({k: v for k, v in pop2.items() if k != "deck_population"})
                            .sieves_mm)[1] * 1e-3
    assert any(abs(d - rep) < 1e-12 and n > 0 for d, n, b in deck_pop if not b)
    seg = g / "cycle_002" / st.cycles[1]["segments"][0]["dir"]
    e = load_segment_energy(seg)
    got = e.particles.groupby("type").size().to_dict()
    assert got == {k + 1: n for k, (d, n, b) in enumerate(deck_pop)}          # every particle inserted
    # LIGGGHTS's rock mass equals the ledger's up to the dump's 6 significant digits (%g)
    assert abs(st.cycles[1]["segments"][0]["dem_mass_rel_diff"]) < 1e-5
    # fragments collide and are recorded like any rock
    frag_ids = e.particles["id"][np.isclose(e.particles["diameter_m"], rep, rtol=1e-6)]
    assert e.recorded()["particle_id"].isin(frag_ids).any()
    # resuming a finished grind does no new work
    n_dirs = len(list(g.glob("cycle_*/seg_*")))
    cfg, s = _tiny()
    st2 = run_grind(cfg, g, s, figures=False, profile=TINY_PROFILE.with_(n_ranks=2))   # any profile resumes
    assert st2.cycles_done == 2 and len(list(g.glob("cycle_*/seg_*"))) == n_dirs


_CHILD = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from conftest import TINY_PROFILE
from test_grind_liggghts import _tiny
from pygrind.grind.cycle import run_grind
cfg, s = _tiny()
run_grind(cfg, Path({g!r}), s, figures=False, profile=TINY_PROFILE)
"""


def test_grind_killed_in_cycle_2_resumes_from_cycle_1(tmp_path, tiny_grind):
    """SIGTERM while LIGGGHTS runs cycle 2: state.json keeps cycle 1, the interrupted segment is set
    aside, and a second call finishes with exactly the uninterrupted grind's result (same seeds,
    one rank: LIGGGHTS repeats its trajectory)."""
    ref_dir, ref = tiny_grind
    g = tmp_path / "grind"
    code = _CHILD.format(tests=str(Path(__file__).parent), g=str(g))
    child = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    rotate_log = g / "cycle_002" / "seg_1" / "log.rotate"
    t0 = time.time()
    # the thermo header of the recording run, the rotate deck's second (the decks flush the log at
    # every thermo row): LIGGGHTS turns the drum with the contact dumps on, for ~1 s here; the kill
    # lands at its start (the engine is stopped within ~0.5 s: pygrind.engine.launch.stop_engine)
    headers = re.compile(rb"(?m)^\s*Step\b")
    while not (rotate_log.exists() and len(headers.findall(rotate_log.read_bytes())) >= 2) \
            and time.time() - t0 < 240:
        assert child.poll() is None, "the grind ended before its second cycle"
        time.sleep(0.02)
    os.killpg(child.pid, signal.SIGTERM)
    assert child.wait(60) != 0
    st = json.loads((g / "state.json").read_text())
    assert st["cycles_done"] == 1 and st["status"] != "complete"
    # the killed segment's energy.h5 is a whole file (never half-written): flagged incomplete if the
    # engine was stopped inside the recording, complete if its last steps outran the stop (a loop of
    # ~1 s here; LIGGGHTS quits at its next output occasion) - which of the two is timing
    with h5py.File(g / "cycle_002" / "seg_1" / "energy.h5", "r") as f:
        killed_inside = not bool(f.attrs["complete"])
    c1 = (g / "cycle_001" / "seg_1" / "energy.h5").stat().st_mtime_ns
    cfg, s = _tiny()
    res = run_grind(cfg, g, s, figures=False, profile=TINY_PROFILE)
    assert res.status == "complete" and res.cycles_done == ref.cycles_done == 2
    assert (g / "cycle_001" / "seg_1" / "energy.h5").stat().st_mtime_ns == c1      # cycle 1 not rerun
    # an incomplete segment is set aside and rerun; a complete one is reused (its breakage recomputed)
    set_aside = any(p.name.startswith("seg_1") and p.name != "seg_1" for p in (g / "cycle_002").iterdir())
    assert set_aside == killed_inside
    for a, b in zip(res.cycles, ref.cycles):
        assert a["t_end_s"] == b["t_end_s"] and a["top_end_kg"] == b["top_end_kg"]
        assert a["regeneration"]["new_particles"] == b["regeneration"]["new_particles"]
    assert res.t_grind_s == ref.t_grind_s
