"""The cross-check's ratio intervals and verdicts on synthetic block values (no engine needed)."""
import json
import math

import numpy as np
import pytest

from pygrind.refdem import ratio_intervals as ri
from pygrind.refdem.crosscheck import ROWS, format_table, recompute, result_from_blocks
from pygrind.refdem.metrics import MIN_SNAPSHOTS_PER_BLOCK


def test_expanded_tail_widens_few_blocks_and_tends_to_the_nominal_tail():
    assert ri.expanded_tail(4) < ri.expanded_tail(8) < ri.expanded_tail(64) < 0.025
    assert ri.expanded_tail(10_000) == pytest.approx(0.025, rel=1e-3)
    with pytest.raises(ValueError, match="at least 2"):
        ri.expanded_tail(1)


@pytest.mark.parametrize("ratio, lo, hi, expected", [
    (1.00, 0.93, 1.07, "agrees"),
    (1.30, 1.20, 1.40, "disagrees"),
    (0.70, 0.64, 0.76, "disagrees"),
    (1.10, 1.02, 1.18, "inconclusive"),         # precise, but straddles the upper edge
    (1.00, 0.86, 1.14, "inconclusive"),         # inside the band but +-14 %: not precise enough
    (1.60, 1.30, 1.90, "inconclusive"),         # outside, but +-19 %
    (1.00, math.nan, math.nan, "inconclusive"),
])
def test_verdict(ratio, lo, hi, expected):
    assert ri.verdict(ratio, lo, hi) == expected


def test_record_needed_scales_as_the_square_of_the_half_width():
    # +-20 % at 1 s, ratio 1: +-10 % needs 4x the record
    assert ri.record_needed_s(1.0, 1.0, 0.8, 1.2) == pytest.approx(4.0)
    # ratio 1.1: the interval must clear 1.15, i.e. +-4.5 %
    assert ri.record_needed_s(1.0, 1.1, 1.0, 1.2) == pytest.approx((0.1 / 1.1 / (0.05 / 1.1)) ** 2)
    assert ri.record_needed_s(1.0, 1.15, 1.0, 1.3) == math.inf      # on the edge
    assert ri.record_needed_s(3.0, 1.0, 0.95, 1.05) == 3.0          # already precise


def test_poisson_interval_of_equal_counts_and_exposure_scaling():
    lo, hi = ri.poisson_ratio_interval(1000, 1.0, 1000, 1.0)
    assert lo < 1 < hi
    assert (hi - lo) / 2 == pytest.approx(1.96 * math.sqrt(2 / 1000), rel=0.05)
    lo2, hi2 = ri.poisson_ratio_interval(1000, 2.0, 1000, 1.0)        # twice the exposure: half the rate
    assert (lo2, hi2) == pytest.approx((lo / 2, hi / 2))
    assert ri.poisson_ratio_interval(0, 1.0, 5, 1.0)[0] == 0.0
    assert ri.poisson_ratio_interval(5, 1.0, 0, 1.0)[1] == math.inf
    assert all(math.isnan(v) for v in ri.poisson_ratio_interval(0, 1.0, 0, 1.0))


def test_poisson_interval_covers_at_least_nominally():
    rng = np.random.default_rng(1)
    n = rng.poisson(50.0, size=(400, 2))
    cover = [lo <= 1.0 <= hi for lo, hi in (ri.poisson_ratio_interval(a, 1.0, b, 1.0) for a, b in n)]
    assert np.mean(cover) >= 0.94


def _boot_interval(va, vb, expand=True, n_boot=2000, seed=0):
    ga, gb = np.random.default_rng(seed), np.random.default_rng(seed + 1)
    ra = ri.replicates(va, np.ones_like(va), ri.bootstrap_weights(len(va), n_boot, ga))
    rb = ri.replicates(vb, np.ones_like(vb), ri.bootstrap_weights(len(vb), n_boot, gb))
    return ri.bootstrap_ratio_interval(ra, rb, min(len(va), len(vb)), expand=expand)


