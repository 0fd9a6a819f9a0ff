#!/usr/bin/env bash
# scripts/package-deb.sh [--target TRIPLE] [--out DIR]
#
# Builds pepper-agent in release (for TRIPLE if given: aarch64-unknown-linux-gnu
# -> arm64, armv7-unknown-linux-gnueabihf -> armhf, x86_64-unknown-linux-gnu or
# none -> amd64) and packs a Debian package with dpkg-deb:
#
#   /usr/bin/pepper-agent                        the binary (stripped)
#   /lib/systemd/system/pepper-agent.service     Type=notify, watchdog, Restart=on-failure,
#                                                user pepper-agent (groups dialout, plugdev)
#   /lib/udev/rules.d/60-pepper-agent.rules      D435 (8086:0b07), /dev/pepper-arm symlink
#   /etc/pepper-agent/pepper-agent.conf          board and model paths      (conffile)
#   /etc/pepper-agent/board.toml                 boards/sawyer-d435.toml, link on
#                                                /dev/pepper-arm             (conffile)
#   /usr/share/pepper-agent/boards/*.toml        the repository's board profiles
#   /usr/share/doc/pepper-agent/                 README.Debian, copyright
#   /var/lib/pepper-agent/                       decision log (StateDirectory)
#
# The package's files come from packaging/deb/. Cross targets are linked with
# Debian's cross gcc (gcc-aarch64-linux-gnu, gcc-arm-linux-gnueabihf; see
# scripts/cross-arm.sh, which installs them). Cargo's output goes to stderr;
# the last line of stdout is the package's path:
#   .../target/deb/pepper-agent_<version>_<arch>.deb
# The feature set is the default (no realsense: see docs/deployment.md for a D435
# build); PEPPER_DEB_FEATURES="realsense" adds features.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

target=""
out="$root/target/deb"
while [ $# -gt 0 ]; do
    case "$1" in
        --target) target="${2:?--target needs a triple}"; shift 2 ;;
        --out) out="${2:?--out needs a directory}"; shift 2 ;;
        -h|--help) sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "package-deb.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done

case "$target" in
    ""|x86_64-unknown-linux-gnu) arch=amd64; strip=strip ;;
    aarch64-unknown-linux-gnu)
        arch=arm64; strip=aarch64-linux-gnu-strip
        export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER="${CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER:-aarch64-linux-gnu-gcc}" ;;
    armv7-unknown-linux-gnueabihf)
        arch=armhf; strip=arm-linux-gnueabihf-strip
        export CARGO_TARGET_ARMV7_UNKNOWN_LINUX_GNUEABIHF_LINKER="${CARGO_TARGET_ARMV7_UNKNOWN_LINUX_GNUEABIHF_LINKER:-arm-linux-gnueabihf-gcc}" ;;
    *) echo "package-deb.sh: --target $target: no Debian architecture known for it (x86_64-unknown-linux-gnu, aarch64-unknown-linux-gnu, armv7-unknown-linux-gnueabihf)" >&2; exit 2 ;;
esac

version="$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -1)"
[ -n "$version" ] || { echo "package-deb.sh: no workspace version in Cargo.toml" >&2; exit 1; }

# Natively, the agent is built with the package set of the bench tests'
# release build (tests/src/lib.rs): features resolve alike, so after them (or
# test-package-deb.sh, CI) the LTO build is not repeated. Cross, with the set
# of scripts/cross-arm.sh's build, for the same reason.
if [ -z "$target" ] || [ "$target" = x86_64-unknown-linux-gnu ]; then
    build=(cargo build --release -p pepper-agent -p pepper-sim-cli -p model-export -p pepper-bench-tests --bin pepper-agent)
else
    build=(cargo build --release -p pepper-agent --bin pepper-agent)
