#!/usr/bin/env bash
# The main job on the simulated board, from a fresh machine: build the agent,
# make a synthetic pepper view as a PLY cloud, filter it and print its features,
# box entropies and the next-best viewpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-out}"
mkdir -p "$out"
cargo build --release -p pepper-agent
agent="${CARGO_TARGET_DIR:-target}/release/pepper-agent"
python3 - "$out/view0.ply" <<'PY'
import math, sys
# A lobed pepper seen from the front at 25 cm: red on the right, green on the left.
pts = []
for i in range(-45, 46):
    for j in range(-50, 51):
        x, y = i * 0.001, j * 0.001
        r2 = 0.045 ** 2 - x * x - (y * 0.9) ** 2
        if r2 <= 0:
            continue
        lobes = 1 + 0.05 * math.cos(3 * math.atan2(y, x))
        z = 0.25 - math.sqrt(r2) * lobes
        red = x > 0.01 * math.sin(40 * y)
        pts.append((x, y, z, *((190, 30, 25) if red else (60, 140, 40))))
with open(sys.argv[1], "w") as f:
    f.write("ply\nformat ascii 1.0\nelement vertex %d\n" % len(pts))
    f.write("property float x\nproperty float y\nproperty float z\n")
    f.write("property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    for p in pts:
        f.write("%.6f %.6f %.6f %d %d %d\n" % p)
PY
"$agent" cloud --in "$out/view0.ply" --out "$out/view0_filtered.ply"
"$agent" features --in "$out/view0.ply"
