#!/usr/bin/env bash
# Trains plan8's shipped models reproducibly from simulator world seeds and writes them, with
# their model cards, reconstruction PNGs and metrics, into onnx/models/, and the Rust parity
# fixtures into onnx/tests/fixtures/.
#
#   scripts/train-models.sh            # preset "full": 8- and 16-token models (the shipped ones);
#                                      # 45 min on the 2-core machine, budget ~2 h on a busy one
#   scripts/train-models.sh first-cut  # the reduced budget of the first shipped models
#   scripts/train-models.sh rank8      # an experiment, NOT installed: a resampler trained with
#                                      # the planning-cost ranking loss on the frozen backbone of
#                                      # the shipped 8-token encoder, then its world model, in
#                                      # $PLAN8_CACHE/runs/rank8 (docs/models.md has its results;
#                                      # evaluate it with plan8-sim eval --models THAT_FOLDER)
#
# Everything trains into a staging folder under $PLAN8_CACHE first; onnx/models/ is replaced
# only when the whole run succeeded, so it never holds a half-written model set.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PRESET=${1:-full}
export PLAN8_CACHE=${PLAN8_CACHE:-$HOME/.cache/plan8}
step() { printf '\n==> %s\n' "$*"; }
t0=$(date +%s)
step "python environment"
VENV=$(scripts/py-env.sh | tail -1)
step "plan8-sim (release)"
CARGO_TARGET_DIR="$PLAN8_CACHE/target-host" cargo build --release --locked -p plan8-sim-host
export PLAN8_SIM="$PLAN8_CACHE/target-host/release/plan8-sim"
STAGE="$PLAN8_CACHE/runs/$PRESET"
rm -rf "$STAGE"
mkdir -p "$STAGE"
if [ "$PRESET" = rank8 ]; then
  # The backbone is frozen: the committed 8-token encoder carries the "full" preset's MAE
  # backbone (run of 2026-12-14, tokenizer id cfcdf641f6d12509).
  BACKBONE="$STAGE/backbone_encoder_8tok.onnx"
  cp onnx/models/encoder_8tok.onnx "$BACKBONE"
  step "resampler with the ranking loss on the backbone of $(basename "$BACKBONE") into $STAGE"
  (cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.train_tokenizer --preset full \
     --backbone-from "$BACKBONE" --tokens 8 --rank-weight 1 --out "$STAGE/tokenizer_8tok.pt")
  step "pipeline (preset full, 8 tokens) from that tokenizer into $STAGE"
  (cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.pipeline --preset full --variants 8 \
     --tokenizer 8="$STAGE/tokenizer_8tok.pt" --out "$STAGE" --fixtures "$STAGE/fixtures")
  echo "train-models (rank8): done in $(( $(date +%s) - t0 )) s; staged in $STAGE, not installed:"
  echo "  plan8-sim eval --models $STAGE --world-seeds 900000-900009 --decompose --json"
  exit 0
else
  step "training preset $PRESET into $STAGE"
  (cd onnx/python && "$VENV/bin/python" -W ignore -m plan8_models.pipeline --preset "$PRESET" \
     --out "$STAGE" --fixtures "$STAGE/fixtures")
fi
step "installing into onnx/models and onnx/tests/fixtures"
find onnx/models -maxdepth 1 -type f \( -name '*.onnx' -o -name '*.pt' -o -name '*.md' -o -name '*.png' -o -name 'metrics_*.json' \) -delete
for f in "$STAGE"/encoder_* "$STAGE"/world_model_* "$STAGE"/metrics_*.json; do
  case "$f" in *joint_tiny*) continue ;; esac
  cp "$f" onnx/models/
done
find onnx/tests/fixtures -maxdepth 1 -type f \( -name '*.npy' -o -name '*.onnx' \) -delete
cp "$STAGE"/fixtures/*.npy "$STAGE"/fixtures/*.onnx onnx/tests/fixtures/
du -sh onnx/models onnx/tests/fixtures
step "pytest"
(cd onnx/python && "$VENV/bin/python" -m pytest -q -p no:warnings)
echo "train-models ($PRESET): done in $(( $(date +%s) - t0 )) s"
