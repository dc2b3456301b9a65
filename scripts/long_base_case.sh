#!/usr/bin/env bash
# The long base-case record behind the headline S's validation: the thesis base case (Tables 3.1-3.2,
# 6.675 mm feed) with the thesis's 5 s of stabilisation and 12 s recorded (the time for the top size to
# fall to ~10 % at S ~ 11 /min), sampled as the main job samples, then the validation tables and figures
# (scripts/validate_rate.py: every estimator against window length, energy bases, sensitivities).
# About 45 min on 2 idle cores. Installs what it needs first.
# Usage: scripts/long_base_case.sh [OUT_DIR] [GRIND_DIR ...]   (default runs/long-base)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
OUT="${1:-runs/long-base}"
shift || true
if [ ! -f "$OUT/energy.h5" ]; then
  "$PY" -m pygrind run --out "$OUT" --no-progress \
    --set sim.stabilization_time_s=5.0 --set sim.record_time_s=12.0 --set energy.samples_per_contact=3
fi
"$PY" -m pygrind rate "$OUT" --xE0 2 --Eb 8.1
"$PY" scripts/validate_rate.py "$OUT" ${1:+--grind "$@"}
