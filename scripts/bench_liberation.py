"""Benchmark: 20-size x 12-grade x 5-D_lib size-grade simulation to 64 min (target < 2 s).

Prints measured wall times of model assembly (grade transfer with mean-grade root finding,
b_ij,kl, S_ij) and of the matrix-exponential solution on a 1-min output grid, plus the
conservation errors.  Units: mm, min.

    .venv/bin/python scripts/bench_liberation.py [--repeat 3]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from pygrind.kinetics.model import representative_sizes_mm, sqrt2_sieves
from pygrind.liberation.model import (GradeLaw, GradeSample, SizeGradeModel, Texture, degree_of_liberation,
                                      feed_grade_distribution, feed_state, mineral_mass)

SAMPLES = [GradeSample("feed", 0.44, 0.295, 0.8323, 0.4956, 0.6152, 3.6968),
           GradeSample("concentrate", 0.73, 0.295, 0.8844, 0.5757, 0.6569, 3.3023),
           GradeSample("middling", 0.41, 0.295, 0.8477, 0.4996, 0.6378, 4.2308),
           GradeSample("tailing", 0.0, 0.295, 0.7014, 0.3591, 0.5242, 4.1820)]
D_LIB_MM = (0.54503, 0.43338, 0.21420, 0.09380, 0.04048)     # Table 4.5, concentrate


def run_once(n_sizes=20, t_end=64.0, dt=1.0):
    t0 = time.perf_counter()
    law = GradeLaw.from_samples(SAMPLES)
    tex = Texture(D_LIB_MM, 1.3, 1.6)
    x = sqrt2_sieves(0.59, n_sizes)
    model = SizeGradeModel(x, law, tex)
    t1 = time.perf_counter()
    sf = np.zeros(n_sizes)
    sf[0] = 1.0
    w0 = feed_state(sf, feed_grade_distribution("crushed", 0.73, representative_sizes_mm(x, tex.class_size)[0], 9.5, tex))
    times = np.arange(0.0, t_end + 0.5 * dt, dt)
    w = model.solve(w0, times)
    t2 = time.perf_counter()
    L = degree_of_liberation(w)
    m0 = mineral_mass(w[0])
    return dict(build=t1 - t0, solve=t2 - t1, total=t2 - t0, n_times=times.size,
                mass_err=float(np.abs(w.sum((1, 2)) - 1).max()),
                mineral_err=float(np.abs(mineral_mass(w) - m0).max()), L64=float(L[-1]),
                state=model.M.shape)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sizes", type=int, default=20)
    a = ap.parse_args()
    rows = [run_once(a.sizes) for _ in range(a.repeat)]
    r = rows[0]
    print(f"size-grade model: {a.sizes} sizes x 12 grades x {len(D_LIB_MM)} D_lib, "
          f"state {r['state'][1]} per D_lib, {r['n_times']} output times to 64 min")
    for k, row in enumerate(rows):
        print(f"  run {k + 1}: build {row['build']:.3f} s, solve {row['solve']:.3f} s, "
              f"total {row['total']:.3f} s")
    best = min(row["total"] for row in rows)
    print(f"best total {best:.3f} s (target < 2 s: {'PASS' if best < 2.0 else 'FAIL'})")
    print(f"mass error {r['mass_err']:.2e}, mineral error {r['mineral_err']:.2e}, "
          f"degree of liberation at 64 min {r['L64']:.4f}")


if __name__ == "__main__":
    main()
