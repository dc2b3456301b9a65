#!/usr/bin/env bash
# In-DEM grinding with the thesis's breakage parameters of §3.4.1 (xE0 = 2 J mm/kg,
# E_b = 8.1 J/kg, no weakening) on the condition of scripts/grind_demo.toml, cycles at 70 % of the cycle's
# starting top mass until 10 % of the initial top mass is left, BII progeny, fragments below 1.72 mm kept in
# the finest class (mass and U stay the feed's).
# A cycle records ~1-1.5 s (vs ~0.6 s in the accelerated demo, scripts/grind_demo.sh), long enough for the
# collision energies of one cycle to represent the mill: the first-order plot is straight within the
# scatter of its ~200 top-size particles and its slope agrees with S from cycle 1's basic energy data.
# With fines removed (the former default) it took 45 min (7 cycles, 217 -> ~2100 rocks); with the mass kept
# the charge grows to several thousand rocks down to 2 mm and the grind takes hours. Re-running resumes.
#   usage: scripts/grind_first_order.sh [GRIND_DIR]        (default runs/grind_first_order)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-runs/grind_first_order}"
exec .venv/bin/python -m pygrind.cli.grind grind scripts/grind_demo.toml --set sim.record_time_s=2.5 \
    --out "$OUT" --until 0.1 --cycle-fraction 0.7 --x-min 1.72 --seed 1 \
    --xE0 2.0 --Eb 8.1 --no-weakening --no-progress --np 1
