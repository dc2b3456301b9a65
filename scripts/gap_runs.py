"""The thesis-gap experiments side by side: DEM runs of the base case, each with one modelling
choice changed, compared on the same quantities (docs/validation.md, "The gap to the thesis").

Per run folder: the condition fields it changes against the first folder given, the headline S of
the top class on both energy bases with 95 % intervals (no weakening, the thesis's material), the
effective energy rate Σ(E - 0.3 J/kg)⁺ per rock and second (total and normal basis, per partner
kind; the thesis quotes 0.325 / 0.350 / 0.352 J/kg/s at 0.6 / 0.7 / 0.8 of critical speed with 8 mm
lifters, §3.4.6), the mean ball and rock speeds (Fig. 3.3), the charge's shoulder and toe angles
and the power draw, all over the recording window.

    python scripts/gap_runs.py BASE_RUN OTHER_RUN ... [--csv OUT.csv] [--md]

The runs themselves: `pygrind run --out NAME --set FIELD=VALUE ...` from one frozen tree
(scripts/sensitivity_runs.sh runs the set of docs/validation.md and calls this script).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

import pygrind
from pygrind.config import changed_fields
from pygrind.energy.analysis import effective_energy_rate
from pygrind.energy.store import load_energy
from pygrind.refdem.metrics import run_metrics

#: §3.4.6 (Fig. 3.50a): Σ(E - 0.3 J/kg)⁺ per rock and second, 8 mm lifters, per speed fraction
THESIS_EFF_RATE_J_PER_KG_S = {0.6: 0.325, 0.7: 0.350, 0.8: 0.352}


def changes(base: dict, cfg: dict) -> str:
    """'section.field=value' of every condition field that differs from base (the name aside)."""
    return ", ".join(f"{name}={v}" for name, _, v in changed_fields(base, cfg)) or "(base)"


def interval(row: dict) -> tuple[float, float, float]:
    """S (1/min) and its 95 % interval from a headline row (half-width relative)."""
    s, hw = float(row["S_per_min"]), float(row["ci95_half_width_rel"])
    return s, s * (1 - hw), s * (1 + hw)


def run_row(run: Path, base_cfg: dict) -> dict:
    folder = pygrind.RunFolder(run)
    cond = folder.config.to_dict()
    rate = folder.rate(classes=[0])
    tot, nor = interval(rate.headline[0]["no_weakening"]), interval(rate.rival["no_weakening"])
    eff = effective_energy_rate(load_energy(run, recorded_only=True))
    m = run_metrics(run)
    phi = float(cond["mill"]["speed_fraction"])
    return {"run": run.name, "changed": changes(base_cfg, cond), "speed_fraction": phi,
            "lifter_height_mm": cond["mill"].get("lifter_height_mm"),
            "S_total_per_min": tot[0], "S_total_lo": tot[1], "S_total_hi": tot[2],
            "S_normal_per_min": nor[0], "S_normal_lo": nor[1], "S_normal_hi": nor[2],
            **{f"eff_{k}_J_per_kg_s": v for k, v in eff.items()},
            "thesis_eff_8mm_J_per_kg_s": THESIS_EFF_RATE_J_PER_KG_S.get(round(phi, 2), np.nan),
            "ball_speed_m_s": m["ball_speed_m_s"], "rock_speed_m_s": m["rock_speed_m_s"],
            "shoulder_deg": m["shoulder_deg"], "toe_deg": m["toe_deg"], "power_W": m["power_W"],
            "T_rec_s": rate.T_rec_s}


def markdown(t: pd.DataFrame) -> str:
    """The table of docs/validation.md: one row per run."""
    head = ("| run | changed | S total [95 %] | S normal [95 %] | eff. rate total (ball / wall / rock) | "
            "eff. rate normal | thesis (8 mm) | ball / rock speed m/s | shoulder / toe deg | power W |")
    lines = [head, "|" + "|".join("---" for _ in range(head.count("|") - 1)) + "|"]
    for _, r in t.iterrows():
        lines.append(
            f"| {r.run} | {r.changed} | {r.S_total_per_min:.2f} [{r.S_total_lo:.2f}, {r.S_total_hi:.2f}] | "
            f"{r.S_normal_per_min:.2f} [{r.S_normal_lo:.2f}, {r.S_normal_hi:.2f}] | "
            f"{r.eff_total_J_per_kg_s:.2f} ({r.eff_total_ball_J_per_kg_s:.2f} / {r.eff_total_wall_J_per_kg_s:.2f} / "
            f"{r.eff_total_rock_J_per_kg_s:.2f}) | {r.eff_normal_J_per_kg_s:.2f} | "
            f"{'-' if np.isnan(r.thesis_eff_8mm_J_per_kg_s) else f'{r.thesis_eff_8mm_J_per_kg_s:.3f}'} | "
            f"{r.ball_speed_m_s:.3f} / {r.rock_speed_m_s:.3f} | {r.shoulder_deg:.0f} / {r.toe_deg:.0f} | "
            f"{r.power_W:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", type=Path, nargs="+", help="run folders; the first is the base")
    ap.add_argument("--csv", type=Path, default=None, help="write the table as CSV")
    ap.add_argument("--md", action="store_true", help="print the table as markdown")
    a = ap.parse_args(argv)
    base_cfg = pygrind.RunFolder(a.runs[0]).config.to_dict()
    t = pd.DataFrame([run_row(r, base_cfg) for r in a.runs])
    if a.csv:
        t.to_csv(a.csv, index=False)
    print(markdown(t) if a.md else t.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
