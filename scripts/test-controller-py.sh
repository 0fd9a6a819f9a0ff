#!/usr/bin/env bash
# Tests the Python controller library (boards/controller-py, package
# pepper_link): `pip install boards/controller-py` into a fresh venv, a check
# that it needs nothing newer than Python 3.9 (vermin), then every test with
# the installed package: the spec's golden vectors, framing and receiver
# edge cases, the reliability layer on a fake clock, the threaded controller
# against a scripted agent, and the real `pepper-agent run` over ptys (a clean
# run against `pepper-agent offline`, and the fault kinds of the Rust bench
# tests). Builds the release programs it needs. About a minute here. With
# PEPPER_OLD_AGENT=.../pepper-agent (a build from before protocol revision 2)
# it also checks that such an agent is recognised when a target is named.
#   scripts/test-controller-py.sh
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
target="${CARGO_TARGET_DIR:-$root/target}"

# The same set as the bench tests build (tests/src/lib.rs), so that after
# `cargo test --workspace` this builds nothing.
cargo build -q --release -p pepper-agent -p pepper-sim-cli -p model-export -p pepper-bench-tests --bins
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# Private copies: the shared target directory may be rebuilt meanwhile.
mkdir "$work/bin"
for p in pepper-agent pepper-train bench-dataset; do cp "$target/release/$p" "$work/bin/"; done

python3 -m venv "$work/venv"
py="$work/venv/bin/python"
"$py" -m pip install -q --disable-pip-version-check boards/controller-py
"$py" -m pip install -q --disable-pip-version-check vermin
installed=$("$py" -c 'import pepper_link, os; print(os.path.dirname(pepper_link.__file__))')
case "$installed" in
  "$work/venv/"*) echo "pepper_link installed at $installed" ;;
  *) echo "pepper_link imported from $installed, not from the venv" >&2; exit 1 ;;
esac
"$work/venv/bin/vermin" --target=3.9- --violations --no-tips -q boards/controller-py/src boards/controller-py/examples

# The tests import the installed package (src/ is not on the path).
cd boards/controller-py/tests
PEPPER_BIN_DIR="$work/bin" PEPPER_LINK_REQUIRE_AGENT=1 PEPPER_REPO="$root" \
  timeout 600 "$py" -B run_all.py
