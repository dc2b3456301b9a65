"""The energy books: drum work = Σ dissipation of every contact kind + rolling work + Δ(mechanical
energy), in the extractor (reference slice, real LIGGGHTS) and in the numpy DEM."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pygrind.energy.analysis import balance_report, books_window, drum_work_from_torque
from pygrind.energy.extract import extract_run
from pygrind.energy.store import (BALANCE_KINDS, BALANCE_TERMS, load_energy, read_balance, write_energy)

from conftest import TINY_PROFILE, tiny_config
from test_extract_reference import materialize

#: rock-receiving share of each kind's dissipation (the slice's config: ball_share_rock 0.9, wall 1.0)
ROCK_SHARE = {"rock_rock": 1.0, "ball_rock": 0.9, "rock_wall": 1.0, "ball_ball": 0.0, "ball_wall": 0.0}


@pytest.fixture(scope="module")
def slice_run(tmp_path_factory):
    run_dir = materialize(tmp_path_factory.mktemp("balance") / "run")
    extract_run(run_dir)
    return run_dir


def test_slice_books_are_non_negative_and_match_the_events(slice_run):
    books = read_balance(slice_run)
    per_kind = books.terms.sum(axis=0)                       # (kinds, terms)
    assert per_kind.shape == (len(BALANCE_KINDS), len(BALANCE_TERMS))
    assert np.all(per_kind >= 0), dict(zip(BALANCE_KINDS, per_kind.tolist()))
    # every kind, including the ball-only ones the events leave out, dissipated something
    assert np.all(per_kind[:, 0] > 0) and np.all(per_kind[:, 3] > 0)
    # the rock-receiving part of the normal + tangential totals is the events' energy
    events = load_energy(slice_run).events
    dissipated = per_kind[:, :3].sum(axis=1)
    rock_part = sum(ROCK_SHARE[k] * dissipated[i] for i, k in enumerate(BALANCE_KINDS))
    assert rock_part == pytest.approx(events["energy_J"].sum(), rel=1e-9)
    for kind, pk in (("rock_rock", 0), ("ball_rock", 1), ("rock_wall", 2)):
        i = BALANCE_KINDS.index(kind)
        sel = events["partner_kind"].to_numpy() == pk
        e_rows = (events["e_normal_J"] + events["e_tangential_J"]).to_numpy()[sel]
        want = e_rows.sum() / (2 if kind == "rock_rock" else 1)   # two rows per rock-rock contact
        assert dissipated[i] == pytest.approx(want, rel=1e-9), kind
    # the charge's energy at the first frame and at each block's last frame
    assert books.initial_step < books.last_step.min()
    assert np.all(np.isfinite(books.mech)) and np.all(books.mech[:, 0] > 0)


def test_file_without_books_reads_none(tmp_path):
    parts = {"id": [1], "type": [1], "kind": [1], "size_class": [-1], "diameter_m": [0.01], "mass_kg": [0.1]}
    events = {c: np.zeros(0) for c in ("particle_id", "partner_id", "partner_kind", "t_start_s", "t_end_s",
                                       "e_normal_J", "e_tangential_J", "share", "energy_J", "energy_J_per_kg",
                                       "v_impact_m_s", "delta_max_m", "stabilized")}
    p = write_energy(tmp_path / "energy.h5", {k: np.asarray(v) for k, v in parts.items()}, events, {"engine": "x"})
    assert read_balance(p) is None


def test_drum_work_counts_cut_intervals_in_proportion():
    torque = pd.Series({100: 2.0, 200: 4.0, 300: 6.0})       # means over (0,100], (100,200], (200,300]
    # steps (150, 250]: half of the second interval, half of the third
    assert drum_work_from_torque(torque, 100, 3.0, 0.01, 150, 250) == pytest.approx((50 * 4 + 50 * 6) * 0.01 * 3)
    assert drum_work_from_torque(torque, 100, 3.0, 0.01, 400, 500) == 0.0


def test_report_closure_and_warning():
    ok = balance_report({"normal": 6.0, "delta_potential": 4.05}, 10.0, (0, 1), 0.01)
    assert ok["closure"] == pytest.approx(1.005) and ok["warning"] is None
    assert ok["shares_of_drum_work"]["normal"] == pytest.approx(0.6)
    bad = balance_report({"normal": 6.0}, 10.0, (0, 1), 0.03)
    assert bad["warning"] and "0.6" in bad["warning"]


def test_window_starts_and_ends_on_block_frames(slice_run):
    books = read_balance(slice_run)
    sel, a, _, b, _ = books_window(books, books.initial_step, int(books.last_step.max()))
    assert a == books.initial_step and b == books.last_step.max() and sel.all()
    with pytest.raises(ValueError):
        books_window(books, int(books.last_step.max()) + 1, int(books.last_step.max()) + 10)


def test_refdem_books_close_within_1_percent(tmp_path):
    from test_refdem_run import TINY
    from pygrind.refdem.run import run_refdem
    s = run_refdem(TINY, tmp_path, progress=False)
    b = s.energy_balance
    assert b["window_s"][0] == pytest.approx(TINY.sim.settle_time_s + TINY.sim.stabilization_time_s, abs=1e-4)
    assert abs(b["closure"] - 1) < 0.01 and b["warning"] is None
    assert set(b["terms_J"]) == {*BALANCE_TERMS, "delta_kinetic", "delta_potential", "delta_elastic"}
    assert all(b["terms_J"][t] > 0 for t in BALANCE_TERMS)
    kinds = b["by_kind_J"]
    assert sum(kinds[k]["normal"] for k in BALANCE_KINDS) == pytest.approx(b["terms_J"]["normal"], rel=1e-9)
    assert json.loads((tmp_path / "summary.json").read_text())["energy_balance"]["closure"] == b["closure"]


@pytest.mark.liggghts
def test_liggghts_books_close_on_a_tiny_mill(tmp_path, liggghts):
    from pygrind.energy.analysis import record_run_energy
    from pygrind.engine.runner import run_condition
    run_condition(tiny_config(energy={"mode": "default"}), tmp_path / "run", profile=TINY_PROFILE)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["energy_balance"] is None  # the caller's
    b = record_run_energy(tmp_path / "run").energy_balance
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["energy_balance"] == b
    assert b["window_s"][1] - b["window_s"][0] > 0.06      # record 0.1 s, to the torque file's last full interval
    assert all(b["by_kind_J"][k]["normal"] > 0 for k in BALANCE_KINDS)
    # the walls' work summed from the contact rows closes the books within 1 %
    assert abs(b["closure_from_contacts"] - 1) < 0.01, b
    # and so does the torque file's drum work (torque x ω: the shell cylinder's torque is summed from
    # its wall forces at every step; with the faceted still shell it was not the work its contacts do,
    # 1.5 % more, and this took the 3 % of docs/validation.md, "Energy balance")
    assert abs(b["closure"] - 1) < 0.01, b
    # the two drum works: sampled every `every` steps from the contact rows, and every step in the
    # torque file. Over this 0.07 s window the sampling differs by ~1 % (1.07 % measured), over the
    # base case's 1 s record by 0.04 %: 2 %
    assert b["drum_work_from_contacts_torque_J"] == pytest.approx(b["drum_work_J"], rel=0.02)
