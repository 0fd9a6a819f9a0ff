#!/usr/bin/env bash
# scripts/cross-arm.sh: the agent on ARM Linux, checked on an x86 machine.
#
#  1. installs Debian's cross linkers and qemu-user (gcc-aarch64-linux-gnu,
#     gcc-arm-linux-gnueabihf, libc6-dev-arm64-cross, libc6-dev-armhf-cross,
#     qemu-user) and the Rust targets (rustup target add);
#  2. cross-builds pepper-agent for aarch64-unknown-linux-gnu in release
#     (64-bit Raspberry Pi OS, Jetson) and checks it for
#     armv7-unknown-linux-gnueabihf (32-bit Raspberry Pi OS: catches usize
#     and alignment assumptions; a dev build when its tests run);
#  3. runs the agent's unit tests for aarch64 under qemu-aarch64 and (unless
#     PEPPER_CROSS_ARMV7_TESTS=0) for armv7 under qemu-arm (cargo runners set
#     through CARGO_TARGET_<TRIPLE>_RUNNER for this script only: nothing is
#     written to a cargo config, x86 builds are untouched);
#  4. runs tests/tests/cross_agent.rs (resolved as `cargo test --workspace`
#     resolves, so the x86 side is that command's build): the aarch64 `pepper-agent offline`
#     under qemu prints the x86 agent's lines byte for byte on the same
#     dataset and model; then the aarch64 `pepper-agent run` under qemu
#     against the x86 `pepper-sim arm` over a pty, whose decision log must
#     equal the x86 agent's (PEPPER_CROSS_SERIAL=0 skips it). qemu-user does
#     not emulate the termios2 ioctls the serial library sets the baud rate
#     with; the agent then opens the port with POSIX termios (a warning in
#     its log), see agent/src/link/termios.rs.
#
# No realsense feature (see docs/deployment.md for a D435 build on ARM). Prints the
# time of each step; times under emulation are not the ARM computer's.
set -euo pipefail
cd "$(dirname "$0")/.."
t0=$(date +%s)
last=$t0
step() {
    local now; now=$(date +%s)
    echo "== cross-arm: $1 (step before: $((now - last)) s, total $((now - t0)) s)"
    last=$now
}

step "cross toolchains"
if command -v apt-get >/dev/null 2>&1; then
    need=()
    for p in gcc-aarch64-linux-gnu gcc-arm-linux-gnueabihf libc6-dev-arm64-cross libc6-dev-armhf-cross qemu-user; do
        dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
    done
    if [ ${#need[@]} -gt 0 ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
    fi
fi
rustup target add aarch64-unknown-linux-gnu armv7-unknown-linux-gnueabihf

export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_ARMV7_UNKNOWN_LINUX_GNUEABIHF_LINKER=arm-linux-gnueabihf-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
export CARGO_TARGET_ARMV7_UNKNOWN_LINUX_GNUEABIHF_RUNNER="qemu-arm -L /usr/arm-linux-gnueabihf"
target_dir="${CARGO_TARGET_DIR:-$PWD/target}"

step "release build for aarch64-unknown-linux-gnu"
cargo build --release -p pepper-agent --bin pepper-agent --target aarch64-unknown-linux-gnu
a64="$target_dir/aarch64-unknown-linux-gnu/release/pepper-agent"
file "$a64" 2>/dev/null || true
$CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER "$a64" --version

# armv7: the point is 32-bit usize and alignment, which the compiler checks;
# with its unit tests off (CI) `cargo check` is all that is needed. With them
# on, a dev build (the agent and its core are optimised there too, see
# Cargo.toml) that shares its dependencies with the unit tests below, run
# once under qemu-arm. `scripts/package-deb.sh --target
# armv7-unknown-linux-gnueabihf` makes the release build.
if [ "${PEPPER_CROSS_ARMV7_TESTS:-1}" = 1 ]; then
    step "dev build for armv7-unknown-linux-gnueabihf"
    cargo build -p pepper-agent --bin pepper-agent --target armv7-unknown-linux-gnueabihf
    a32="$target_dir/armv7-unknown-linux-gnueabihf/debug/pepper-agent"
    $CARGO_TARGET_ARMV7_UNKNOWN_LINUX_GNUEABIHF_RUNNER "$a32" --version
else
    step "cargo check for armv7-unknown-linux-gnueabihf (the agent, its unit tests and programs)"
    cargo check -p pepper-agent --lib --tests --bins --target armv7-unknown-linux-gnueabihf
fi

step "agent unit tests for aarch64 under qemu-aarch64"
cargo test -p pepper-agent --lib --target aarch64-unknown-linux-gnu

if [ "${PEPPER_CROSS_ARMV7_TESTS:-1}" = 1 ]; then
    step "agent unit tests for armv7 (32-bit) under qemu-arm"
    cargo test -p pepper-agent --lib --target armv7-unknown-linux-gnueabihf
fi

export PEPPER_CROSS_AGENT="$CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER $a64"
step "aarch64 agent under qemu: offline lines equal the x86 agent's"
cargo test --workspace --test cross_agent -- --ignored --nocapture the_cross_built_agent_classifies_offline_as_x86
if [ "${PEPPER_CROSS_SERIAL:-1}" = 1 ]; then
    step "aarch64 agent under qemu against the x86 emulated arm (decision logs equal)"
    cargo test --workspace --test cross_agent -- --ignored --nocapture the_cross_built_agent_logs_the_x86_verdicts
fi

step "done"
