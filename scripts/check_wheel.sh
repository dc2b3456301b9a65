#!/usr/bin/env bash
# A wheel install must run: build the wheel, install it into a fresh virtual environment outside the
# checkout (dependencies from PyPI or pip's cache), and from a folder outside the checkout run a tiny
# real LIGGGHTS run (coarse feed, 0.1 s settling, 0.1 s recorded, 1 rank, energy extraction on); check that
# summary.json says complete and energy.h5 exists. Nothing of the checkout is on the path of that run.
#   usage: scripts/check_wheel.sh        (called by .ci/run after the test suite)
# PY=python (with pip >= 22.3) skips the set-up and builds with that interpreter.
set -euo pipefail
if [ -z "${PY:-}" ]; then
  source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
else
  ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
  export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
fi
unset PYTHONPATH
t0=$SECONDS
WORK="$(mktemp -d "${TMPDIR:-/tmp}/pygrind-wheel.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT

quiet() {   # run "$@" with its output in a log, shown only if it fails
  if ! "$@" >"$WORK/step.log" 2>&1; then cat "$WORK/step.log" >&2; echo "check_wheel: failed: $*" >&2; exit 1; fi
}
# build from a copy of what the package is made of, so no build/ folder is left in (or reused from) the checkout
mkdir "$WORK/src"
tar -C "$ROOT" --exclude=__pycache__ -cf - pyproject.toml README.md pygrind | tar -C "$WORK/src" -xf -
quiet "$PY" -m pip wheel --no-deps -w "$WORK/dist" "$WORK/src"
WHEEL="$(ls "$WORK"/dist/pygrind-*.whl)"
# the package data must be real files inside the wheel (the repository's liggghts_inputs/ and meshes/
# are links into pygrind/data)
"$PY" - "$WHEEL" <<'EOF'
import sys, zipfile
names = set(zipfile.ZipFile(sys.argv[1]).namelist())
need = {"pygrind/data/liggghts_inputs/settle.in.template", "pygrind/data/liggghts_inputs/rotate.in.template",
        "pygrind/data/meshes/drum.stl", "pygrind/data/meshes/shell.stl", "pygrind/data/meshes/lifters.stl"}
missing = sorted(need - names)
if missing:
    sys.exit(f"check_wheel: {sys.argv[1]} lacks {', '.join(missing)}")
EOF

python3 -m venv --without-pip "$WORK/venv"
VPY="$WORK/venv/bin/python"
# this pip installs into the new environment (--python): the wheel and its dependencies
quiet "$PY" -m pip --python "$VPY" install --no-compile --disable-pip-version-check "$WHEEL"
t_install=$((SECONDS - t0))

mkdir "$WORK/run" && cd "$WORK/run"
"$VPY" -c 'import pathlib, sys, pygrind; p = pathlib.Path(pygrind.__file__).resolve(); \
sys.exit(0 if str(p).startswith(sys.argv[1]) else f"check_wheel: pygrind imported from {p}, not the wheel")' \
  "$(cd "$WORK/venv" && pwd -P)"
"$WORK/venv/bin/pygrind" run --np 1 --no-progress --out tiny \
  --set name=wheel-check --set rock.top_size_mm=9.44 --set sim.settle_time_s=0.1 \
  --set sim.stabilization_time_s=0.0 --set sim.record_time_s=0.1 --set sim.snapshot_interval_s=0.05 \
  --set sim.thermo_interval_s=0.01 --set energy.samples_per_contact=3 >"$WORK/run.log" 2>&1 || { cat "$WORK/run.log" >&2; exit 1; }
"$VPY" - <<'EOF'
import json, pathlib, sys
s = json.loads(pathlib.Path("tiny/summary.json").read_text())
if s["status"] != "complete" or not pathlib.Path("tiny/energy.h5").is_file() or not s["energy"]["complete"]:
    sys.exit(f"check_wheel: the run from the wheel did not complete: status {s['status']}, energy {s.get('energy')}")
EOF
echo "check_wheel: $(basename "$WHEEL") builds and installs in a fresh venv (${t_install} s) and runs" \
     "(tiny run complete, energy.h5 written); $((SECONDS - t0)) s in all"
