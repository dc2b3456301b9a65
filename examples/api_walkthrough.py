"""pygrind as a library: condition -> DEM run -> collision energies -> S -> batch kinetics.

    python examples/api_walkthrough.py [OUT_DIR]        (needs LIGGGHTS; about half a minute)

The condition is tiny (a coarse 9.44 mm feed, stages of a few tenths of a second, one rank) so that
it runs quickly: its S comes from a 0.06 s record and is far from converged.  It shows the calls;
the thesis base case is ``pygrind.MillConfig()`` with its default times.  ``pygrind.Material(gamma_D=2.0)`` would add S with Tavares-King weakening (slower on a
record this short: the window is repeated many times).
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pygrind

EXAMPLES = Path(__file__).resolve().parent
TINY = dict(name="walkthrough", rock={"top_size_mm": 9.44, "filling_U": 0.5},
            sim={"settle_time_s": 0.15, "stabilization_time_s": 0.02, "record_time_s": 0.06,
                 "snapshot_interval_s": 0.05, "thermo_interval_s": 0.01},
            energy={"mode": "default"})
ONE_RANK = pygrind.LiggghtsProfile(n_ranks=1, progress=False)    # machine settings: not part of the condition


def main(out="runs/api-walkthrough"):
    out = Path(out)
    run = pygrind.run(pygrind.MillConfig().replace(**TINY), out / "run", ONE_RANK)   # LIGGGHTS -> RunFolder
    events = run.energy().recorded()                                          # collision energies
    print(f"{run.path}: {run.summary.status}, {len(events)} recorded collisions, {len(run.series)} thermo "
          f"rows, mean power {run.summary.mean_power_W_after_stabilization:.1f} W")
    S = pygrind.rate(run, pygrind.Material(xE0_Jmm_per_kg=2.0, Eb_J_per_kg=8.1))   # -> RateResult
    print(S.table[["size_mm", "S_per_min", "S_ci95_low_per_min", "S_ci95_high_per_min", "S_eq320_per_min"]]
          .to_string())
    S.save()                                                                  # run/analysis: rate.json, figures
    lab = pygrind.load_kinetics_spec(EXAMPLES / "kinetics_feed.toml")         # breakage function, times
    spec = dataclasses.replace(lab, sieves_mm=lab.sieves_mm * S.top_size_mm / lab.sieves_mm[0],
                               rate=dataclasses.replace(lab.rate, A_per_min=S.S()))   # S_1 = the DEM's S
    k = pygrind.solve_kinetics(spec)                                          # -> KineticsResult
    print(k.p80.to_string(index=False))
    k.save(out / "kinetics")                                                  # csv, summary.json, figure
    return run, S, k


if __name__ == "__main__":
    main(*sys.argv[1:2])
