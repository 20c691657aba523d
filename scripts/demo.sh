#!/usr/bin/env bash
# plan8's main job (the README's first command): the simulated demo with the shipped models.
#
# Builds plan8-sim and plan8-planner (release), then runs `plan8-sim demo`: the camera process
# (this one) and the planner process joined by a pty pair at 115200 baud, closed-loop episodes
# in a default world with progress per step, a summary, and plan8-demo.png (or --out).
# Arguments are passed on to `plan8-sim demo` (see `--help`).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${PLAN8_CACHE:-$HOME/.cache/plan8}/target-host"
case "${1:-}" in
  -h|--help) sed -n '2,7p' "$0" | sed 's/^# \{0,1\}//'; echo ;;
esac
echo "==> building plan8-sim and plan8-planner (release; the first build takes ~15 minutes)"
cargo build --release --locked -q -p plan8-sim-host --bin plan8-sim
cargo build --release --locked -q -p plan8-firmware-host --bin plan8-planner
exec "$CARGO_TARGET_DIR/release/plan8-sim" demo "$@"
