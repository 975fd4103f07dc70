#!/usr/bin/env bash
# Set up .venv and run the default (non-slow) test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
export HF_HUB_OFFLINE=1 MUJOCO_GL="${MUJOCO_GL:-egl}"
cd "$ROOT"
exec "$ROOT/.venv/bin/python" -m pytest -q "$@"
