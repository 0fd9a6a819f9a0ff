#!/usr/bin/env bash
# Runs the RealSense backend tests from a fresh machine: provides librealsense2
# (scripts/realsense-sdk.sh), the recording venv (scripts/make-recording.sh), then
#   cargo test -p pepper-formats --features realsense realsense
#   cargo test -p pepper-agent --features realsense realsense
#   cargo test -p pepper-bench-tests --features realsense --test realsense_run
# (the second builds the programs in release with the feature and checks that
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
timeout "${REALSENSE_TEST_TIMEOUT:-2400}" \
    cargo test -p pepper-formats --features realsense realsense -- "$@"
stamp "format tests passed"
timeout "${REALSENSE_TEST_TIMEOUT:-2400}" \
    cargo test -p pepper-agent --features realsense realsense -- "$@"
stamp "agent tests passed"
timeout "${REALSENSE_TEST_TIMEOUT:-2400}" \
    cargo test -p pepper-bench-tests --features realsense --test realsense_run -- "$@"
stamp "tests passed"
