#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite: lint, then pytest. Extra arguments go to pytest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
VENV="${LCT_FF_VENV:-$ROOT/.venv}"
cd "$ROOT"
echo "[test] ruff check"
"$VENV/bin/ruff" check .
echo "[test] pytest"
"$VENV/bin/python" -m pytest "$@"