def test_bootstrap_coverage_on_skewed_blocks():
    """Gamma block values (CV 30 %), true ratio 1, 8 blocks per run: the expanded percentile interval
    covers about 95 %; the plain percentile interval undercovers."""
    rng = np.random.default_rng(7)
    trials, nb, k = 300, 8, 11.0
    hit, hit_plain = 0, 0
    for i in range(trials):
        va, vb = rng.gamma(k, 1 / k, nb), rng.gamma(k, 1 / k, nb)
        lo, hi = _boot_interval(va, vb, True, 1000, i)
        plo, phi = _boot_interval(va, vb, False, 1000, i)
        hit += lo <= 1.0 <= hi
        hit_plain += plo <= 1.0 <= phi
    assert 0.91 <= hit / trials <= 0.99
    assert hit_plain < hit


def test_ratio_known_to_be_one_agrees_at_long_record_and_not_at_short():
    rng = np.random.default_rng(3)
    short = _boot_interval(1 + 0.1 * rng.standard_normal(4), 1 + 0.1 * rng.standard_normal(4))
    long = _boot_interval(1 + 0.1 * rng.standard_normal(200), 1 + 0.1 * rng.standard_normal(200))
    ratio = 1.0
    assert ri.verdict(ratio, *short) == "inconclusive"
    assert ri.verdict(ratio, *long) == "agrees"
    assert long[1] - long[0] < (short[1] - short[0]) / 3


def test_jackknife_ratio_interval_is_log_symmetric_and_widens_with_scatter():
    loo_a = np.array([10.1, 9.9, 10.2, 9.8, 10.0, 10.05])
    lo, hi = ri.jackknife_ratio_interval(10.0, loo_a, 5.0, loo_a / 2)
    assert lo < 2.0 < hi and lo * hi == pytest.approx(4.0)
    lo2, hi2 = ri.jackknife_ratio_interval(10.0, 10 + 2 * (loo_a - 10), 5.0, loo_a / 2)
    assert hi2 - lo2 > hi - lo
    assert all(math.isnan(v) for v in ri.jackknife_ratio_interval(0.0, loo_a, 5.0, loo_a))


def _run_blocks(rng, nb, scale=1.0, n_snap=5):
    """Synthetic per-block data of one run in crosscheck.json's layout."""
    m = {}
    for key, _ in ROWS:
        if key == "S_per_min":
            continue
        if key.startswith("n_above"):
            m[key] = {"kind": "count", "num": rng.poisson(400 * scale, nb).tolist(), "den": [1 / nb] * nb}
        elif key == "rate_per_rock_per_s":
            m[key] = {"kind": "rate", "num": rng.poisson(40000 * scale, nb).tolist(), "den": [100.0] * nb}
        else:
            m[key] = {"kind": "mean", "num": (20 * scale * (1 + 0.03 * rng.standard_normal(nb))).tolist(),
                      "den": [20.0] * nb}
    S = 10 * scale
    return {"block_s": 0.85, "n_blocks": nb, "record_s": 0.85 * nb, "n_rocks": 100,
            "n_snapshots": [n_snap] * nb, "metrics": m,
            "S": {"S_per_min": S, "loo_per_min": (S * (1 + 0.01 * rng.standard_normal(nb))).tolist(),
                  "n_blocks": nb, "block_s": 0.85}}


def test_table_from_blocks_decides_and_recomputes_from_the_saved_file(tmp_path):
    rng = np.random.default_rng(5)
    blocks = {"liggghts": _run_blocks(rng, 8), "numpy": _run_blocks(rng, 8)}
    res = result_from_blocks(blocks)
    rows = {r["metric"]: r for r in res["rows"]}
    assert set(rows) == {k for k, _ in ROWS}
    assert rows["rate_per_rock_per_s"]["interval_method"] in ("block bootstrap", "Poisson")
    assert rows["S_per_min"]["interval_method"] == "jackknife"
    assert rows["power_W"]["verdict"] == "agrees" and rows["S_per_min"]["verdict"] == "agrees"
    for r in rows.values():
        lo, hi = r["ci95"]
        assert lo <= r["ratio"] <= hi
        assert r["verdict"] in ri.VERDICTS
    # counts of 400 per block: Poisson is about +-3.5 % on 3200 events; the wider interval is used
    c = rows["n_above_3_J_per_kg"]
    assert c["ci95"][1] - c["ci95"][0] >= c["ci95_poisson"][1] - c["ci95_poisson"][0] - 1e-12
    assert c["ci95"][1] - c["ci95"][0] >= c["ci95_bootstrap"][1] - c["ci95_bootstrap"][0] - 1e-12
    text = format_table(res)
    assert "95 % interval" in text and "agree" in text.splitlines()[-1]
    (tmp_path / "crosscheck.json").write_text(json.dumps(res))
    again = recompute(tmp_path).result
    assert np.ravel([r["ci95"] for r in again["rows"]]) == pytest.approx(np.ravel([r["ci95"] for r in res["rows"]]))


