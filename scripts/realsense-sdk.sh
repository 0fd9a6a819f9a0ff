#!/usr/bin/env bash
# Provides librealsense2 2.56.5 for `cargo build -p pepper-agent --features realsense`
# on a machine without Intel's packages (Debian 12 has none).
#
#   scripts/realsense-sdk.sh [PREFIX]            # set up, then print the env to export
#   eval "$(scripts/realsense-sdk.sh)"           # set up and export in this shell
#   source "$PREFIX/env.sh"                      # later shells
#
# PREFIX defaults to ${CARGO_TARGET_DIR:-<repo>/target}/realsense-sdk.
#
# What it does (idempotent; a second run only prints the env):
#  1. If pkg-config already finds `realsense2` (Intel's librealsense2-dev), prints nothing to
#     export and exits: realsense-sys links the system library.
#  2. apt-get installs the runtime libraries the SDK needs: libusb-1.0-0, libudev1,
#     libpython3.11 (see 4), pkg-config, python3-venv.
#  3. Makes a venv PREFIX/venv (python3.11) with pyrealsense2==2.56.5.9235 and patchelf from
#     PyPI. The same venv runs scripts/make_recording.py.
#  4. The wheel's extension module has librealsense 2.56.5 linked in and exports its whole C API.
#     It is copied to PREFIX/lib/librealsense2.so.2.56.5 with soname librealsense2.so.2.56 and
#     libpython3.11.so.1.0 added as NEEDED (the module leaves Python symbols unresolved; a Rust
#     program never initialises Python, it only needs the symbols to resolve), plus the
#     librealsense2.so.2.56 / librealsense2.so links and PREFIX/lib/pkgconfig/realsense2.pc.
#  5. Writes PREFIX/env.sh and prints it: PKG_CONFIG_PATH for the build, LD_LIBRARY_PATH to run.
#
# Messages go to stderr; only the `export` lines go to stdout.
set -euo pipefail

WHEEL_VERSION=2.56.5.9235
LIB_VERSION=2.56.5
SONAME=librealsense2.so.2.56

log() { echo "realsense-sdk: $*" >&2; }
die() {
    log "error: $*"
    exit 1
}

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
PREFIX="${1:-$TARGET_DIR/realsense-sdk}"
mkdir -p "$PREFIX"
PREFIX="$(cd "$PREFIX" && pwd)"
LIB="$PREFIX/lib"
VENV="$PREFIX/venv"
STAMP="$PREFIX/.done-$WHEEL_VERSION"

# 1. A system librealsense2 (not ours) wins.
if [ ! -e "$STAMP" ] && command -v pkg-config >/dev/null 2>&1 &&
    pkg-config --exists realsense2 2>/dev/null; then
    found="$(pkg-config --modversion realsense2)"
    case "$found" in
    2.56.*) log "system librealsense2 $found found by pkg-config; nothing to do" ;;
    *) log "warning: system librealsense2 $found found; realsense-sys 2.56.5 ships bindings for 2.56.5" ;;
    esac
    exit 0
fi

print_env() {
    cat "$PREFIX/env.sh"
}

if [ -e "$STAMP" ] && [ -e "$LIB/$SONAME" ] && [ -e "$LIB/pkgconfig/realsense2.pc" ]; then
    log "already set up in $PREFIX"
    print_env
    exit 0
fi

