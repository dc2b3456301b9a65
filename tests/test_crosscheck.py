"""Short integration test of `pygrind crosscheck`: both engines on a tiny condition, one table."""
import json
import math

import pytest

from pygrind.refdem.crosscheck import CROSSCHECK_RANKS, ROWS, crosscheck_config, format_table, run_crosscheck

pytestmark = pytest.mark.liggghts

TINY = ["sim.settle_time_s=0.15", "sim.stabilization_time_s=0.05", "sim.record_time_s=0.1"]


def test_crosscheck_tiny(tmp_path, liggghts):
    cfg = crosscheck_config(None, TINY)
    assert cfg.rock.top_size_mm == 9.44 and CROSSCHECK_RANKS == 1
    res = run_crosscheck(cfg, tmp_path, progress=False)       # the user's profile on CROSSCHECK_RANKS ranks
    assert json.loads((tmp_path / "liggghts" / "summary.json").read_text())["engine"]["n_ranks"] == 1
    rows = {r["metric"]: r for r in res["rows"]}
    assert set(rows) == {k for k, _ in ROWS}
    for key in ("power_W", "ball_speed_m_s", "rock_speed_m_s", "rate_per_rock_per_s"):
        assert math.isfinite(rows[key]["liggghts"]) and rows[key]["liggghts"] > 0
        assert math.isfinite(rows[key]["numpy"]) and rows[key]["numpy"] > 0
    # the same mill and contact law: the bulk motion agrees even this early in the run
    assert 0.7 < rows["ball_speed_m_s"]["ratio"] < 1.3
    saved = json.loads((tmp_path / "crosscheck.json").read_text())
    assert saved["rows"][0]["metric"] == "power_W"
    assert (tmp_path / "spectra.png").stat().st_size > 1000
    # the atoms dump's tangential velocities (rotating shell and lifters included) agree with the
    # contact law's wherever a contact sticks, so they can stand in for it where it slides
    import h5py
    with h5py.File(tmp_path / "liggghts" / "energy.h5") as f:
        st = json.loads(f.attrs["extract_stats"])
    assert st["vt_check_rows"] > 1000 and st["vt_check_agree_fraction"] > 0.999
    assert "ratio" in format_table(res)
    # finished runs are reused, not re-run
    mtime = (tmp_path / "liggghts" / "summary.json").stat().st_mtime
    run_crosscheck(cfg, tmp_path, progress=False)
    assert (tmp_path / "liggghts" / "summary.json").stat().st_mtime == mtime
