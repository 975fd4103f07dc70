#!/usr/bin/env bash
# Set up .venv and run the default (non-slow) test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
export HF_HUB_OFFLINE=1 MUJOCO_GL="${MUJOCO_GL:-egl}"
cd "$ROOT"
# one pytest-xdist worker per core, at most 4 (the tests are single-threaded simulators, CLIs in
# subprocesses and small torch models: 2 workers halve CI's 2-core run); TAMMA_TEST_WORKERS=0 runs
# them in this process
WORKERS="${TAMMA_TEST_WORKERS:-$(n=$(nproc 2>/dev/null || echo 1); echo $(( n < 4 ? n : 4 )))}"
if [ "$WORKERS" -gt 1 ]; then set -- -n "$WORKERS" "$@"; fi
exec "$ROOT/.venv/bin/python" -m pytest -q "$@"