# 2. Runtime libraries from Debian.
need_pkgs=()
for p in libusb-1.0-0 libudev1 libpython3.11 pkg-config python3.11-venv; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || need_pkgs+=("$p")
done
if [ "${#need_pkgs[@]}" -gt 0 ]; then
    command -v apt-get >/dev/null || die "missing ${need_pkgs[*]} and no apt-get to install them"
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    log "apt-get install ${need_pkgs[*]}"
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" >&2 ||
        { $SUDO apt-get update -qq >&2 && $SUDO apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" >&2; } ||
        die "apt-get install ${need_pkgs[*]} failed"
fi

# 3. The venv (python 3.11: the wheel is cp311).
PY=""
for c in /usr/bin/python3.11 python3.11 python3; do
    if command -v "$c" >/dev/null 2>&1 &&
        [ "$("$c" -c 'import sys; print("%d.%d" % sys.version_info[:2])')" = "3.11" ]; then
        PY="$(command -v "$c")"
        break
    fi
done
[ -n "$PY" ] || die "python 3.11 not found (pyrealsense2 $WHEEL_VERSION is cp311 only)"
if [ ! -x "$VENV/bin/python" ]; then
    log "creating venv $VENV with $PY"
    "$PY" -m venv "$VENV" >&2 || die "python3.11 -m venv $VENV failed (is python3-venv installed?)"
fi
if ! "$VENV/bin/python" -c 'import pyrealsense2, sys; sys.exit(0)' 2>/dev/null ||
    [ ! -x "$VENV/bin/patchelf" ]; then
    log "pip install pyrealsense2==$WHEEL_VERSION patchelf"
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check --only-binary=:all: \
        "pyrealsense2==$WHEEL_VERSION" patchelf >&2 || die "pip install failed"
fi
MODULE="$("$VENV/bin/python" - <<'EOF'
import glob, os, importlib.util
spec = importlib.util.find_spec("pyrealsense2")
d = os.path.dirname(spec.origin)
m = glob.glob(os.path.join(d, "pyrealsense2.cpython-311-*.so"))
print(m[0] if m else "")
EOF
)"
[ -n "$MODULE" ] && [ -f "$MODULE" ] || die "pyrealsense2 extension module not found in $VENV"

# 4. The library, its links, and the pkg-config file.
mkdir -p "$LIB/pkgconfig"
tmp="$LIB/.librealsense2.so.$LIB_VERSION.tmp"
cp "$MODULE" "$tmp"
"$VENV/bin/patchelf" --set-soname "$SONAME" "$tmp"
"$VENV/bin/patchelf" --print-needed "$tmp" | grep -qx 'libpython3.11.so.1.0' ||
    "$VENV/bin/patchelf" --add-needed libpython3.11.so.1.0 "$tmp"
mv -f "$tmp" "$LIB/librealsense2.so.$LIB_VERSION"
ln -sfn "librealsense2.so.$LIB_VERSION" "$LIB/$SONAME"
ln -sfn "$SONAME" "$LIB/librealsense2.so"
cat >"$LIB/pkgconfig/realsense2.pc" <<EOF
prefix=$PREFIX
libdir=\${prefix}/lib
includedir=\${prefix}/include

Name: realsense2
Description: librealsense $LIB_VERSION (from the pyrealsense2 $WHEEL_VERSION wheel)
Version: $LIB_VERSION
Libs: -L\${libdir} -lrealsense2
Cflags: -I\${includedir}
EOF

# Check, outside Python, that the library loads and every symbol resolves.
undef="$(LD_LIBRARY_PATH="$LIB" ldd -r "$LIB/$SONAME" 2>&1 | grep -E 'undefined symbol|not found' || true)"
[ -z "$undef" ] || die "$LIB/$SONAME does not link: $(echo "$undef" | head -5)"
log "librealsense2 $LIB_VERSION in $LIB: all symbols resolve"

# 5. The environment.
cat >"$PREFIX/env.sh" <<EOF
export PKG_CONFIG_PATH="$LIB/pkgconfig\${PKG_CONFIG_PATH:+:\$PKG_CONFIG_PATH}"
export LD_LIBRARY_PATH="$LIB\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}"
export REALSENSE_SDK_PREFIX="$PREFIX"
EOF
touch "$STAMP"
log "set up in $PREFIX (for an rpath instead of LD_LIBRARY_PATH: RUSTFLAGS=\"-C link-arg=-Wl,-rpath,$LIB\")"
print_env
