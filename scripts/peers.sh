#!/usr/bin/env bash
# Peers, side by side: plan8's Rust planner (native world-model runtime, and tract) against the
# Python reference planner with onnxruntime (threads spinning and not) and with PyTorch eager,
# same models, same NWM configuration, same history and goal tokens, same world-model calls;
# each peer its own process, run in turn round after round. Prints plan latency (median, p95),
# peak RSS and the ratios to the Rust planner's default (native).
# Arguments go to `python -m plan8_models.peers` (--rounds, --plans, --tokens, --json, ...).
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  -h|--help) sed -n '2,6p' "$0" | sed 's/^# \{0,1\}//'; echo ;;
esac
export CARGO_TARGET_DIR="${PLAN8_CACHE:-$HOME/.cache/plan8}/target-host"
echo "==> building plan8-sim (release)" >&2
cargo build --release --locked -q -p plan8-sim-host --bin plan8-sim
VENV=$(scripts/py-env.sh | tail -1)
exec "$VENV/bin/python" -m plan8_models.peers --sim "$CARGO_TARGET_DIR/release/plan8-sim" \
  --models onnx/models "$@"
