#!/usr/bin/env bash
# The results of docs/results.md and docs/performance.md (issue #6), from the shipped models, on worlds never used in training:
#   - closed loop (`plan8-sim eval`) for goals 8, 16 and 32 steps away, clean and with
#     `drop=0.01,flip=0.001` link faults;
#   - plan latency (`plan8-sim bench-plan`) for 8 and 16 tokens, f32 and int8;
#   - the open-loop NWM table (`plan8-sim nwm-eval`);
# each command's JSON line into $PLAN8_CACHE/results/, then the two plots into docs/
# (plan8_models.plots, matplotlib installed into the Python environment on first use).
#
#   scripts/results.sh [STAGE ...]    stages: eval bench nwm plots (default: all four)
#
# Environment: RESULT_SEEDS (900000-900009), RESULT_EPISODES (3 per world), RESULT_GOALS
# ("8 16 32"), RESULT_FAULTS ("none drop=0.01,flip=0.001"), RESULT_NWM_SEEDS (900100-900119),
# RESULT_OUT (the folder). About 2 h on 2 cores with the defaults (the README's runs used
# RESULT_EPISODES=1 for goals 16 and 32 and RESULT_NWM_SEEDS=900100-900109: about 1 h).
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  -h|--help) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
CACHE=${PLAN8_CACHE:-$HOME/.cache/plan8}
export CARGO_TARGET_DIR="$CACHE/target-host"
OUT=${RESULT_OUT:-$CACHE/results}
mkdir -p "$OUT"
STAGES=${*:-eval bench nwm plots}
SEEDS=${RESULT_SEEDS:-900000-900009}
EPISODES=${RESULT_EPISODES:-3}
GOALS=${RESULT_GOALS:-8 16 32}
FAULTS=${RESULT_FAULTS:-none drop=0.01,flip=0.001}
echo "==> building plan8-sim (release)" >&2
cargo build --release --locked -q -p plan8-sim-host -p plan8-firmware-host
SIM="$CARGO_TARGET_DIR/release/plan8-sim"
# Runs a plan8-sim command, keeps its log and its last stdout line (the JSON) as $1.json.
keep() {
  local name=$1; shift
  echo "==> $name: plan8-sim $*" >&2
  "$SIM" "$@" --json > "$OUT/$name.log"
  tail -1 "$OUT/$name.log" > "$OUT/$name.json"
}
for stage in $STAGES; do
  case $stage in
    eval)
      for k in $GOALS; do
        for f in $FAULTS; do
          tag=clean; [ "$f" = none ] || tag=faulty
          keep "eval-k$k-$tag" eval --world-seeds "$SEEDS" --episodes-per-world "$EPISODES" \
            --goal-steps "$k" --link-faults "$f"
        done
      done ;;
    bench)
      for n in 8 16; do
        for p in f32 int8; do
          keep "bench-${n}tok-$p" bench-plan --tokens "$n" --precision "$p" --plans 20
        done
      done ;;
    nwm) keep nwm-eval nwm-eval --world-seeds "${RESULT_NWM_SEEDS:-900100-900119}" ;;
    plots)
      VENV=$(scripts/py-env.sh | tail -1)
      "$VENV/bin/python" -c "import matplotlib" 2>/dev/null \
        || "$VENV/bin/python" -m pip install --quiet -e "$PWD/onnx/python[plots]"
      (cd onnx/python && "$VENV/bin/python" -m plan8_models.plots "$OUT" "$OLDPWD/docs") ;;
    *) echo "unknown stage $stage (eval bench nwm plots)" >&2; exit 2 ;;
  esac
done
echo "results in $OUT" >&2
