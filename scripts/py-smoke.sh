#!/usr/bin/env bash
# plan8's Python smoke test: the whole model pipeline on tiny data in a few minutes, then the
# Python tests. Never touches onnx/models.
#   1. scripts/py-env.sh (the venv outside the clone)
#   2. the plan8-sim and plan8-planner binaries: $PLAN8_SIM and $PLAN8_PLANNER when both are
#      set (scripts/test.sh passes its host tests' debug builds), else built with cargo
#      (release, $PLAN8_CACHE/target-host, shared with scripts/demo.sh)
#   3. data -> MAE backbone -> tokenizer -> world model (factorized + tiny joint) -> ONNX ->
#      int8 -> parity -> cards/fixtures, into a temporary folder
#   4. pytest onnx/python/tests, then the camera client's tests (onnx/python/camera/tests:
#      the wire spec's vectors, and the client against the real plan8-planner over a pty)
set -euo pipefail
cd "$(dirname "$0")/.."
export PLAN8_CACHE=${PLAN8_CACHE:-$HOME/.cache/plan8}
step() { printf '\n==> %s\n' "$*"; }
t0=$(date +%s)
step "python environment"
VENV=$(scripts/py-env.sh | tail -1)
if [ -n "${PLAN8_SIM:-}" ] && [ -n "${PLAN8_PLANNER:-}" ]; then
  # scripts/test.sh passes the binaries its host tests built, so that a cold cache does not
  # also build the release profile (11 min on 2 cores) for the smoke run.
  step "plan8-sim and plan8-planner: $PLAN8_SIM, $PLAN8_PLANNER"
  for exe in "$PLAN8_SIM" "$PLAN8_PLANNER"; do
    [ -x "$exe" ] || { echo "py-smoke: $exe is not an executable" >&2; exit 1; }
  done
else
  step "plan8-sim and plan8-planner (release)"
  CARGO_TARGET_DIR="$PLAN8_CACHE/target-host" cargo build --release --locked -p plan8-sim-host
  CARGO_TARGET_DIR="$PLAN8_CACHE/target-host" cargo build --release --locked -p plan8-firmware-host --bin plan8-planner
  export PLAN8_SIM="$PLAN8_CACHE/target-host/release/plan8-sim"
  export PLAN8_PLANNER="$PLAN8_CACHE/target-host/release/plan8-planner"
fi
OUT=$(mktemp -d -t plan8-smoke.XXXXXX)
trap 'rm -rf "$OUT"' EXIT
step "smoke pipeline -> $OUT"
(cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.pipeline --smoke --out "$OUT")
step "smoke: a resampler with the ranking, spread and dynamics terms on the smoke backbone, then the pipeline from it"
(cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.train_tokenizer --preset smoke \
   --backbone-from "$OUT/encoder_8tok.onnx" --steps 10 --rank-weight 1 --spread-weight 1 --dynamics-weight 1 \
   --out "$OUT/tokenizer_8tok.pt" \
 && "$VENV/bin/python" -W ignore -m plan8_models.pipeline --smoke --out "$OUT/from-checkpoint" \
   --tokenizer 8="$OUT/tokenizer_8tok.pt" \
 && grep -q "planning-cost ranking loss" "$OUT/from-checkpoint/encoder_8tok.md" \
 && grep -q "spread term" "$OUT/from-checkpoint/encoder_8tok.md" \
 && grep -q "forward-dynamics term" "$OUT/from-checkpoint/encoder_8tok.md")
step "smoke: a world model alone on the smoke encoder's tokens"
(cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.train_world_model --preset smoke \
   --encoder "$OUT/encoder_8tok.onnx" --steps 10 --train-worlds 0-3 --out "$OUT/world-model-only" \
 && grep -q '"seed_end": 4' "$OUT/world-model-only/world_model_8tok_train.json" \
 && test -s "$OUT/world-model-only/world_model_8tok.onnx" \
 && test -s "$OUT/world-model-only/encoder_8tok.onnx")
step "smoke: a change-weighted world model on the ranking-loss checkpoint's tokens"
(cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.train_world_model --preset smoke \
   --tokenizer "$OUT/tokenizer_8tok.pt" --change-weight 4 --steps 10 --out "$OUT/change-weighted" \
 && grep -q '"change_weight": 4.0' "$OUT/change-weighted/world_model_8tok_train.json" \
 && test -s "$OUT/change-weighted/encoder_8tok.onnx")
step "smoke: a goal-conditioned world model (goal views in the oldest history slot)"
(cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.train_world_model --preset smoke \
   --encoder "$OUT/encoder_8tok.onnx" --goal-view 6 --steps 10 --out "$OUT/goal-view" \
 && grep -q '"goal_in_history": true' "$OUT/goal-view/world_model_8tok_train.json" \
 && grep -q '"goal_view_steps": 6' "$OUT/goal-view/world_model_8tok_train.json" \
 && "$VENV/bin/python" -c 'import sys, onnx; from plan8_models import export
sys.exit(export.metadata(onnx.load(sys.argv[1])).get("plan8.goal_in_history") != "1")' "$OUT/goal-view/world_model_8tok.onnx")
step "pytest"
(cd onnx/python && "$VENV/bin/python" -m pytest -q -p no:warnings)
step "pytest: the camera client (plan8_camera)"
(cd onnx/python/camera && "$VENV/bin/python" -m pytest -q -p no:warnings)
echo "py-smoke: ok in $(( $(date +%s) - t0 )) s"