def test_too_few_snapshots_per_block_leaves_snapshot_rows_undecided():
    rng = np.random.default_rng(6)
    few = MIN_SNAPSHOTS_PER_BLOCK - 1
    blocks = {"liggghts": _run_blocks(rng, 8, n_snap=few), "numpy": _run_blocks(rng, 8)}
    rows = {r["metric"]: r for r in result_from_blocks(blocks)["rows"]}
    for key in ("shoulder_deg", "toe_deg", "rocks_next_to_balls"):
        assert rows[key]["verdict"] == "inconclusive" and "snapshot" in rows[key]["note"]
    assert rows["power_W"]["verdict"] == "agrees"


def test_a_real_disagreement_is_found():
    rng = np.random.default_rng(8)
    a, b = _run_blocks(rng, 8, scale=1.3), _run_blocks(rng, 8)
    rows = {r["metric"]: r for r in result_from_blocks({"liggghts": a, "numpy": b})["rows"]}
    assert rows["power_W"]["verdict"] == "disagrees"
    assert rows["n_above_1_J_per_kg"]["verdict"] == "disagrees"


def test_projection_counts_the_blocks_a_longer_record_brings():
    # 1 s in 4 blocks -> 8 s in 9 blocks of a 0.85 s revolution: 1/sqrt(8) and t_8 / t_3
    from scipy.stats import t
    hw = ri.projected_half_width_rel(0.3, 1.0, 4, 8.0, 0.85)
    assert hw == pytest.approx(0.3 / math.sqrt(8) * t.ppf(0.975, 8) / t.ppf(0.975, 3))
    assert ri.projected_half_width_rel(0.3, 1.0, 4, 8.0, 0.85, student=False) == pytest.approx(0.3 / math.sqrt(8))
    T = ri.record_needed_s(1.0, 1.0, 0.7, 1.3, n_blocks=4, revolution_s=0.85, student=True)
    assert T < ri.record_needed_s(1.0, 1.0, 0.7, 1.3) == pytest.approx(9.0)
    assert ri.projected_half_width_rel(0.3, 1.0, 4, T, 0.85) == pytest.approx(0.1, rel=1e-3)


def test_jackknife_se_rel_of_a_mean_is_the_standard_error():
    rng = np.random.default_rng(9)
    v = 10 + rng.standard_normal(12)
    se = ri.jackknife_se_rel(v, np.ones(12))
    assert se == pytest.approx(v.std(ddof=1) / math.sqrt(12) / v.mean())


def test_projected_half_widths_shrink_with_the_record():
    from pygrind.refdem.crosscheck import projected_half_widths
    run = _run_blocks(np.random.default_rng(10), 8)
    run["revolution_s"] = 0.85
    now, later = projected_half_widths(run, run["record_s"]), projected_half_widths(run, 4 * run["record_s"])
    assert set(now) == {k for k, _ in ROWS}
    for k in now:
        assert 0 < later[k] < now[k]
    # 3200 counts of >3 J/kg per run: Poisson alone gives 1.96 sqrt(2/3200) ~ 4.9 %
    assert now["n_above_3_J_per_kg"] >= 1.96 * math.sqrt(2 / sum(run["metrics"]["n_above_3_J_per_kg"]["num"]))
