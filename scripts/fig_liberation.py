"""Reproduce the Chapter-4 figures of Lee (2022) with the example specs (mm, min).

* Fig. 4.4  - size distributions over time for feed/concentrate/middling/tailing (size-only model)
* Fig. 4.13 - grade distribution by size of the middling at 1, 2, 4, 8 min
* Fig. 2.4  - Andrews-Mika diagram of the concentrate feed particle
* Fig. 4.15 - time to 80 % liberation of the concentrate and the P80 then

Prints the time/P80 against the thesis (~38 min, ~0.060 mm) for several assumptions about the
feed's grade distribution, which the thesis does not tabulate.

    .venv/bin/python scripts/fig_liberation.py [--out fig_liberation_out]
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from pygrind.kinetics import plots as kplots
from pygrind.kinetics.model import (breakage_matrix, cumulative_breakage, representative_sizes_mm, solve_batch,
                                    specific_rates)
from pygrind.kinetics.spec import load_kinetics_spec
from pygrind.liberation import batch as liberation_batch
from pygrind.liberation import plots as lplots
from pygrind.liberation.model import degree_of_liberation, grade_distribution_by_size, time_to_liberation
from pygrind.liberation.spec import load_liberate_spec

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
THESIS = (38.0, 0.060)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="fig_liberation_out")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)

    # Fig. 4.4
    for name in ("feed", "concentrate", "middling", "tailing"):
        s = load_kinetics_spec(EX / f"kinetics_{name}.toml")
        S = specific_rates(s.sieves_mm, s.rate)
        b = breakage_matrix(cumulative_breakage(s.sieves_mm, s.breakage))
        w = solve_batch(S, b, s.feed, s.times_min)
        kplots.fig_size_distributions(s.sieves_mm, s.times_min, w, out / f"fig4_4_{name}.png",
                                     title=f"{name}: size distributions (cf. Fig. 4.4)")

    # Fig. 4.13 (middling, 1-8 min)
    sm = load_liberate_spec(EX / "liberate_middling.toml")
    model, w0, _ = liberation_batch.build_liberation(sm)
    for t in (1.0, 2.0, 4.0, 8.0):
        gd = grade_distribution_by_size(model.solve(w0, [t])[0])
        lplots.fig_grade_by_size(sm.sieves_mm, gd, [0, 2, 4, 6], out / f"fig4_13_middling_{t:g}min.png", t)

    # Fig. 2.4 and 4.15 (concentrate)
    sc = load_liberate_spec(EX / "liberate_concentrate.toml")
    mid = representative_sizes_mm(sc.sieves_mm, sc.texture.class_size)     # the spec's d_p convention
    lplots.fig_andrews_mika(sc.feed_grade, float(mid[0]), sc.texture.D_lib_mm, sc.texture.delta0,
                           out / "fig2_4_andrews_mika.png", float(mid[-1]))
    print(f"{'feed grade assumption':48s} {'L(0)':>6s} {'t80 (min)':>10s} {'P80 (mm)':>9s}")
    variants = [("crushed from 9.5 mm (example spec)", dict()),
                ("crushed from 2.0 mm", dict(parent_size_mm=2.0)),
                ("crushed from 50 mm", dict(parent_size_mm=50.0)),
                ("narrow: unliberated, two classes around 0.73", dict(grade_model="narrow"))]
    for label, change in variants:
        spec = dataclasses.replace(sc, **change)
        model, w0, _ = liberation_batch.build_liberation(spec)
        r = time_to_liberation(model, w0, 0.8)
        L0 = float(degree_of_liberation(model.solve(w0, [0.0]))[0])
        print(f"{label:48s} {L0:6.3f} {r.time_min:10.2f} {r.p80_mm:9.4f}")
        if not change:
            t = np.arange(0.0, 64.5, 0.5)
            L = degree_of_liberation(model.solve(w0, t))
            wt = model.solve(w0, [r.time_min])[0].sum(-1)
            lplots.fig_liberation(t, L, sc.sieves_mm, wt, r, out / "fig4_15_concentrate.png", THESIS)
    print(f"{'thesis (Fig. 4.15)':48s} {'':6s} {THESIS[0]:10.2f} {THESIS[1]:9.4f}")
    print(f"figures in {out}/")


if __name__ == "__main__":
    main()
