#!/usr/bin/env bash
# The main job: record MetaWorld expert demos, train DP3 with lerobot-train, evaluate with lerobot-eval.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
export HF_HUB_OFFLINE=1 MUJOCO_GL="${MUJOCO_GL:-egl}"
exec "$ROOT/.venv/bin/tamma-demo" --config "${DEMO_CONFIG:-$ROOT/configs/demo.yaml}" "$@"
