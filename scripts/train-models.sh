#!/usr/bin/env bash
# Trains plan8's shipped models reproducibly from simulator world seeds and writes them, with
# their model cards, reconstruction PNGs and metrics, into onnx/models/, and the Rust parity
# fixtures into onnx/tests/fixtures/.
#
#   scripts/train-models.sh            # preset "full", the shipped models, in two stages:
#                                      #  1. the pipeline's preset full: the MAE backbone, 8- and
#                                      #     16-token tokenizers (reconstruction + IDM) and their
#                                      #     world models (the 16-token ones are shipped from here);
#                                      #  2. "pixrank8" on stage 1's 8-token encoder (below),
#                                      #     with the goal locator on its tokens.
#                                      # ~80 min on the 2-core machine (estimated from the stages'
#                                      # times; not run end to end), budget ~2 h on a busy one
#   scripts/train-models.sh pixrank8 [CHECKPOINT]
#                                      # stage 2 alone, on the frozen backbone of the committed
#                                      # 8-token encoder: the 8-token resampler retrained with the
#                                      # pixel-ranking loss and spread term, then its world model,
#                                      # goal locator, int8, fixtures and cards; replaces only the
#                                      # 8-token files and the fixtures (~35 min). CHECKPOINT: a tokenizer
#                                      # checkpoint of that same train_tokenizer command, to skip
#                                      # its ~26 min (its recorded command is checked)
#   scripts/train-models.sh first-cut  # the reduced budget of the first shipped models
#   scripts/train-models.sh rank8      # an experiment, NOT installed: the resampler trained with
#                                      # the POSE-ranking loss on the committed 8-token encoder's
#                                      # backbone, then its world model, in $PLAN8_CACHE/runs/rank8
#                                      # (docs/models.md has its results; evaluate it with
#                                      # plan8-sim eval --models THAT_FOLDER)
#   scripts/train-models.sh pose8      # an experiment, NOT installed: pixrank8's resampler with
#                                      # the relative-pose term (--pose-weight 1), its world
#                                      # model and goal locator, in $PLAN8_CACHE/runs/pose8
#                                      # (~28 min; docs/results.md, "Session 30", has its results)
#
# Everything trains into a staging folder under $PLAN8_CACHE first; onnx/models/ is replaced
# only when the whole run succeeded, so it never holds a half-written model set.
set -euo pipefail
cd "$(dirname "$0")/.."
PRESET=${1:-full}
CKPT=${2:-}
case "$PRESET" in
  full | first-cut | rank8 | pixrank8 | pose8) ;;
  *) echo "train-models: unknown preset '$PRESET' (expected full, pixrank8, first-cut, rank8 or pose8)" >&2; exit 2 ;;
esac
if [ -n "$CKPT" ] && { [ "$PRESET" != pixrank8 ] || [ ! -f "$CKPT" ]; }; then
  echo "train-models: a CHECKPOINT is taken by the pixrank8 preset only, and must be a file: '$CKPT'" >&2
  exit 2
fi
[ -z "$CKPT" ] || CKPT=$(cd "$(dirname "$CKPT")" && pwd)/$(basename "$CKPT")
export PLAN8_CACHE=${PLAN8_CACHE:-$HOME/.cache/plan8}
step() { printf '\n==> %s\n' "$*"; }
t0=$(date +%s)
step "python environment"
VENV=$(scripts/py-env.sh | tail -1)
PY() { (cd onnx/python && "$VENV/bin/python" -W ignore "$@"); }
step "plan8-sim (release)"
CARGO_TARGET_DIR="$PLAN8_CACHE/target-host" cargo build --release --locked -p plan8-sim-host
export PLAN8_SIM="$PLAN8_CACHE/target-host/release/plan8-sim"
STAGE="$PLAN8_CACHE/runs/$PRESET"
rm -rf "$STAGE"
mkdir -p "$STAGE"

# The flags of the shipped 8-token resampler (stage 2): the ranking loss orders a trajectory's
# frames by their pixel distance to the anchor frame, the image cost that plans best on oracle
# dynamics (docs/models.md, "Ranked as pixels do").
PIXRANK_FLAGS=(--tokens 8 --rank-weight 1 --spread-weight 1 --rank-target pixels)

