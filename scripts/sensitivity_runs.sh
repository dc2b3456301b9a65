#!/usr/bin/env bash
# The thesis-gap DEM experiments (docs/validation.md, "DEM experiments: one modelling choice changed at
# a time"): the base case once per modelling choice, 2 s of stabilisation and a 3 s record (sampled
# every 10 steps), LIGGGHTS on one rank with the extractor beside it; then the table side by side
# (scripts/gap_runs.py) and where the strongest wall and ball contacts of the base run sit
# (scripts/locate_contacts.py, 1 s continued from the base run's last state).
#
#   scripts/sensitivity_runs.sh                      # every variant of the table, into runs/gap/
#   scripts/sensitivity_runs.sh base ct0 roll0       # only these
#   GAP_DIR=/scratch/gap scripts/sensitivity_runs.sh # elsewhere
#
# A finished run (summary.json) is kept and not run again. Each run costs about 6-12 min of one core
# plus the extractor's on the other (the cost of a machine of this kind varies about 4x).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
GAP_DIR="${GAP_DIR:-runs/gap}"
mkdir -p "$GAP_DIR"

# name -> condition fields changed against the base case (space-separated SECTION.FIELD=VALUE)
declare -A VARIANTS=(
  [base]=""
  [facets4]="mill.shell_wall=facets mill.mesh_max_edge_mm=4"
  [facets8]="mill.shell_wall=facets"
  [facets16]="mill.shell_wall=facets mill.mesh_max_edge_mm=16"
  [ct0]="contact.ct_over_cn=0.0"
  [kt1]="contact.kt_over_kn=1.0"
  [roll0]="contact.rolling_friction=0.0"
  [dt50]="sim.dt_fraction=0.02"
  [L8-phi0.6]="mill.speed_fraction=0.6 mill.lifter_height_mm=8.0"
  [L8-phi0.7]="mill.lifter_height_mm=8.0"
  [L8-phi0.8]="mill.speed_fraction=0.8 mill.lifter_height_mm=8.0"
)
ORDER=(base facets4 facets8 facets16 ct0 kt1 roll0 dt50 L8-phi0.6 L8-phi0.7 L8-phi0.8)
[ $# -gt 0 ] && ORDER=("$@")

for name in "${ORDER[@]}"; do
  if [ -z "${VARIANTS[$name]+set}" ]; then
    echo "unknown variant '$name'; allowed: ${!VARIANTS[*]}" >&2; exit 2
  fi
  out="$GAP_DIR/$name"
  [ -f "$out/summary.json" ] && { echo "$name: done"; continue; }
  args=()
  for s in ${VARIANTS[$name]}; do args+=(--set "$s"); done
  echo "$name: pygrind run ${VARIANTS[$name]:-(base case)}"
  "$PY" -m pygrind run --out "$out" --no-progress --np 1 "${args[@]}" \
    --set sim.stabilization_time_s=2.0 --set sim.record_time_s=3.0 --set energy.samples_per_contact=3
done

runs=()
for name in "${ORDER[@]}"; do runs+=("$GAP_DIR/$name"); done
"$PY" scripts/gap_runs.py "${runs[@]}" --md --csv "$GAP_DIR/gap.csv" | tee "$GAP_DIR/gap.md"
if [ -f "$GAP_DIR/base/summary.json" ] && [ ! -f "$GAP_DIR/locate.txt" ]; then
  "$PY" scripts/locate_contacts.py "$GAP_DIR/base" --window-s 1.0 | tee "$GAP_DIR/locate.txt"
fi
