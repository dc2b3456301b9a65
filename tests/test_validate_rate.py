"""scripts/validate_rate.py on a synthetic energy.h5 with known statistics: the script runs end to
end, the headline is window-independent where Eq. (3.20) grows, and the re-allocations it reports
(normal basis, wall share) move S the way the data dictate."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from pygrind.breakage.synthetic import write_synthetic

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("val")
    run = tmp / "run"
    # five sizes x 60 rocks, 4 s recorded, energies spread widely (sigma_ln 1.5): strong dispersion
    write_synthetic(run, rocks_per_size=60, rate_per_s=30, median_J_per_kg=0.3, sigma_ln=1.5,
                    record_time_s=4.0, seed=5)
    out = tmp / "out"
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "validate_rate.py"), str(run), "--out", str(out),
                        "--runs", str(run)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads((out / "validate_rate.json").read_text()), out


def test_window_study_headline_flat_eq320_rising(report):
    res, out = report
    rows = res["window_study"]["total"]
    assert [r["window_s"] for r in rows] == [0.25, 0.5, 1.0, 2.0, 4.0]
    dem = [r["S_dem"] for r in rows]
    assert max(dem) / min(dem) < 1.1                              # the synthetic process is stationary
    s320 = [r["S_eq320"] for r in rows]
    assert all(b > a for a, b in zip(s320, s320[1:])) and s320[0] < 0.5 * dem[0]
    for name in ("window_study.png", "survival_real.png", "spectrum_by_partner.png", "validate_rate.md"):
        assert (out / name).stat().st_size > 500


def test_sensitivities_follow_the_data(report):
    res, _ = report
    S = {r["case"]: r["S_dem"] for r in res["sensitivity"]}
    total, normal = S["total basis (stored)"], S["normal basis (Eq. 3.4 damping work only)"]
    assert normal < total                                          # 80 % of each event is normal here
    assert S["rock-wall energy x 0 (default x 1)"] < S["rock-wall energy x 0.5 (default x 1)"] < total
    assert S["total basis, rock-wall contacts left out"] == pytest.approx(S["rock-wall energy x 0 (default x 1)"],
                                                                          rel=1e-9)
    head = {r["case"]: r for r in res["headline"]}
    hb = head["total basis"]
    assert hb["ci95_per_min"][0] < hb["S_per_min"] < hb["ci95_per_min"][1] and hb["converged"]
    assert head["total basis, weakening gamma_D = 2"]["S_per_min"] > hb["S_per_min"]
    run = res["runs"][0]                                            # the run compared with itself
    assert run["changed"] == "none" and run["total"]["S_per_min"] == pytest.approx(hb["S_per_min"], rel=1e-12)
    er = res["effective_energy_rate_J_per_kg_s"]
    parts = sum(er[f"total, {k} partners"] for k in ("rock", "ball", "wall"))
    assert parts == pytest.approx(er["total"], rel=1e-9)
