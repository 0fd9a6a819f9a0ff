#!/usr/bin/env bash
# scripts/test-package-deb.sh: the Debian package, checked in CI.
#
#  1. builds the amd64 package (scripts/package-deb.sh) and, when the aarch64
#     cross build is there (scripts/cross-arm.sh ran) or PEPPER_DEB_ARM64=1,
#     the arm64 one (PEPPER_DEB_ARM64=0: never);
#  2. checks their contents and fields (dpkg-deb -c, -f): architecture,
#     binary of the right machine, unit, udev rules, conffiles;
#  3. installs the amd64 package on this machine (apt-get install ./deb),
#     lints the installed unit with systemd-analyze verify;
#  4. trains a small model on the simulated board's profile as installed,
#     starts `pepper-sim arm` on a pty and runs the installed
#     `/usr/bin/pepper-agent check --synthetic` against it: every check must
#     pass;
#  5. removes the package again (dpkg --purge; the system user stays).
# Needs root (dpkg -i).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
target_dir="${CARGO_TARGET_DIR:-$root/target}"
fail() { echo "test-package-deb: FAIL: $*" >&2; exit 1; }
tmp="$(mktemp -d)"
arm_pid=""
cleanup() {
    [ -n "$arm_pid" ] && kill "$arm_pid" 2>/dev/null || true
    rm -rf "$tmp"
}
trap cleanup EXIT

need=()
for p in dpkg-dev file systemd; do dpkg -s "$p" >/dev/null 2>&1 || need+=("$p"); done
if [ ${#need[@]} -gt 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

# Checks a package's fields and contents: $1 the .deb, $2 the Debian
# architecture, $3 what `file` says of the binary's machine.
check_deb() {
    local deb=$1 arch=$2 machine=$3
    [ -f "$deb" ] || fail "$deb not built"
    case "$(basename "$deb")" in pepper-agent_*_"$arch".deb) ;; *) fail "$deb: name is not pepper-agent_<version>_$arch.deb" ;; esac
    [ "$(dpkg-deb -f "$deb" Architecture)" = "$arch" ] || fail "$deb: Architecture is not $arch"
    [ "$(dpkg-deb -f "$deb" Package)" = pepper-agent ] || fail "$deb: Package"
    local list; list="$(dpkg-deb -c "$deb")"
    for f in ./usr/bin/pepper-agent ./lib/systemd/system/pepper-agent.service \
             ./lib/udev/rules.d/60-pepper-agent.rules ./etc/pepper-agent/pepper-agent.conf \
             ./etc/pepper-agent/board.toml ./usr/share/pepper-agent/boards/sim.toml \
             ./usr/share/doc/pepper-agent/README.Debian; do
        grep -q " $f\$" <<<"$list" || fail "$deb: no $f in dpkg-deb -c"
    done
    grep -q '^-rwxr-xr-x root/root .* ./usr/bin/pepper-agent$' <<<"$list" || fail "$deb: binary mode or owner"
    local x="$tmp/x-$arch"
    mkdir -p "$x"
    dpkg-deb -x "$deb" "$x"
    dpkg-deb -e "$deb" "$x/DEBIAN"
    file -b "$x/usr/bin/pepper-agent" | grep -q "$machine" || fail "$deb: binary is $(file -b "$x/usr/bin/pepper-agent")"
    [ "$(cat "$x/DEBIAN/conffiles")" = "$(printf '%s\n' /etc/pepper-agent/pepper-agent.conf /etc/pepper-agent/board.toml)" ] ||
        fail "$deb: conffiles"
    grep -q '^path = "/dev/pepper-arm"$' "$x/etc/pepper-agent/board.toml" || fail "$deb: board.toml link path"
    grep -q 'ATTRS{idVendor}=="8086", ATTRS{idProduct}=="0b07"' "$x/lib/udev/rules.d/60-pepper-agent.rules" || fail "$deb: D435 rule"
    grep -q 'SYMLINK+="pepper-arm"' "$x/lib/udev/rules.d/60-pepper-agent.rules" || fail "$deb: serial symlink rule"
    for k in Type=notify WatchdogSec= Restart=on-failure User=pepper-agent "SupplementaryGroups=dialout plugdev"; do
        grep -q "^$k" "$x/lib/systemd/system/pepper-agent.service" || fail "$deb: unit has no $k"
    done
    echo "test-package-deb: $deb: $(dpkg-deb -f "$deb" Version) $arch, $(wc -l <<<"$list") entries, $(du -k "$deb" | cut -f1) KiB"
}