# resampler_on BACKBONE_ENCODER OUT_DIR FLAGS...: a resampler trained by train_tokenizer on the
# frozen backbone of BACKBONE_ENCODER, then the pipeline's 8-token stages from it into OUT_DIR.
resampler_on() {
  local backbone=$1 out=$2; shift 2
  mkdir -p "$out"
  cp "$backbone" "$out/backbone_encoder_8tok.onnx"
  if [ -n "$CKPT" ]; then
    step "resampler: taken from $CKPT (checking its recorded command)"
    PY -c 'import sys, torch
want = sys.argv[2:]
prov = torch.load(sys.argv[1], map_location="cpu", weights_only=False).get("provenance", {})
cmd = prov.get("command", "").split()
got = cmd[cmd.index("--tokens"):cmd.index("--out")] if "--tokens" in cmd and "--out" in cmd else cmd
if got != want:
    sys.exit("train-models: %s was trained by %r, not with %s" % (sys.argv[1], prov.get("command"), " ".join(want)))' "$CKPT" "$@"
    cp "$CKPT" "$out/tokenizer_8tok.pt"
  else
    step "resampler ($*) on the backbone of $(basename "$backbone") into $out"
    PY -m plan8_models.train_tokenizer --preset full --backbone-from "$out/backbone_encoder_8tok.onnx" "$@" \
      --out "$out/tokenizer_8tok.pt"
  fi
  step "pipeline (preset full, 8 tokens) from that tokenizer into $out"
  PY -m plan8_models.pipeline --preset full --variants 8 --tokenizer 8="$out/tokenizer_8tok.pt" \
    --out "$out" --fixtures "$out/fixtures"
  locator_on "$out"
}

# locator_on DIR: the goal locator on the tokens of DIR's 8-token encoder, into DIR. A locator
# runs only beside the encoder whose tokenizer id it records, so every preset that makes a new
# 8-token encoder makes its locator too.
locator_on() {
  step "goal locator on the tokens of $1/encoder_8tok.onnx"
  PY -m plan8_models.goal_locator --encoder "$1/encoder_8tok.onnx" --out "$1"
}

# install_files STAGE PATTERN: replaces onnx/models' files matching PATTERN by STAGE's, and the
# fixtures by STAGE/fixtures.
install_files() {
  local stage=$1 pat=$2
  step "installing $pat from $stage into onnx/models and onnx/tests/fixtures"
  find onnx/models -maxdepth 1 -type f -name "$pat" \( -name '*.onnx' -o -name '*.pt' -o -name '*.md' -o -name '*.png' -o -name '*.json' \) -delete
  for f in "$stage"/encoder_$pat "$stage"/world_model_$pat "$stage"/goal_locator_$pat "$stage"/metrics_$pat; do
    case "$f" in *joint_tiny* | *backbone_*) continue ;; esac
    [ -f "$f" ] && cp "$f" onnx/models/
  done
  find onnx/tests/fixtures -maxdepth 1 -type f \( -name '*.npy' -o -name '*.onnx' \) -delete
  cp "$stage"/fixtures/*.npy "$stage"/fixtures/*.onnx onnx/tests/fixtures/
  du -sh onnx/models onnx/tests/fixtures
}

case "$PRESET" in
  rank8 | pose8)
    if [ "$PRESET" = rank8 ]; then
      resampler_on onnx/models/encoder_8tok.onnx "$STAGE" --tokens 8 --rank-weight 1
    else
      resampler_on onnx/models/encoder_8tok.onnx "$STAGE" "${PIXRANK_FLAGS[@]}" --pose-weight 1
    fi
    echo "train-models ($PRESET): done in $(( $(date +%s) - t0 )) s; staged in $STAGE, not installed:"
    echo "  plan8-sim eval --models $STAGE --world-seeds 900000-900009 --decompose --json"
    exit 0 ;;
  pixrank8)
    resampler_on onnx/models/encoder_8tok.onnx "$STAGE" "${PIXRANK_FLAGS[@]}"
    install_files "$STAGE" '*8tok*' ;;
  full)
    step "stage 1: pipeline preset full into $STAGE"
    PY -m plan8_models.pipeline --preset full --out "$STAGE" --fixtures "$STAGE/fixtures"
    step "stage 2: pixel-ranked 8-token resampler on stage 1's backbone"
    resampler_on "$STAGE/encoder_8tok.onnx" "$STAGE/pixrank8" "${PIXRANK_FLAGS[@]}"
    for f in "$STAGE"/pixrank8/*8tok* ; do cp "$f" "$STAGE"/; done
    rm -rf "$STAGE/fixtures" && cp -r "$STAGE/pixrank8/fixtures" "$STAGE/fixtures"
    install_files "$STAGE" '*' ;;
  first-cut)
    step "training preset $PRESET into $STAGE"
    PY -m plan8_models.pipeline --preset "$PRESET" --out "$STAGE" --fixtures "$STAGE/fixtures"
    locator_on "$STAGE"
    install_files "$STAGE" '*' ;;
esac
step "pytest"
(cd onnx/python && "$VENV/bin/python" -m pytest -q -p no:warnings)
echo "train-models ($PRESET): done in $(( $(date +%s) - t0 )) s"
