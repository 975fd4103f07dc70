#!/usr/bin/env bash
# Create or reuse .venv (Python 3.12) with tamma-lerobot installed; install missing system
# libraries when running as root. Safe to run again: a second run only checks and returns.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.tamma-installed"

say() { echo "[setup] $*" >&2; }

find_python312() {
  if command -v python3.12 >/dev/null 2>&1 && python3.12 -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then
    command -v python3.12; return 0
  fi
  if command -v pyenv >/dev/null 2>&1; then
    local v
    v=$(pyenv versions --bare 2>/dev/null | grep -E '^3\.12(\.[0-9]+)?$' | sort -V | tail -n1 || true)
    if [ -n "$v" ]; then echo "$(pyenv root)/versions/$v/bin/python3.12"; return 0; fi
  fi
  for p in /usr/bin/python3.12 /usr/local/bin/python3.12 "$HOME"/.pyenv/versions/3.12*/bin/python3.12; do
    [ -x "$p" ] && { echo "$p"; return 0; }
  done
  return 1
}

install_system_libs() {
  # open3d needs libusb-1.0; MuJoCo offscreen rendering needs EGL+GL (Mesa) or OSMesa.
  local missing=()
  ldconfig -p | grep -q 'libusb-1.0.so.0' || missing+=(libusb-1.0-0)
  ldconfig -p | grep -q 'libEGL.so.1' || missing+=(libegl1)
  ldconfig -p | grep -q 'libGL.so.1' || missing+=(libgl1)
  ldconfig -p | grep -q 'libOSMesa.so' || missing+=(libosmesa6)
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    say "installing system libraries: ${missing[*]}"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    say "WARNING: missing system libraries ${missing[*]}; install them (e.g. sudo apt-get install ${missing[*]}) or open3d/MuJoCo rendering will fail"
  fi
}

install_system_libs

if [ ! -x "$VENV/bin/python" ]; then
  PY=$(find_python312) || {
    say "ERROR: Python 3.12 not found (LeRobot 0.6.1 needs it). Install it, e.g. 'pyenv install 3.12' or 'apt-get install python3.12 python3.12-venv', then rerun."
    exit 1
  }
  say "creating .venv with $PY"
  "$PY" -m venv "$VENV"
fi

HASH=$(cat "$ROOT/pyproject.toml" | sha256sum | cut -d' ' -f1)
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$HASH" ]; then
  say "installing tamma-lerobot and its dependencies into .venv (first time: a few minutes, several GB for torch)"
  "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
  "$VENV/bin/python" -m pip install -q -e "$ROOT[test]" 2>&1 | grep -v -E "^WARNING: Location|is ignored" || true
  "$VENV/bin/python" -c "import tamma_lerobot, lerobot" || { say "ERROR: install failed; see pip output above"; exit 1; }
  echo "$HASH" > "$STAMP"
fi