echo "== amd64 package"
deb64="$(scripts/package-deb.sh | tail -n 1)"
check_deb "$deb64" amd64 "x86-64"

arm64="${PEPPER_DEB_ARM64:-auto}"
if [ "$arm64" = auto ] && [ -x "$target_dir/aarch64-unknown-linux-gnu/release/pepper-agent" ]; then arm64=1; fi
if [ "$arm64" = 1 ]; then
    echo "== arm64 package"
    deba="$(scripts/package-deb.sh --target aarch64-unknown-linux-gnu | tail -n 1)"
    check_deb "$deba" arm64 "ARM aarch64"
fi

echo "== install the amd64 package"
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$deb64" >/dev/null
[ -x /usr/bin/pepper-agent ] || fail "/usr/bin/pepper-agent not installed"
getent passwd pepper-agent >/dev/null || fail "no pepper-agent user"
for g in dialout plugdev; do id -nG pepper-agent | tr ' ' '\n' | grep -qx "$g" || fail "pepper-agent not in $g"; done
[ -d /var/lib/pepper-agent ] || fail "no /var/lib/pepper-agent"
dpkg-query -W -f='${Conffiles}\n' pepper-agent | grep -q /etc/pepper-agent/board.toml || fail "board.toml is not a conffile"

echo "== systemd-analyze verify"
verify="$(systemd-analyze verify /lib/systemd/system/pepper-agent.service 2>&1)" || fail "systemd-analyze verify: $verify"
# Warnings about the container's own units are not ours.
if grep -i "pepper-agent" <<<"$verify"; then fail "systemd-analyze verify complained about the unit"; fi
echo "systemd-analyze verify: clean"

echo "== the installed check against the simulated board"
# The same package set as the bench tests build (tests/src/lib.rs), so the
# features unify alike and nothing is rebuilt after them.
cargo build -q --release -p pepper-agent -p pepper-sim-cli -p model-export -p pepper-bench-tests --bins
board=/usr/share/pepper-agent/boards/sim.toml
"$target_dir/release/bench-dataset" "$tmp/data" 12 3 >/dev/null
"$target_dir/release/pepper-train" train --dataset "$tmp/data" --variety red --trees 20 \
    --board "$board" --out "$tmp/model.pcm" >/dev/null 2>"$tmp/train.err" || { cat "$tmp/train.err" >&2; fail "training"; }
"$target_dir/release/pepper-sim" arm --port "$tmp/arm.tty" --create-pty --dataset "$tmp/data" \
    --spool "$tmp/spool" --board "$board" --peppers 1 2>"$tmp/arm.err" &
arm_pid=$!
for _ in $(seq 300); do [ -e "$tmp/arm.tty" ] && break; sleep 0.1; done
[ -e "$tmp/arm.tty" ] || { cat "$tmp/arm.err" >&2; fail "the arm published no pty"; }
out="$(/usr/bin/pepper-agent check --board "$board" --model "$tmp/model.pcm" --synthetic \
    --port "$tmp/arm.tty" --spool "$tmp/spool" --link-wait-s 5)" || { echo "$out"; fail "installed check failed"; }
echo "$out"
for c in board model camera frame pipeline link; do
    grep -q "^PASS $c " <<<"$out" || fail "no PASS $c line"
done
kill "$arm_pid" 2>/dev/null || true
wait "$arm_pid" 2>/dev/null || true
arm_pid=""

echo "== remove the package"
dpkg --purge pepper-agent >/dev/null
[ ! -e /usr/bin/pepper-agent ] || fail "/usr/bin/pepper-agent left after purge"
echo "test-package-deb: ok"
