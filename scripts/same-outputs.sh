#!/usr/bin/env bash
# Checks that two builds of the programs give the same results on the simulated
# board: the outputs a refactor must not change (issue 21). Each build is a
# folder holding `pepper-sim`, `pepper-train` and `pepper-agent`
# (target/release of a checkout). For each build it writes, under OUT/<a|b>/:
#   ds/                 pepper-sim dataset --seed SEED (both varieties; lab, or --scene)
#   features.csv        pepper-train features
#   red.pcm yellow.pcm  pepper-train train (model bytes)
#   offline-*.jsonl     pepper-agent offline with each model
#   eval.json           pepper-train evaluate on the features CSV (both varieties)
#   iou.txt             pepper-sim iou (without its wall time)
# then compares them: byte for byte, the evaluation JSON except its wall times
# (scripts/same-evaluation.py). Exit status 1 on any difference.
#
# Usage: scripts/same-outputs.sh BUILD_A BUILD_B OUT [SEED]
# OUT must not exist (nothing is overwritten); about 6 CPU-minutes. With
# REUSE_A=DIR (the OUT/a of an earlier run with the same SEED and BUILD_A),
# build A's outputs are read from there instead of made again.
set -euo pipefail
if [ $# -lt 3 ] || [ $# -gt 4 ]; then
  sed -n '2,19p' "$0" >&2
  exit 2
fi
a="$(cd "$1" && pwd)"
b="$(cd "$2" && pwd)"
out="$3"
seed="${4:-1}"
if [ -e "$out" ]; then
  echo "$out exists: give a new folder" >&2
  exit 2
fi
repo="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$out"
out="$(cd "$out" && pwd)"

outputs() {
  local bin="$1" dir="$2"
  mkdir -p "$dir"
  "$bin/pepper-sim" dataset --out "$dir/ds" --seed "$seed" --variety both >/dev/null 2>&1
  "$bin/pepper-train" features --dataset "$dir/ds" --csv "$dir/features.csv" --no-feature-cache 2>/dev/null
  for v in red yellow; do
    "$bin/pepper-train" train --features "$dir/features.csv" --variety "$v" --out "$dir/$v.pcm" >/dev/null 2>&1
    "$bin/pepper-agent" offline --board "$repo/boards/sim.toml" --model "$dir/$v.pcm" \
      --dataset "$dir/ds" >"$dir/offline-$v.jsonl" 2>/dev/null
  done
  "$bin/pepper-train" evaluate --features "$dir/features.csv" --json "$dir/eval.json" >/dev/null 2>&1
  # The IoU line ends with its wall time, "(12.3 s)": drop it.
  "$bin/pepper-sim" iou --seed "$seed" 2>/dev/null | sed -E 's/ \([0-9.]+ s\)$//' >"$dir/iou.txt"
}

if [ -n "${REUSE_A:-}" ]; then
  ln -s "$(cd "$REUSE_A" && pwd)" "$out/a"
else
  outputs "$a" "$out/a"
fi
outputs "$b" "$out/b"
status=0
if diff -r -q "$out/a/ds" "$out/b/ds" >/dev/null; then
  echo "same: dataset ($(find "$out/a/ds" -type f | wc -l) files)"
else
  echo "DIFFERENT: dataset"; status=1
fi
for f in features.csv red.pcm yellow.pcm offline-red.jsonl offline-yellow.jsonl iou.txt; do
  if cmp -s "$out/a/$f" "$out/b/$f"; then
    echo "same: $f ($(wc -c <"$out/a/$f") bytes)"
  else
    echo "DIFFERENT: $f"; status=1
  fi
done
if python3 "$repo/scripts/same-evaluation.py" "$out/a/eval.json" "$out/b/eval.json"; then
  echo "same: eval.json (wall times aside)"
else
  status=1
fi
exit $status
