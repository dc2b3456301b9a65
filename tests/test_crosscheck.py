"""Short integration test of `pygrind crosscheck`: both engines on a tiny condition, one table."""
import json
import math

import pytest

from pygrind.errors import UserError
from pygrind.refdem.crosscheck import (CROSSCHECK_RANKS, QUICK_RECORD_S, ROWS, crosscheck_config, format_table,
                                       recompute, run_crosscheck)
from pygrind.refdem.ratio_intervals import VERDICTS

pytestmark = pytest.mark.liggghts

# --quick, shortened further; snapshots often enough for a few in each of the 4 record blocks
TINY = ["sim.settle_time_s=0.15", "sim.stabilization_time_s=0.05", "sim.record_time_s=0.1",
        "sim.snapshot_interval_s=0.005"]


def test_crosscheck_tiny(tmp_path, liggghts):
    assert crosscheck_config(None, quick=True).sim.record_time_s == QUICK_RECORD_S
    cfg = crosscheck_config(None, TINY, quick=True)
    assert cfg.rock.top_size_mm == 9.44 and CROSSCHECK_RANKS == 1
    res = run_crosscheck(cfg, tmp_path, progress=False).result       # the user's profile on CROSSCHECK_RANKS ranks
    assert json.loads((tmp_path / "liggghts" / "summary.json").read_text())["engine"]["n_ranks"] == 1
    # on 2 cores the numpy DEM turned LIGGGHTS' settled bed beside LIGGGHTS' rotation, as a child
    # process with its own log; the wall times of both and of the whole are kept
    w = res["wall_time_s"]
    assert w["concurrent"] is True and (tmp_path / "numpy.log").exists()
    assert 0 < w["liggghts"] < w["crosscheck"] and 0 < w["numpy"] < w["crosscheck"]
    ns = json.loads((tmp_path / "numpy" / "summary.json").read_text())
    assert ns["durations_s"]["settle"] == pytest.approx(cfg.sim.settle_time_s, abs=1e-4) and ns["status"] == "complete"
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
    # every row has a 95 % interval (or says why not) and a verdict; the table prints both
    for r in res["rows"]:
        assert r["verdict"] in VERDICTS
        lo, hi = r["ci95"]
        if r["metric"] in ("power_W", "ball_speed_m_s", "rock_speed_m_s", "rocks_next_to_balls",
                           "rate_per_rock_per_s", "S_per_min"):
            assert 0 < lo <= r["ratio"] <= hi < math.inf
        assert r["verdict"] == "agrees" or r["note"]
    text = format_table(res)
    assert "95 % interval" in text and "verdict" in text
    assert f"inconclusive of {len(ROWS)}" in text.splitlines()[-1]
    # the per-block values of both runs are kept, and the table recomputes from them alone
    for eng in ("liggghts", "numpy"):
        b = saved["blocks"][eng]
        assert b["n_blocks"] == 4 and min(b["n_snapshots"]) >= 3
        assert all(len(m["num"]) == 4 for m in b["metrics"].values()) and len(b["S"]["loo_per_min"]) == 4
    again = recompute(tmp_path).result
    assert json.dumps([r["ci95"] for r in again["rows"]]) == json.dumps([r["ci95"] for r in res["rows"]])
    # finished runs are reused, not re-run
    mtime = (tmp_path / "liggghts" / "summary.json").stat().st_mtime
    run_crosscheck(cfg, tmp_path, progress=False)
    assert (tmp_path / "liggghts" / "summary.json").stat().st_mtime == mtime
    # ...but only for the same condition
    with pytest.raises(UserError, match="another condition"):
        run_crosscheck(crosscheck_config(None, TINY[:2] + ["sim.record_time_s=0.2"]), tmp_path, progress=False)
