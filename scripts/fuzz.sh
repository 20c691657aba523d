#!/usr/bin/env bash
# Fuzzes the wire protocol for a bounded time (issue #5; the test command runs it):
#   frame_decoder  arbitrary link bytes into the streaming frame decoder (and the same bytes
#                  framed with a valid CRC, which reaches postcard);
#   node_messages  arbitrary validly framed messages into the planner node's state machine.
# Usage: scripts/fuzz.sh [SECONDS_PER_TARGET]   (default 60; PLAN8_FUZZ_SECONDS also works)
# Installs cargo-fuzz when it is missing. cargo fuzz needs a nightly compiler's flags; the
# machine has one stable toolchain, so RUSTC_BOOTSTRAP=1 lets it take them. A crash leaves
# its input under core/fuzz/artifacts/ and makes this script fail.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-${PLAN8_FUZZ_SECONDS:-60}}
case "$secs" in -h|--help) sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
[[ "$secs" =~ ^[0-9]+$ ]] || { echo "fuzz.sh: SECONDS must be a whole number, not '$secs'" >&2; exit 2; }
export CARGO_TARGET_DIR="${PLAN8_CACHE:-$HOME/.cache/plan8}/target-fuzz"
if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "==> installing cargo-fuzz (once)"
  cargo install --locked -q cargo-fuzz
fi
export RUSTC_BOOTSTRAP=1
cd core
for target in frame_decoder node_messages; do
  echo "==> fuzzing $target for ${secs} s"
  corpus="$CARGO_TARGET_DIR/corpus/$target"
  mkdir -p "$corpus"
  log="$CARGO_TARGET_DIR/$target.log"
  if ! cargo fuzz run --release "$target" "$corpus" -- -max_total_time="$secs" -print_final_stats=1 >"$log" 2>&1; then
    tail -40 "$log" >&2
    echo "fuzz.sh: $target failed; the input is under core/fuzz/artifacts/$target" >&2
    exit 1
  fi
  grep -E '^(Done |stat::number_of_executed_units|stat::peak_rss_mb)' "$log" || tail -3 "$log"
done
