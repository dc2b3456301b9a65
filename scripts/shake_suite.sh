#!/usr/bin/env bash
# Shake the test suite for machine- and timing-dependent tests (docs/validation.md, "Portable test
# suite"). Each mode runs from this checkout with the README's test bootstrap:
#   avx2     the whole suite with numpy's AVX-512 kernels off and OpenBLAS on its Haswell (AVX2)
#            kernels, as on a CPU without AVX-512
#   onecore  the LIGGGHTS tests pinned to one core (taskset -c 0) beside a busy loop on that core
#   race     the dead-extractor test (both timings) N times in a row (default 20) beside a busy loop
# Usage: bash scripts/shake_suite.sh avx2|onecore|race [N]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
export PYGRIND_REQUIRE_LIGGGHTS=1
mode="${1:-}"
hog() { taskset -c 0 bash -c 'while :; do :; done' & HOG=$!; trap 'kill $HOG 2>/dev/null || true' EXIT; }
case "$mode" in
  avx2)
    NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR" OPENBLAS_CORETYPE=Haswell \
      "$PY" -c "import numpy; numpy.show_runtime()" | grep -A2 simd_extensions
    NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR" OPENBLAS_CORETYPE=Haswell \
      exec "$PY" -m pytest -q -p no:cacheprovider ;;
  onecore)
    hog
    taskset -c 0 "$PY" -m pytest -q -p no:cacheprovider -m liggghts ;;
  race)
    hog
    n="${2:-20}"
    for i in $(seq 1 "$n"); do
      taskset -c 0 "$PY" -m pytest -q -p no:cacheprovider "tests/test_run_liggghts.py::test_engine_stopped_when_extractor_dies" \
        | tail -1 | sed "s/^/round $i: /"
    done ;;
  *) echo "usage: bash scripts/shake_suite.sh avx2|onecore|race [N]" >&2; exit 2 ;;
esac
