#!/usr/bin/env bash
# In-DEM grinding on the thesis base condition (Tables 3.1-3.2, 6.675 mm feed, xE0 = 2 J mm/kg,
# E_b = 8.1 J/kg, no weakening): the ground truth the headline S is checked against
# (scripts/validate_rate.py --grind). Cycles end at 70 % of the cycle's starting top mass (§3.4.1), BII
# progeny, fines kept in the mill. A reduced design, to fit a few hours on 2 cores: the finest DEM class
# ends at 3.34 mm instead of 1.72 mm (progeny of 1.72-3.34 mm are lumped into the 3.34-4.72 mm class, so
# the mass and U stay the feed's), 2 s of stabilisation per segment instead of 5 s, and the grind stops at
# 34 % of the top mass (three cycles) instead of 10 %. Full 1.72 mm progeny make the second cycle's DEM
# ~12x as costly (4x the particles at 2.5x smaller time steps). Re-running resumes.
#   usage: scripts/grind_base_case.sh [GRIND_DIR] [extra grind options]   (default runs/grind-base)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
OUT="${1:-runs/grind-base}"
shift || true
exec "$PY" -m pygrind grind --out "$OUT" --until 0.34 --cycle-fraction 0.7 --x-min 3.34 --seed 1 \
    --xE0 2.0 --Eb 8.1 --no-weakening --no-progress \
    --set sim.stabilization_time_s=2.0 --set sim.record_time_s=2.5 --set energy.samples_per_contact=3 "$@"
