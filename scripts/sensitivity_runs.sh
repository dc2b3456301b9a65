#!/usr/bin/env bash
# DEM sensitivity of the headline S to the contact parameters the thesis leaves open (Table 3.2 gives
# restitution, friction, rolling friction, moduli, but not the tangential stiffness or damping): the base
# case as the main job runs it (2 s stabilisation, 2 s recorded, sampled every 10 steps), once per change.
# Compare with the 2 s windows of the long record: scripts/validate_rate.py runs/long-base --runs runs/sens-*
# About 6 min per run on 2 idle cores. Usage: scripts/sensitivity_runs.sh [NAME=SETTING ...]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
if [ $# -eq 0 ]; then set -- ct0=contact.ct_over_cn=0.0 kt1=contact.kt_over_kn=1.0; fi
for spec in "$@"; do
  name="${spec%%=*}"; setting="${spec#*=}"
  out="runs/sens-$name"
  [ -f "$out/energy.h5" ] && continue
  "$PY" -m pygrind run --out "$out" --no-progress --set "$setting" \
    --set sim.stabilization_time_s=2.0 --set sim.record_time_s=2.0 --set energy.samples_per_contact=3
done
