"""Integration: a tiny in-DEM grind with the real LIGGGHTS (two cycles, one rank, huge breakage)."""
import json

import numpy as np
import pytest

from pygrind.breakage.params import Material
from pygrind.grind.cycle import GrindSettings, load_segment_energy, run_grind
from pygrind.grind.population import Population, representative_mm

from conftest import tiny_config

pytestmark = pytest.mark.liggghts


def test_tiny_grind_two_cycles_with_liggghts(tmp_path, liggghts):
    cfg = tiny_config(name="tiny-grind", rock={"top_size_mm": 9.44, "filling_U": 0.1},
                      sim={"settle_time_s": 0.15, "stabilization_time_s": 0.05, "record_time_s": 0.25},
                      energy={"mode": "default", "samples_per_contact": 3.0})
    s = GrindSettings(until=0.5, cycle_fraction=0.7, seed=2, x_min_mm=4.72, min_record_s=0.1, max_segments=3,
                      material=Material(xE0_Jmm_per_kg=0.02, Eb_J_per_kg=0.05, gamma_D=2.0))
    g = tmp_path / "grind"
    st = run_grind(cfg, g, s, figures=True)
    assert st["status"] == "complete" and st["cycles_done"] == 2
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
    seg = g / "cycle_002" / st["cycles"][1]["segments"][0]["dir"]
    e = load_segment_energy(seg)
    got = e.particles.groupby("type").size().to_dict()
    assert got == {k + 1: n for k, (d, n, b) in enumerate(deck_pop)}          # every particle inserted
    # LIGGGHTS's rock mass equals the ledger's up to the dump's 6 significant digits (%g)
    assert abs(st["cycles"][1]["segments"][0]["dem_mass_rel_diff"]) < 1e-5
    # fragments collide and are recorded like any rock
    frag_ids = e.particles["id"][np.isclose(e.particles["diameter_m"], rep, rtol=1e-6)]
    assert e.recorded()["particle_id"].isin(frag_ids).any()
    # resuming a finished grind does no new work
    n_dirs = len(list(g.glob("cycle_*/seg_*")))
    st2 = run_grind(cfg, g, s, figures=False)
    assert st2["cycles_done"] == 2 and len(list(g.glob("cycle_*/seg_*"))) == n_dirs
