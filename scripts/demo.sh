#!/usr/bin/env bash
# plan8's main job (the README's first command).
#
# Today it runs what is built: the core planner's self-test plan (the NWM CEM configuration
# with the analytic world model — not a trained network) and a picture of a simulated world
# with an exploration trajectory and camera frames (plan8-demo.png, or the path in --out).
# The camera ⇄ planner demo over a serial link with the shipped models replaces it once the
# tokenizer, world model and runtime land (see the README's status).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=plan8-demo.png
WORLD=42
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT=$2; shift 2 ;;
    --world-seed) WORLD=$2; shift 2 ;;
    -h|--help)
      sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'
      echo; echo "usage: scripts/demo.sh [--out FILE.png] [--world-seed N (below 1000000)]"; exit 0 ;;
    *) echo "unknown argument $1 (try --help)" >&2; exit 2 ;;
  esac
done
case "$WORLD" in ''|*[!0-9]*) echo "--world-seed takes a number, got '$WORLD'" >&2; exit 2 ;; esac
if [ "$WORLD" -ge 1000000 ]; then
  echo "world seeds from 1000000 up are reserved for the final held-out evaluation" >&2; exit 2
fi
export CARGO_TARGET_DIR="${PLAN8_CACHE:-$HOME/.cache/plan8}/target-host"
echo "==> building (release)"
cargo build --release --locked -q -p plan8-sim-host --bin plan8-sim
cargo build --release --locked -q -p plan8-core --example selftest
echo "==> core planner self-test (analytic world model)"
"$CARGO_TARGET_DIR/release/examples/selftest"
echo "==> simulated world $WORLD"
"$CARGO_TARGET_DIR/release/plan8-sim" world --seed "$WORLD" | head -n 5
"$CARGO_TARGET_DIR/release/plan8-sim" view --seed "$WORLD" --steps 400 --out "$OUT"
echo "wrote $OUT"
