#!/usr/bin/env bash
# Runs every fuzz target of fuzz/ for a bounded time (default 60 s each) and
# fails on the first crash (a panic, an overflow, an abort): frame_decoder
# (serial/CAN frames), model_loader (.pcm files), board_profile (board TOML),
# ply (PLY clouds), view_json (view<i>.json), labels_csv (labels.csv).
#
# The targets are libFuzzer programs (libfuzzer-sys). With cargo-fuzz
# installed they are run through it; otherwise they are built here with the
# nightly toolchain and the instrumentation flags cargo-fuzz uses (coverage
# counters, compare tracing, debug assertions and overflow checks on; no
# AddressSanitizer: the crates under test forbid unsafe code), so CI needs
# only `rustup toolchain install nightly`.
#
# Corpora: board_profile is seeded with boards/*.toml, frame_decoder with
# every golden frame of docs/protocol.md (each message kind, tag 7 included;
# one file each and one with all of them, behind the chunk-length byte), ply,
# view_json and labels_csv with small valid files written here, model_loader
# with FUZZ_MODEL_SEED (a .pcm file) when given. A crash leaves its input in
# fuzz/artifacts/<target>/.
# Usage: scripts/fuzz.sh [seconds-per-target] [target...]
set -euo pipefail
secs="${1:-60}"
shift || true
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root/fuzz"
if ! cargo +nightly --version >/dev/null 2>&1; then
  echo "fuzz.sh: needs the nightly toolchain (rustup toolchain install nightly)" >&2
  exit 2
fi

seed() {
  mkdir -p corpus/board_profile corpus/model_loader corpus/ply corpus/view_json corpus/labels_csv \
    corpus/frame_decoder
  cp "$root"/boards/*.toml corpus/board_profile/
  python3 - "$root/agent/core/tests/golden/protocol_vectors.txt" corpus/frame_decoder <<'PY'
import pathlib, re, sys
golden, out = pathlib.Path(sys.argv[1]).read_text(), pathlib.Path(sys.argv[2])
frames = re.findall(r"\[(\w+)\](?:\n.*){3}\nframe   (.*)", golden)
for name, hexes in frames:
    (out / f"golden-{name}").write_bytes(b"\x07" + bytes.fromhex(hexes.replace(" ", "")))
(out / "golden-all").write_bytes(b"\x40" + b"".join(bytes.fromhex(h.replace(" ", "")) for _, h in frames))
PY
  if [ -n "${FUZZ_MODEL_SEED:-}" ]; then
    cp "$FUZZ_MODEL_SEED" corpus/model_loader/
  fi
  local head='element vertex 2
property float x
property float y
property float z
property uchar red
property uchar green
property uchar blue
end_header'
  printf 'ply\nformat ascii 1.0\n%s\n0.1 -0.2 0.25 255 0 7\n0.0015 2 -3.25 1 2 3\n' "$head" \
    >corpus/ply/ascii.ply
  {
    printf 'ply\nformat binary_little_endian 1.0\n%s\n' "$head"
    printf '\xcd\xcc\xcc\x3d\xcd\xcc\x4c\xbe\x00\x00\x80\x3e\xff\x00\x07'
    printf '\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x80\x3e\x01\x02\x03'
  } >corpus/ply/binary.ply
  cat >corpus/view_json/view0.json <<'EOF'
{
  "viewpoint": 0,
  "intrinsics": {
    "width": 640,
    "height": 480,
    "intrinsic_matrix": [615.0, 0.0, 0.0, 0.0, 615.0, 0.0, 320.0, 240.0, 1.0],
    "distortion_model": "none",
    "distortion_coeffs": [0.0, 0.0, 0.0, 0.0, 0.0]
  },
  "depth_scale": 0.001,
  "camera_pose": {
    "translation": [0.35, 0.0, 0.9],
    "rotation_xyzw": [0.5, -0.5, 0.5, -0.5]
  }
}
EOF
  cat >corpus/labels_csv/labels.csv <<'EOF'
pepper_id,variety,class,mature,coloured_fraction,split,repetition
1,red,2,false,0.25,train,
2,yellow,4,true,0.95,validation,
3,red,3,true,0.6,repeatability,1
EOF
}

seed
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(sed -n 's/^name = "\([a-z_]*\)"$/\1/p' Cargo.toml | grep -v '^pepper-agent-fuzz$')
fi

if cargo +nightly fuzz --version >/dev/null 2>&1; then
  for target in "${targets[@]}"; do
    echo "== fuzzing $target for ${secs}s (cargo fuzz)"
    cargo +nightly fuzz run "$target" "corpus/$target" -- -max_total_time="$secs" -max_len=65536
  done
  exit 0
fi

host="$(rustc +nightly -vV | sed -n 's/^host: //p')"
export RUSTFLAGS="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing -Cdebug-assertions -Coverflow-checks"
# --target keeps the flags off build scripts and proc macros.
cargo +nightly build --release --bins --target "$host"
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
for target in "${targets[@]}"; do
  echo "== fuzzing $target for ${secs}s"
  mkdir -p "corpus/$target" "artifacts/$target"
  if ! "target/$host/release/$target" "corpus/$target" -max_total_time="$secs" -max_len=65536 \
    -artifact_prefix="artifacts/$target/" >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "fuzz.sh: $target crashed; its input is in fuzz/artifacts/$target/" >&2
    exit 1
  fi
  grep -E '^Done [0-9]+ runs' "$log" || tail -n 2 "$log"
done
