#!/usr/bin/env bash
# Runs scripts/make_recording.py in the venv of scripts/realsense-sdk.sh (pyrealsense2 2.56.5),
# adding numpy and pypng to it on first use. Arguments go to make_recording.py:
#   scripts/make-recording.sh SHOT_DIR [--views 0 1] [--out DIR] [--frames 5] [--vary]
#       [--lead-in-s 0.25] [--depth-only]
# The SDK prefix is ${REALSENSE_SDK_PREFIX:-${CARGO_TARGET_DIR:-<repo>/target}/realsense-sdk}.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PREFIX="${REALSENSE_SDK_PREFIX:-${CARGO_TARGET_DIR:-$ROOT/target}/realsense-sdk}"
PY="$PREFIX/venv/bin/python"
if [ ! -x "$PY" ] || ! "$PY" -c 'import pyrealsense2' 2>/dev/null; then
    # A machine with Intel's librealsense2 still needs the venv for pyrealsense2:
    # realsense-sdk.sh exits early there, so make the venv here.
    "$ROOT/scripts/realsense-sdk.sh" "$PREFIX" >/dev/null
    if [ ! -x "$PY" ]; then
        python3.11 -m venv "$PREFIX/venv" >&2
    fi
    "$PY" -c 'import pyrealsense2' 2>/dev/null ||
        "$PY" -m pip install -q --disable-pip-version-check --only-binary=:all: \
            pyrealsense2==2.56.5.9235 >&2
fi
if ! "$PY" -c 'import numpy, png' 2>/dev/null; then
    "$PY" -m pip install -q --disable-pip-version-check numpy pypng >&2
fi
exec "$PY" "$ROOT/scripts/make_recording.py" "$@"
