#!/usr/bin/env bash
# Run the whole test suite (unit + real-LIGGGHTS integration tests). Installs what it needs first.
# PYGRIND_REQUIRE_LIGGGHTS=1: a missing LIGGGHTS fails its tests instead of skipping them.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
export PYGRIND_REQUIRE_LIGGGHTS=1
exec "$PY" -m pytest -q -p no:cacheprovider "$@"
