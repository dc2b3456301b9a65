"""scripts/reproduce_thesis.py: the table of thesis numbers beside pygrind's (Lee 2022, Ch. 3-4)."""
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "reproduce_thesis.py"


def _module():
    spec = importlib.util.spec_from_file_location("reproduce_thesis", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod                 # dataclasses look their module up while it loads
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    p = subprocess.run([sys.executable, str(SCRIPT), "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert "| # | ch. |" in p.stdout                        # the table is printed too
    return json.loads((out / "table.json").read_text()), (out / "table.md").read_text()


def _row(rows, text):
    hits = [r for r in rows if text in r["quantity"]]
    assert len(hits) == 1, [r["quantity"] for r in hits]
    return hits[0]


def test_table_has_enough_finite_rows_and_runs_under_a_minute(table):
    res, md = table
    rows = res["rows"]
    computable = [r for r in rows if r["computable"]]
    assert len(computable) >= 10
    for r in computable:
        assert r["pygrind"] is not None and math.isfinite(r["pygrind"]), r["quantity"]
        assert r["ratio"] == pytest.approx(r["pygrind"] / r["thesis"])
    assert {r["chapter"] for r in computable} == {3, 4}
    assert res["elapsed_s"] < 60.0
    assert md.count("\n| ") >= len(rows) + 1                 # one markdown line per row (+ header)


def test_concentrate_liberation_target_within_ten_percent(table):
    rows = table[0]["rows"]
    t = _row(rows, "grinding time to 80 % liberation")
    p = _row(rows, "concentrate: P80 at that time")
    assert t["thesis"] == 38.0 and p["thesis"] == 0.060      # §4.3.3
    assert t["pygrind"] == pytest.approx(38.0, rel=0.10)
    assert p["pygrind"] == pytest.approx(0.060, rel=0.10)
    assert t["within_tolerance"] is True and p["within_tolerance"] is True
    assert any("feed grade distribution" in a for a in t["assumed"])      # flagged as assumed
    c = table[0]["conventions"]
    assert (c["rate_reference"], c["rate_class_size"], c["liberation_class_size"]) == ("top", "upper", "upper")


def test_crossover_and_round_trips(table):
    rows = table[0]["rows"]
    x = _row(rows, "P80 crossover of concentrate and tailing")
    assert 32.0 <= x["pygrind"] <= 36.0                      # "after grinding for over 32 min"
    d0, eta = _row(rows, "δ0 by least squares"), _row(rows, "η by least squares")
    assert d0["kind"] == eta["kind"] == "round trip"
    assert d0["pygrind"] == pytest.approx(1.3, rel=1e-3) and eta["pygrind"] == pytest.approx(1.6, rel=1e-3)
    dem = [r for r in rows if r["kind"] == "DEM run"]
    assert len(dem) == 2 and all(r["pygrind"] is None and "needs a DEM run" in r["note"] for r in dem)
    assert {r["thesis"] for r in dem} == {2.05, 2.07}                        # Eq. (3.20), slope


def test_sensitivity_reproduces_the_literal_reading(table):
    # the literal reading (x0 = 1 mm, geometric-mean d_p) gives 46.5 min and 0.080 mm
    sens = {s["reading"]: s for s in table[0]["sensitivity"]}
    lit = sens["x0 = 1 mm, d_p = geometric mean"]
    assert lit["time_min"] == pytest.approx(46.5, rel=0.01) and lit["p80_mm"] == pytest.approx(0.080, rel=0.01)
    assert lit["p80_at_38_mm"] > 0.09                        # no liberation reading can give 0.060 at 38 min
    top = sens["x0 = top class, d_p = upper sieve"]
    t_row = _row(table[0]["rows"], "grinding time to 80 % liberation")
    assert top["time_min"] == pytest.approx(t_row["pygrind"], rel=1e-9)  # the defaults are this reading


def test_run_folder_rows(tmp_path):
    mod = _module()
    run = tmp_path / "run"
    (run / "analysis").mkdir(parents=True)
    rate = {"material": {"xE0_Jmm_per_kg": 2.0, "strength": "constant", "Eb_J_per_kg": 8.1},
            "headline": [{"size_class": 1, "size_mm": 9.44, "no_weakening": {"S_per_min": 3.9,
                                                                           "ci95_per_min": [3.5, 4.3]}},
                         {"size_class": 2, "size_mm": 6.675, "no_weakening": {"S_per_min": 1.93,
                                                                            "ci95_per_min": [1.8, 2.06]}}]}
    (run / "analysis" / "rate.json").write_text(json.dumps(rate))
    rows = [r for r in mod.rows_chapter3(run) if r.kind == "DEM run"]
    assert [r.pygrind for r in rows] == [1.93, 1.93]          # the 6.675 mm class, without weakening
    assert rows[0].ratio == pytest.approx(1.93 / 2.05) and rows[1].ratio == pytest.approx(1.93 / 2.07)
    assert rows[0].interval == (1.8, 2.06) and "class 2" in rows[0].note
    rate["material"]["Eb_J_per_kg"] = 5.0
    (run / "analysis" / "rate.json").write_text(json.dumps(rate))
    assert "not the base case" in mod.rows_chapter3(run)[0].note


def test_bad_run_folder_is_a_one_line_error(tmp_path, capsys):
    mod = _module()
    assert mod.main(["--run", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "rate.json not found" in err and "pygrind rate" in err
    (tmp_path / "analysis").mkdir()
    (tmp_path / "analysis" / "rate.json").write_text('{"headline": [{"size_mm": 6.675}]}')
    assert mod.main(["--run", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no_weakening" in capsys.readouterr().err
