#!/usr/bin/env bash
# plan8's test command (the README's second command; CI runs it through .ci/run).
#
# Installs what it needs on a fresh Debian machine (the ARM cross toolchain and QEMU), then:
#   1. cargo fmt --check, clippy -D warnings (workspace and the Cortex-M4 firmware)
#   2. the host tests of the whole workspace (tract parity on the shipped models included)
#   2b. the Python smoke run (train -> export -> quantise -> parity on tiny data) and pytest,
#       in a venv outside the clone, then the Python camera client's tests against the wire
#       spec's vectors and the real plan8-planner over a pty (scripts/py-smoke.sh)
#   2c. cargo fuzz on the frame decoder and the planner node's messages, 60 s per target
#       (scripts/fuzz.sh; PLAN8_FUZZ_SECONDS changes the time, PLAN8_SKIP_FUZZ=1 skips it)
#   3. plan8-core for Cortex-M4F (thumbv7em-none-eabihf, no_std, no alloc) and the self-test
#      firmware under qemu-system-arm (mps2-an386)
#   4. plan8-core's tests for aarch64 Linux under qemu-user
#   5. the self-test plan's fingerprint must be equal on x86_64, aarch64 and Cortex-M4
#   6. the full planner on aarch64 (tract included) under qemu-user: one NWM plan (8
#      candidates) on the shipped world model, whose fingerprint must equal x86_64's bit for
#      bit (the first aarch64 build of tract takes ~10 minutes on 2 cores)
#   7. f16 arithmetic on aarch64 with FEAT_FP16 (qemu-aarch64 -cpu max): the shipped f32
#      models translated to f16 by tract, against onnxruntime's f32 fixtures
#      (examples/f16_parity.rs: the checks of onnx/tests/f16.rs on 8 frames)
#
# Cargo's build outputs live outside the clone, in $PLAN8_CACHE (default ~/.cache/plan8), so
# that reruns on the same machine reuse them; the run's temp files go to $PLAN8_CACHE/tmp-test.
# Set PLAN8_SKIP_CROSS=1 to run only steps 1-2.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
CACHE=${PLAN8_CACHE:-$HOME/.cache/plan8}
mkdir -p "$CACHE"
# Each step's header says how long the run has taken so far, so that a slow stage (a cold
# cache's builds, say) can be told from the others in CI's log.
T0=$(date +%s)
step() { printf '\n==> [%d s] %s\n' "$(( $(date +%s) - T0 ))" "$*"; }

# --- installs --------------------------------------------------------------------------------
APT_PACKAGES=(rustc-web rust-web-src cargo-web rust-web-clippy gcc-arm-none-eabi binutils-arm-none-eabi
              gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user qemu-system-arm)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ] && [ "${PLAN8_SKIP_CROSS:-0}" != 1 ]; then
  step "installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
for c in clippy rustfmt; do
  rustup component list --installed 2>/dev/null | grep -q "^$c" || { echo "rustup component $c is missing from this machine's toolchain" >&2; exit 1; }
done

# --- host ------------------------------------------------------------------------------------
export CARGO_TARGET_DIR="$CACHE/target-host"
# The tests and the smoke pipeline write scratch files (model files, datasets, reports) into
# the temp dir. The Rust tests and the smoke pipeline remove theirs; pytest keeps its last runs'
# (pytest-of-*) and torch its compile cache. Give the run a temp dir of its own, emptied at the
# start of every run, so that nothing piles up in the system's and what a failed run left stays
# there to look at until the next one.
export TMPDIR="$CACHE/tmp-test"
rm -rf "$TMPDIR"
mkdir -p "$TMPDIR"
step "cargo fmt --check"
cargo fmt --all --check
(cd core/m4-selftest && cargo fmt --check)
step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
step "host tests"
cargo test --workspace --locked
host_fp=$(cargo test -p plan8-core --locked --test planner selftest_plan_fingerprint -- --nocapture 2>/dev/null \
          | grep -o 'plan8-selftest fingerprint [0-9a-f]* cost [0-9a-f]*' || true)
