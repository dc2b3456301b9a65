#!/usr/bin/env bash
# Idempotent set-up shared by scripts/run_base_case.sh and scripts/test.sh:
#   1. Debian's LIGGGHTS (apt, without recommends: ParaView/Qt would come along otherwise)
#   2. a virtual environment .venv with pygrind and its Python dependencies
# Sourcing it leaves PY pointing at the venv's python.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SUDO=""
if [ "$(id -u)" != "0" ]; then SUDO="sudo"; fi

need_apt=()
command -v liggghts >/dev/null 2>&1 || need_apt+=(liggghts)
command -v mpirun >/dev/null 2>&1 || need_apt+=(openmpi-bin)
python3 -c "import venv, ensurepip" >/dev/null 2>&1 || need_apt+=(python3-venv)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "[bootstrap] installing ${need_apt[*]} with apt" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need_apt[@]}" >/dev/null
fi

if [ ! -x "$ROOT/.venv/bin/python" ]; then
  echo "[bootstrap] creating $ROOT/.venv" >&2
  python3 -m venv "$ROOT/.venv"
fi
PY="$ROOT/.venv/bin/python"
# reinstall only when pyproject.toml changed since the last install
STAMP="$ROOT/.venv/.pygrind-installed"
if [ ! -f "$STAMP" ] || [ "$ROOT/pyproject.toml" -nt "$STAMP" ] || ! "$PY" -c "import pygrind" >/dev/null 2>&1; then
  echo "[bootstrap] installing pygrind and its Python dependencies into .venv" >&2
  "$PY" -m pip install -q --upgrade pip >/dev/null
  "$PY" -m pip install -q -e "$ROOT[test]"
  touch "$STAMP"
fi
export PY ROOT
# mpirun as root (containers, CI) needs these
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
