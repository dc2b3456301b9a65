#!/usr/bin/env bash
# Grinding in the DEM itself with the real LIGGGHTS (§3.4.1, Figs. 3.5-3.9).
# Accelerated breakage (xE0 = 2 J mm/kg as §3.4.1, E_b = 2 J/kg instead of 8.1, no weakening) on the coarse, half-filled
# condition of scripts/grind_demo.toml; cycles regenerate at 70 % of the cycle's starting top mass
# until 10 % of the initial top mass is left; BII progeny, fragments below 1.72 mm kept in the finest class (as the thesis).
# With fines removed from the DEM it took 22 min (7 cycles, 217 -> 2202 rocks); with their mass kept the
# charge grows larger and the demo takes longer.
# Re-running the same command resumes a killed grind from its last completed cycle.
#   usage: scripts/grind_demo.sh [GRIND_DIR]        (default runs/grind_demo)
# Results: GRIND_DIR/summary.json (first_order: S_grind vs S_basic), GRIND_DIR/figures/*.png
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-runs/grind_demo}"
exec .venv/bin/python -m pygrind.cli.grind grind scripts/grind_demo.toml --out "$OUT" \
    --until 0.1 --cycle-fraction 0.7 --x-min 1.72 --seed 1 \
    --xE0 2.0 --Eb 2.0 --no-weakening --no-progress --np 1
