#!/usr/bin/env bash
# Renders a visual-log recording (`--rerun FILE.rrd`) with the native Rerun
# viewer under Xvfb and Mesa's software renderer (llvmpipe, Vulkan), and saves
# a PNG: the viewer's own `--screenshot-to` (a grab of the X window stays
# black: the Vulkan swapchain is not presented into Xvfb). The layout: the 3D
# base frame (poses, clouds, boxes), the first and last view's colour frame
# with its mask, the decision log and the scalars; the time cursor follows the
# end, i.e. shows the last pepper.
#   scripts/rerun-screenshot.sh RUN.rrd OUT.png [PYTHON]
# PYTHON: a python with rerun-sdk of the crate's version (default: a venv made
# under $TMPDIR). Needs xvfb and mesa-vulkan-drivers (apt).
set -euo pipefail
[ $# -ge 2 ] || { sed -n '2,11p' "$0" >&2; exit 2; }
rrd=$1 out=$2 py=${3:-}
cd "$(dirname "$0")/.."
version=$(awk '/^name = "rerun"$/ { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)
work=$(mktemp -d)
xvfb_pid=
cleanup() { [ -n "$xvfb_pid" ] && kill "$xvfb_pid" 2>/dev/null; rm -rf "$work"; }
trap cleanup EXIT
if [ -z "$py" ]; then
  python3 -m venv "$work/venv"
  py="$work/venv/bin/python"
  "$py" -m pip install -q --disable-pip-version-check "rerun-sdk==$version"
fi
viewer=$("$py" -c 'import rerun_cli, os; print(os.path.join(os.path.dirname(rerun_cli.__file__), "rerun"))')

# The blueprint: which views, and the last pepper's extra view if it had one.
"$py" - "$rrd" "$work/layout.rbl" <<'EOF'
import sys
import rerun as rr
import rerun.blueprint as rrb
from rerun.experimental import RrdReader

rrd, out = sys.argv[1], sys.argv[2]
app, last, views = None, -1, {}
for store in RrdReader(rrd).recordings():
    app = store.application_id if hasattr(store, "application_id") else None
for chunk in RrdReader(rrd).stream():
    e = chunk.entity_path
    if chunk.is_static or not e.endswith("/image/rgb"):
        continue
    b = chunk.to_record_batch()
    for p in b.column("pepper").to_pylist():
        views.setdefault(p, set()).add(int(e.split("/")[3]))
        last = max(last, p)
extra = sorted(views.get(last, {0}) - {0})
second = f"world/view/{extra[-1]}/image" if extra else "world/view/0/image"
# Colour and mask only (the depth image would be drawn over them).
pictures = ["+ $origin/**", "- $origin/depth"]
bp = rrb.Blueprint(
    rrb.Horizontal(
        # Without the depth images' back-projection (walls and background).
        rrb.Spatial3DView(origin="world", name="base frame: poses, clouds, boxes",
                          contents=["+ $origin/**"] + [f"- $origin/view/{j}/image/depth" for j in range(6)]),
        rrb.Vertical(
            rrb.Spatial2DView(origin="world/view/0/image", name="view 0 + mask", contents=pictures),
            rrb.Spatial2DView(origin=second, name=second.split("/image")[0].replace("world/", "") + " + mask",
                              contents=pictures),
        ),
        rrb.Vertical(
            rrb.TextLogView(origin="decision/log", name="decisions"),
            rrb.TimeSeriesView(origin="decision", name="certainty, eq. 1, savings",
                               contents=["+ $origin/**", "- $origin/chosen_viewpoint"]),
        ),
        column_shares=[2, 1, 1],
    ),
    rrb.TimePanel(timeline="pepper", play_state="following"),
    collapse_panels=True,
)
bp.save(app or "pepper-agent", out)
print(f"{rrd}: last pepper #{last}, views {sorted(views.get(last, []))}")
EOF

display=:$((50 + RANDOM % 40))
Xvfb "$display" -screen 0 1920x1080x24 >/dev/null 2>&1 &
xvfb_pid=$!
sleep 2
# The pointer in a corner: no hover tooltip in the picture.
command -v xdotool >/dev/null && DISPLAY=$display xdotool mousemove 1919 1079 || true
mkdir -m 700 "$work/xdg"
DISPLAY=$display XDG_RUNTIME_DIR=$work/xdg RERUN_ANALYTICS=0 timeout 180 "$viewer" \
  --port $((20000 + RANDOM % 20000)) --window-size 1920x1080 --screenshot-to "$out" \
  "$rrd" "$work/layout.rbl" >"$work/viewer.log" 2>&1 || true
[ -s "$out" ] || { echo "rerun-screenshot: no screenshot; viewer log:" >&2; tail -20 "$work/viewer.log" >&2; exit 1; }
echo "rerun-screenshot: $out"
