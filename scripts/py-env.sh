#!/usr/bin/env bash
# Creates or updates plan8's Python environment (training, export, parity tests) OUTSIDE the
# clone: ${PLAN8_PY:-${PLAN8_CACHE:-$HOME/.cache/plan8}/py}. Idempotent: when the venv already
# holds exactly the pinned versions of onnx/python/pyproject.toml it returns in about a second.
# Prints the venv path on its last line (scripts use `VENV=$(scripts/py-env.sh | tail -1)`).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
CACHE=${PLAN8_CACHE:-$HOME/.cache/plan8}
VENV=${PLAN8_PY:-$CACHE/py}
PROJECT=$ROOT/onnx/python/pyproject.toml
CAMERA=$ROOT/onnx/python/camera/pyproject.toml
STAMP=$VENV/.plan8-stamp
say() { printf '==> py-env: %s\n' "$*" >&2; }

want=$(cat "$PROJECT" "$CAMERA" | sha256sum | cut -c1-16)
if [ -x "$VENV/bin/python" ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] \
   && "$VENV/bin/python" -c "import plan8_models, plan8_camera, torch, onnx, onnxruntime" 2>/dev/null; then
  say "up to date ($VENV)"
  echo "$VENV"
  exit 0
fi

PY=${PYTHON:-python3}
if ! "$PY" -c 'import venv, ensurepip' 2>/dev/null; then
  say "installing python3-venv"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends python3-venv python3-pip >/dev/null
fi
if [ ! -x "$VENV/bin/python" ]; then
  say "creating venv $VENV"
  mkdir -p "$(dirname "$VENV")"
  "$PY" -m venv "$VENV"
fi
say "installing pinned packages (torch with its CUDA wheels is ~5.5 GB the first time)"
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --progress-bar off -e "$ROOT/onnx/python" -e "$ROOT/onnx/python/camera" 2>&1 \
  | grep -E '^(Collecting|Successfully|ERROR)' >&2 || true
"$VENV/bin/python" -c "import plan8_models, plan8_camera, torch, onnx, onnxruntime; print('torch', torch.__version__, 'onnx', onnx.__version__, 'onnxruntime', onnxruntime.__version__)" >&2
echo "$want" > "$STAMP"
say "ready ($VENV)"
echo "$VENV"
