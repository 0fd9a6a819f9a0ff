#!/usr/bin/env bash
# Runs the RealSense backend tests from a fresh machine: provides librealsense2
# (scripts/realsense-sdk.sh), the recording venv (scripts/make-recording.sh), then
#   cargo test -p pepper-agent --features realsense realsense
# Each step is bounded in time (REALSENSE_TEST_TIMEOUT seconds for the cargo step,
# default 2400). Extra arguments go to cargo test after `--`.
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
    cargo test -p pepper-agent --features realsense realsense -- "$@"
stamp "tests passed"