[ -n "$host_fp" ] || { echo "host self-test printed no fingerprint" >&2; exit 1; }
# The binaries below are the ones `cargo test --workspace` just built (its bins and examples).
# Building them again with `cargo build -p ...` would resolve other features for the
# dependencies and, on an empty cache, build tract once more for each (5 min apiece here).
DEBUG_BIN="$CARGO_TARGET_DIR/debug"
for exe in plan8-sim plan8-planner examples/plan_fingerprint; do
  [ -x "$DEBUG_BIN/$exe" ] || { echo "cargo test --workspace left no $DEBUG_BIN/$exe" >&2; exit 1; }
done
step "Python models: smoke pipeline and pytest"
PLAN8_CACHE="$CACHE" PLAN8_SIM="$DEBUG_BIN/plan8-sim" PLAN8_PLANNER="$DEBUG_BIN/plan8-planner" \
  bash scripts/py-smoke.sh
step "plan8 full planner on x86_64: plan fingerprint on the shipped world model"
# NWM configuration with 8 candidates (24 rollouts per call): a full 80-candidate plan takes
# about 7 minutes under qemu-user below.
host_plan=$("$DEBUG_BIN/examples/plan_fingerprint" onnx/models/world_model_8tok.onnx 7 8 tract)
echo "$host_plan"
# The native world-model runtime rounds differently from tract (logits within ~2e-5), yet
# plans the same: its fingerprint must be tract's.
native_plan=$("$DEBUG_BIN/examples/plan_fingerprint" onnx/models/world_model_8tok.onnx 7 8 native)
echo "$native_plan"
fpx() { grep -o 'fingerprint [0-9a-f]* cost [0-9a-f]*' <<<"$1"; }
if [ -z "$(fpx "$host_plan")" ] || [ "$(fpx "$host_plan")" != "$(fpx "$native_plan")" ]; then
  echo "the native runtime's plan differs from tract's on x86_64" >&2
  exit 1
fi
if [ "${PLAN8_SKIP_FUZZ:-0}" != 1 ]; then
  step "cargo fuzz: frame decoder and planner-node messages"
  PLAN8_CACHE="$CACHE" bash scripts/fuzz.sh "${PLAN8_FUZZ_SECONDS:-60}"
fi

if [ "${PLAN8_SKIP_CROSS:-0}" = 1 ]; then
  echo "PLAN8_SKIP_CROSS=1: skipping the Cortex-M4 and aarch64 steps"
  exit 0
fi

# --- cross (Debian's rustc-web, whose std sources allow -Zbuild-std) --------------------------
export RUSTC=/usr/bin/rustc RUSTDOC=/usr/bin/rustdoc RUSTC_BOOTSTRAP=1
DEB_CARGO=/usr/bin/cargo
step "plan8-core for thumbv7em-none-eabihf (no_std, no alloc)"
CARGO_TARGET_DIR="$CACHE/target-thumb" $DEB_CARGO build -p plan8-core --locked -Zbuild-std=core \
  --target thumbv7em-none-eabihf
step "Cortex-M4 self-test firmware under qemu-system-arm (mps2-an386)"
(cd core/m4-selftest && PATH=/usr/bin:$PATH CARGO_TARGET_DIR="$CACHE/target-m4" $DEB_CARGO clippy --locked --release -- -D warnings)
m4_out=$(cd core/m4-selftest && CARGO_TARGET_DIR="$CACHE/target-m4" timeout 600 $DEB_CARGO run --locked --release 2>&1) || {
  echo "$m4_out"; echo "Cortex-M4 self-test failed" >&2; exit 1; }
echo "$m4_out" | grep '^plan8-'
arm-none-eabi-size "$CACHE/target-m4/thumbv7em-none-eabihf/release/plan8-m4-selftest"
m4_fp=$(echo "$m4_out" | grep -o 'plan8-selftest fingerprint [0-9a-f]* cost [0-9a-f]*' || true)

