#!/usr/bin/env bash
# The main job: the thesis base case (Tables 3.1-3.2, 6.675 mm feed) through the whole pipeline:
#   LIGGGHTS DEM with balls and rocks -> collision energies (energy.h5) -> specific rate of breakage S
# for the thesis material (xE0 = 2 J mm/kg, E_b = 8.1 J/kg), with and without weakening: the headline S
# (the DEM's own breakage on the recorded window) with its 95 % interval and convergence flag, beside the
# thesis's values, then the thesis's estimators. Installs what it needs first. Stage durations are
# shortened so the job fits in ~10 min on 2 cores (the thesis used 5 s of stabilization; the headline
# from 2 s windows is within 2 % of the 12 s record's, docs/validation.md); they are stated in the
# run's summary.json. scripts/long_base_case.sh runs the thesis's 5 s and a 12 s record (~1 h).
# Usage: scripts/run_base_case.sh [OUT_DIR] [--set section.key=value ...]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
OUT="${1:-runs/base-case}"
shift || true
# energy.samples_per_contact=3 dumps contacts every 10 steps instead of 5: about 2x instead of 2.9x
# the plain run time (scripts/bench_energy.py), normal damping work unchanged, sliding friction coarser.
# a finished run in OUT is kept (the analysis below is redone); anything else there is refused by
# `pygrind run` (use another OUT_DIR, or add --overwrite)
if [ "$("$PY" -c 'import sys; from pygrind.runfolder import run_status; print(run_status(sys.argv[1]))' "$OUT")" = "complete" ]; then
  echo "[run_base_case] $OUT holds a finished run: keeping it, redoing the analysis" >&2
else
  "$PY" -m pygrind run --out "$OUT" \
    --set sim.stabilization_time_s=2.0 --set sim.record_time_s=2.0 --set energy.samples_per_contact=3 "$@"
fi
"$PY" -m pygrind energy "$OUT"
"$PY" -m pygrind rate "$OUT" --xE0 2 --Eb 8.1
echo "results: $OUT (summary.json, energy.h5, figures/, analysis/)"
