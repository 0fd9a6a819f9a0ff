#!/usr/bin/env bash
# Builds the no_std example (agent/core/cortex-m-example) for a Cortex-M4F
# with a real model in flash: trains a 1000-tree red model on the simulated
# dataset (sim:1, in memory; nothing is written to the repository), builds
# the example with PEPPER_MODEL naming it, lints it, and prints its flash and
# RAM use with binutils-arm-none-eabi's size. The linker refuses an image that
# does not fit memory.x (1 MiB flash, 128 KiB RAM). A few minutes here,
# most of it the simulated dataset's features.
set -euo pipefail
cd "$(dirname "$0")/.."
rustup target add thumbv7em-none-eabihf >/dev/null
if ! command -v arm-none-eabi-size >/dev/null 2>&1; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq binutils-arm-none-eabi >/dev/null
fi
cargo build -q --release -p model-export --bins
target="${CARGO_TARGET_DIR:-target}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$target/release/pepper-train" train --dataset sim:1 --variety red --out "$work/red.pcm" >&2
export PEPPER_MODEL="$work/red.pcm"
cd agent/core/cortex-m-example
# Its own workspace and target dir (the repository's is for the host).
export CARGO_TARGET_DIR="$PWD/target"
cargo fmt -- --check
cargo clippy --release -- -D warnings
cargo build --release
elf=target/thumbv7em-none-eabihf/release/pepper-cortex-m-example
arm-none-eabi-size "$elf"
model=$(stat -c %s "$PEPPER_MODEL")
read -r text data bss _ < <(arm-none-eabi-size "$elf" | tail -1)
echo "flash $((text + data)) bytes (of which the model file $model), static RAM $((data + bss)) bytes"
