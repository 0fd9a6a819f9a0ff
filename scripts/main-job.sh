#!/usr/bin/env bash
# The main job on the simulated board, from a fresh machine: build everything,
# then run `pepper-agent demo`: train a model on a synthetic dataset (first run
# only; cached beside the executable), start the emulated arm as a second
# process on a pty, run 30 peppers through the agent over the serial link, and
# print each verdict and the summary (accuracy against the simulator's truth,
# share with an extra view, cost by eq. 7). Extra arguments go to `demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace
"${CARGO_TARGET_DIR:-target}/release/pepper-agent" demo "$@"