fi
[ -n "$target" ] && build+=(--target "$target")
[ -n "${PEPPER_DEB_FEATURES:-}" ] && build+=(--features "$PEPPER_DEB_FEATURES")
echo "package-deb.sh: ${build[*]}" >&2
"${build[@]}" >&2

target_dir="${CARGO_TARGET_DIR:-$root/target}"
if [ -n "$target" ]; then bin="$target_dir/$target/release/pepper-agent"; else bin="$target_dir/release/pepper-agent"; fi
[ -x "$bin" ] || { echo "package-deb.sh: $bin was not built" >&2; exit 1; }

name="pepper-agent_${version}_${arch}"
mkdir -p "$out"
stage="$(mktemp -d "$out/.stage-$name.XXXXXX")"
trap 'rm -rf "$stage"' EXIT
src="$root/packaging/deb"

install -D -m 0755 "$bin" "$stage/usr/bin/pepper-agent"
if command -v "$strip" >/dev/null 2>&1; then
    "$strip" --strip-unneeded "$stage/usr/bin/pepper-agent"
else
    echo "package-deb.sh: $strip not found; the binary is not stripped" >&2
fi
install -D -m 0644 "$src/pepper-agent.service" "$stage/lib/systemd/system/pepper-agent.service"
install -D -m 0644 "$src/60-pepper-agent.rules" "$stage/lib/udev/rules.d/60-pepper-agent.rules"
install -D -m 0644 "$src/pepper-agent.conf" "$stage/etc/pepper-agent/pepper-agent.conf"
# The installed board profile: the paper's rig, its link on the udev symlink.
install -d "$stage/etc/pepper-agent"
sed 's|^path = "/dev/ttyACM0"|path = "/dev/pepper-arm"|' boards/sawyer-d435.toml > "$stage/etc/pepper-agent/board.toml"
grep -q '^path = "/dev/pepper-arm"' "$stage/etc/pepper-agent/board.toml" ||
    { echo "package-deb.sh: boards/sawyer-d435.toml has no link path /dev/ttyACM0 to replace" >&2; exit 1; }
chmod 0644 "$stage/etc/pepper-agent/board.toml"
for b in boards/*.toml; do
    install -D -m 0644 "$b" "$stage/usr/share/pepper-agent/boards/$(basename "$b")"
done
install -D -m 0644 "$src/README.Debian" "$stage/usr/share/doc/pepper-agent/README.Debian"
cat > "$stage/usr/share/doc/pepper-agent/copyright" <<COPY
Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/
Upstream-Name: pepper-agent
Files: *
License: MIT OR Apache-2.0
COPY
chmod 0644 "$stage/usr/share/doc/pepper-agent/copyright"

install -d "$stage/DEBIAN"
for s in postinst prerm postrm; do install -m 0755 "$src/$s" "$stage/DEBIAN/$s"; done
printf '%s\n' /etc/pepper-agent/pepper-agent.conf /etc/pepper-agent/board.toml > "$stage/DEBIAN/conffiles"
size_kb="$(du -sk --exclude=DEBIAN "$stage" | cut -f1)"
cat > "$stage/DEBIAN/control" <<CONTROL
Package: pepper-agent
Version: $version
Architecture: $arch
Maintainer: pepper-agent developers <pepper-agent@localhost>
Section: misc
Priority: optional
Installed-Size: $size_kb
Depends: libc6 (>= 2.34), libgcc-s1, passwd
Recommends: systemd, udev
Description: perception agent of a sweet-pepper harvesting robot
 Classifies each pepper the arm controller presents from RGB-D frames,
 takes an extra viewpoint when it pays (eq. 1 of the paper), answers a
 verdict over a serial or CAN link and logs every decision. Runs as the
 systemd service pepper-agent (Type=notify, watchdog).
CONTROL

deb="$out/$name.deb"
dpkg-deb --root-owner-group -Zxz --build "$stage" "$deb.tmp" >&2
mv "$deb.tmp" "$deb"
echo "$deb"