step "plan8-core tests for aarch64-unknown-linux-gnu under qemu-user"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
if ! CARGO_TARGET_DIR="$CACHE/target-aarch64" $DEB_CARGO test --locked -Zbuild-std -p plan8-core \
     --target aarch64-unknown-linux-gnu -- --nocapture >"$CACHE/aarch64-test.log" 2>&1; then
  tail -n 60 "$CACHE/aarch64-test.log"
  echo "aarch64 tests failed (whole log: $CACHE/aarch64-test.log)" >&2
  exit 1
fi
grep -E '^test result|plan8-selftest' "$CACHE/aarch64-test.log" || true
a64_fp=$(grep -o 'plan8-selftest fingerprint [0-9a-f]* cost [0-9a-f]*' "$CACHE/aarch64-test.log" | head -n1 || true)

step "the full planner for aarch64-unknown-linux-gnu under qemu-user (tract included; its first build takes ~10 minutes on 2 cores)"
A64="$CACHE/target-aarch64"
CARGO_TARGET_DIR="$A64" $DEB_CARGO build --locked -Zbuild-std --release -q -p plan8-onnx \
  --target aarch64-unknown-linux-gnu --example plan_fingerprint
a64_plan=$(qemu-aarch64 -L /usr/aarch64-linux-gnu \
  "$A64/aarch64-unknown-linux-gnu/release/examples/plan_fingerprint" onnx/models/world_model_8tok.onnx 7 8 tract)

step "f16 arithmetic on aarch64 with FEAT_FP16 (qemu-aarch64 -cpu max): tract's native f16 kernels vs onnxruntime f32"
CARGO_TARGET_DIR="$A64" $DEB_CARGO build --locked -Zbuild-std --release -q -p plan8-onnx \
  --target aarch64-unknown-linux-gnu --example f16_parity
# qemu-user 7 shows the host's /proc/cpuinfo, where tract looks for the CPU: name a
# Cortex-A55 (ARMv8.2-A with FEAT_FP16, a common edge-board core) so that tract picks its
# native f16 kernels; -cpu max makes qemu execute them.
if ! TRACT_CPU_AARCH64_KIND=a55 qemu-aarch64 -cpu max -L /usr/aarch64-linux-gnu \
     "$A64/aarch64-unknown-linux-gnu/release/examples/f16_parity" 8 >"$CACHE/aarch64-f16.log" 2>&1; then
  cat "$CACHE/aarch64-f16.log"
  echo "aarch64 f16 parity failed" >&2
  exit 1
fi
cat "$CACHE/aarch64-f16.log"
if ! grep -q 'native f16: true, tract f16 kernels: true' "$CACHE/aarch64-f16.log"; then
  echo "qemu's aarch64 CPU did not report FEAT_FP16: the native f16 path was not tested" >&2
  exit 1
fi

step "fingerprints"
printf 'self-test plan (plan8-core, analytic model):\n  x86_64     %s\n  aarch64    %s\n  cortex-m4  %s\n' "$host_fp" "$a64_fp" "$m4_fp"
if [ -z "$a64_fp" ] || [ -z "$m4_fp" ] || [ "$host_fp" != "$a64_fp" ] || [ "$host_fp" != "$m4_fp" ]; then
  echo "fingerprints differ: the same seed must give the same plan on every target" >&2
  exit 1
fi
printf 'NWM plan on the shipped world model (tract):\n  x86_64     %s\n  aarch64    %s\n' "$host_plan" "$a64_plan"
fp() { grep -o 'fingerprint [0-9a-f]* cost [0-9a-f]*' <<<"$1"; }
if [ -z "$(fp "$a64_plan")" ] || [ "$(fp "$host_plan")" != "$(fp "$a64_plan")" ]; then
  echo "the tract plan differs between x86_64 and aarch64" >&2
  exit 1
fi
echo "all targets agree"
echo "all tests passed in $(( $(date +%s) - T0 )) s"
