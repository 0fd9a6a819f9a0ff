#!/usr/bin/env bash
# Runs every cargo-fuzz target for a bounded time (default 60 s each):
# frame_decoder (serial/CAN frames), model_loader (.pcm files), board_profile
# (board TOML). The board corpus is seeded with boards/*.toml; the model
# corpus with FUZZ_MODEL_SEED (a .pcm file) when given.
# Needs a nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`).
# Usage: scripts/fuzz.sh [seconds-per-target] [target...]
set -euo pipefail
secs="${1:-60}"
shift || true
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root/fuzz"
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
  echo "fuzz.sh: needs a nightly toolchain and cargo-fuzz (cargo install cargo-fuzz)" >&2
  exit 2
fi
mkdir -p corpus/board_profile corpus/model_loader
cp "$root"/boards/*.toml corpus/board_profile/
if [ -n "${FUZZ_MODEL_SEED:-}" ]; then
  cp "$FUZZ_MODEL_SEED" corpus/model_loader/
fi
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo +nightly fuzz list)
fi
for target in "${targets[@]}"; do
  echo "== fuzzing $target for ${secs}s"
  mkdir -p "corpus/$target"
  cargo +nightly fuzz run "$target" "corpus/$target" -- -max_total_time="$secs" -max_len=65536
done
