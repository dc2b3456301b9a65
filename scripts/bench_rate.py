"""Benchmark: S by Eq. (3.20) for 10^6 collision events over 100 material parameter sets.

Target: < 10 s on 2 cores.  Also times the per-collision weakening walk of one class.
Usage: .venv/bin/python scripts/bench_rate.py [--events 1000000] [--sets 100] [RUN_DIR]
(with RUN_DIR, its energy.h5 is used instead of synthetic data).
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from pygrind.breakage.cyclic import S_eq320_many, survival_collision, time_grid_s
from pygrind.breakage.histories import histories_from_energy, load_histories
from pygrind.breakage.params import Material
from pygrind.breakage.synthetic import SyntheticSpec, synthetic_data
from pygrind.energy.store import EnergyData


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir", nargs="?")
    ap.add_argument("--events", type=int, default=1_000_000)
    ap.add_argument("--sets", type=int, default=100)
    a = ap.parse_args()
    t0 = time.perf_counter()
    if a.run_dir:
        h = load_histories(a.run_dir)
    else:
        rocks_per_size = 100
        rate = a.events / (5 * rocks_per_size * 5.0)
        p, e, at = synthetic_data(SyntheticSpec(rocks_per_size=rocks_per_size, rate_per_s=rate,
                                                median_J_per_kg=0.05, sigma_ln=1.2, seed=1))
        h = histories_from_energy(EnergyData(pd.DataFrame(p), pd.DataFrame(e), at, "synthetic"))
    print(f"data: {h.n_rocks} rocks, {h.n_events} recorded events ({time.perf_counter() - t0:.2f} s to build)")
    rng = np.random.default_rng(0)
    mats = [Material(strength="size", Einf_J_per_kg=float(rng.uniform(0.5, 20)), x0f_mm=float(rng.uniform(5, 100)),
                     chi=float(rng.uniform(0.2, 1.5)), xE0_Jmm_per_kg=float(rng.uniform(0, 6)))
            for _ in range(a.sets)]
    t0 = time.perf_counter()
    S = S_eq320_many(h, mats)
    dt = time.perf_counter() - t0
    print(f"S (Eq. 3.20) for {h.n_events} events x {len(mats)} parameter sets: {dt:.3f} s "
          f"({dt / len(mats) * 1e3:.1f} ms per set; target < 10 s total) "
          f"S range {S.min():.3g}..{S.max():.3g} 1/min")
    hc = h.of_class(0)
    m = Material(gamma_D=2.0)
    t = time_grid_s(hc, m.replace(gamma_D=None), n=121)
    t0 = time.perf_counter()
    survival_collision(hc, m, t)
    print(f"per-collision weakening walk (class 0, {hc.n_rocks} rocks, {hc.n_events} events/window, "
          f"{t[-1] / 60:.2f} min of grinding): {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
