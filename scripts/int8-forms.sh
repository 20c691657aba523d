#!/usr/bin/env bash
# int8 forms of the world model against f32 in tract (issue 17, point 3): writes the
# QOperator (shipped), QDQ, QDQ per-channel and weights-only (dynamic) forms of the shipped
# 8-token world model with their greedy-token agreement with f32 (onnxruntime, held-out
# windows), then times one 240-row call of each in tract (profile_ops, the graph as the
# runtime loads it) in alternating rounds and prints the medians and the ratio to f32. Not part of the test command.
# Usage: scripts/int8-forms.sh [OUT_DIR] [ROUNDS]   (default $PLAN8_CACHE/int8-forms, 3 rounds)
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  -h|--help) sed -n '2,7p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
export PLAN8_CACHE=${PLAN8_CACHE:-$HOME/.cache/plan8}
OUT=${1:-$PLAN8_CACHE/int8-forms}
ROUNDS=${2:-3}
export CARGO_TARGET_DIR="$PLAN8_CACHE/target-host"
echo "==> building plan8-sim and the profile_ops example (release)" >&2
cargo build --release --locked -q -p plan8-sim-host --bin plan8-sim
cargo build --release --locked -q -p plan8-onnx --example profile_ops
export PLAN8_SIM="$CARGO_TARGET_DIR/release/plan8-sim"
VENV=$(scripts/py-env.sh | tail -1)
(cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.int8_forms --out "$OUT" 2>&1 | grep -v '^WARNING:root')
FORMS=(f32 qoperator qdq qdq_per_channel weights_only)
model() { if [ "$1" = f32 ]; then echo onnx/models/world_model_8tok.onnx; else echo "$OUT/$1/world_model_8tok_int8.onnx"; fi; }
declare -A MS
for r in $(seq 1 "$ROUNDS"); do
  for f in "${FORMS[@]}"; do
    out=$(SYMBOLIC=1 "$CARGO_TARGET_DIR/release/examples/profile_ops" "$(model "$f")" 240 5)
    ms=$(echo "$out" | head -1 | sed -E 's/.* ([0-9.]+) ms per call.*/\1/')
    MS[$f]="${MS[$f]:-} $ms"
    echo "  round $r: $f $ms ms per 240-row call" >&2
  done
done
median() { tr ' ' '\n' | grep . | sort -g | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
f32=$(echo "${MS[f32]}" | median)
echo "machine: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) logical cores"
printf '%-16s %12s %10s\n' form "ms per call" "vs f32"
for f in "${FORMS[@]}"; do
  m=$(echo "${MS[$f]}" | median)
  awk -v f="$f" -v m="$m" -v b="$f32" 'BEGIN { printf "%-16s %12.2f %9.2fx\n", f, m, m / b }'
done
