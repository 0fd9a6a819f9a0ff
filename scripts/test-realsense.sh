#!/usr/bin/env bash
# Runs the RealSense backend tests from a fresh machine: provides librealsense2
# (scripts/realsense-sdk.sh), the recording venv (scripts/make-recording.sh), then
#   cargo test --workspace --features $FEATURES --lib --test realsense --test realsense_dataset realsense
#   cargo test --workspace --features $FEATURES --test realsense_run
# with FEATURES = the realsense feature of pepper-formats, pepper-agent and
# pepper-bench-tests: the format's and the agent's RealSense tests, then the
# bench tests (the whole workspace is resolved in both, as `cargo test
# --workspace` resolves it, so the dependencies it built are reused and the
# second command builds nothing the first did; the last builds the programs in release with the feature and checks that
# recorded dataset folders give the PNG folders' verdicts in `pepper-agent
# offline`, `pepper-train evaluate` and `pepper-agent run` with the emulated arm).
# Each step is bounded in time (REALSENSE_TEST_TIMEOUT seconds for each cargo
# step, default 2400). Extra arguments go to cargo test after `--`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
t0=$(date +%s)
stamp() { echo "test-realsense: $1 after $(($(date +%s) - t0)) s" >&2; }

env_lines="$(timeout 900 scripts/realsense-sdk.sh)"
eval "$env_lines"
stamp "SDK ready"
# Installs numpy and pypng into the venv now rather than inside the first test.
timeout 600 scripts/make-recording.sh --help >/dev/null
stamp "recording venv ready"
features=pepper-formats/realsense,pepper-agent/realsense,pepper-bench-tests/realsense
timeout "${REALSENSE_TEST_TIMEOUT:-2400}" \
    cargo test --workspace --features "$features" --lib --test realsense --test realsense_dataset realsense -- "$@"
stamp "format and agent tests passed"
timeout "${REALSENSE_TEST_TIMEOUT:-2400}" \
    cargo test --workspace --features "$features" --test realsense_run -- "$@"
stamp "tests passed"
