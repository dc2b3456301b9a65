#!/usr/bin/env bash
# Run the whole test suite (unit + real-LIGGGHTS integration tests). Installs what it needs first.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
cd "$ROOT"
exec "$PY" -m pytest -q -p no:cacheprovider "$@"
