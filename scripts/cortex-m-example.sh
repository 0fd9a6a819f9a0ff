#!/usr/bin/env bash
# Builds the no_std example (agent/core/cortex-m-example) for a Cortex-M4F
# with a real model in flash, runs it, and checks it against x86: trains a
# 1000-tree red model on the simulated dataset (sim:1, in memory; nothing is
# written to the repository; CORTEX_M_MODEL=FILE uses one trained so),
# builds the example with PEPPER_MODEL naming it, lints it for both
# targets, prints its flash and RAM use with binutils-arm-none-eabi's size
# (the linker refuses an image that does not fit memory.x: 1 MiB flash,
# 128 KiB RAM), runs it on an emulated STM32F405
# (qemu-system-arm -machine netduinoplus2, a Cortex-M4F with that memory
# map) where it prints, through semihosting, the votes and verdicts of the
# inputs compiled in and its stack's high-water mark, runs the same program
# built for the host, and fails on any difference between the two outputs.
# A few minutes here, most of it the simulated dataset's features and the
# two release builds.
set -euo pipefail
cd "$(dirname "$0")/.."
rustup target add thumbv7em-none-eabihf >/dev/null
missing=()
command -v arm-none-eabi-size >/dev/null 2>&1 || missing+=(binutils-arm-none-eabi)
command -v qemu-system-arm >/dev/null 2>&1 || missing+=(qemu-system-arm)
if [ "${#missing[@]}" -gt 0 ]; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
if [ -n "${CORTEX_M_MODEL:-}" ]; then
  # A model trained by the caller the same way (CI trains one for this and
  # the fuzz targets' seed corpus).
  [ -f "$CORTEX_M_MODEL" ] || { echo "cortex-m-example.sh: CORTEX_M_MODEL=$CORTEX_M_MODEL: no such file" >&2; exit 2; }
  cp "$CORTEX_M_MODEL" "$work/red.pcm"
else
  # The package set of the bench tests' release build, so nothing is rebuilt after them.
  cargo build -q --release -p pepper-agent -p pepper-sim-cli -p model-export -p pepper-bench-tests --bins
  target="${CARGO_TARGET_DIR:-target}"
  "$target/release/pepper-train" train --dataset sim:1 --variety red --out "$work/red.pcm" >&2
fi
export PEPPER_MODEL="$work/red.pcm"
cd agent/core/cortex-m-example
# Its own workspace and target dir (the repository's is for the host).
export CARGO_TARGET_DIR="$PWD/target"
host="$(rustc -vV | sed -n 's/^host: //p')"
cargo fmt -- --check
cargo clippy --release -- -D warnings
cargo clippy --release --target "$host" --all-targets -- -D warnings
cargo build --release
elf=target/thumbv7em-none-eabihf/release/pepper-cortex-m-example
arm-none-eabi-size "$elf"

# The Cortex-M4F run: semihosting output on stdout, the program's exit
# status (0, or 1 if the model is refused, a write fails or it panics) as
# qemu's; the timeout catches a program that never exits.
start=$(date +%s%N)
status=0
timeout 300 qemu-system-arm -machine netduinoplus2 -cpu cortex-m4 -nographic -monitor none \
  -semihosting-config enable=on,target=native -kernel "$elf" >"$work/m4.txt" || status=$?
ms=$((($(date +%s%N) - start) / 1000000))
cat "$work/m4.txt"
if [ "$status" -ne 0 ]; then
  echo "the Cortex-M4F run exited with status $status (124: timed out)" >&2
  exit 1
fi
echo "(qemu-system-arm netduinoplus2: $ms ms)"

# The same program on the host; every line but the target's stack report
# must be the same.
cargo run -q --release --target "$host" >"$work/x86.txt"
grep -v '^stack: ' "$work/m4.txt" >"$work/m4-compared.txt"
if ! diff -u --label "$host" --label thumbv7em-none-eabihf "$work/x86.txt" "$work/m4-compared.txt"; then
  echo "the Cortex-M4F and $host outputs differ (above)" >&2
  exit 1
fi
vectors=$(grep -c '^vector ' "$work/x86.txt" || true)
frames=$(grep -c '^frame ' "$work/x86.txt" || true)
if [ "$vectors" -eq 0 ] || [ "$frames" -eq 0 ] ||
  ! grep -q "^summary: $vectors vectors, $frames golden frames, " "$work/x86.txt"; then
  echo "the output lacks the vectors', the frames' or the summary's lines" >&2
  exit 1
fi
echo "the $vectors vectors' and $frames golden frames' lines are the same on thumbv7em-none-eabihf and $host"

model=$(stat -c %s "$PEPPER_MODEL")
read -r text data bss _ < <(arm-none-eabi-size "$elf" | tail -1)
stack=$(sed -n 's/^stack: high-water mark \([0-9]*\) bytes reading the model, \([0-9]*\) bytes deciding.*, \([0-9]*\) bytes for the whole run.*/\1 \2 \3/p' "$work/m4.txt")
read -r stack_open stack_decide stack_run <<<"$stack"
if [ -z "${stack_run:-}" ]; then
  echo "no stack line in the Cortex-M4F output" >&2
  exit 1
fi
echo "flash $((text + data)) bytes (of which the model file $model), static RAM $((data + bss)) bytes," \
  "stack high-water mark $stack_open bytes (reading the model; $stack_decide deciding on a pepper, $stack_run the whole run)"
