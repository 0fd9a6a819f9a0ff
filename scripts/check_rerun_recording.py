#!/usr/bin/env python3
"""Reads a `pepper-agent offline --rerun` recording back with the Python
rerun-sdk (the version the agent's `rerun` crate is) and checks it against the
JSON lines the same run printed: per pepper on the `pepper` timeline, the
entity paths and row counts of every view used (pose, pinhole, colour, depth,
mask, the view's cloud), the merged cloud after each view, the five boxes with
their entropies and the chosen one, the certainty after each view, both sides
of eq. 1 and (learned policy) each step's candidate savings.

    check_rerun_recording.py agent RUN.rrd OFFLINE.jsonl
    check_rerun_recording.py run RUN.rrd DECISIONS.jsonl    (pepper-agent run's decision log)
    check_rerun_recording.py record RECORD.rrd SHOTS        (six views per recorded shot)
    check_rerun_recording.py evaluate EVAL.rrd PEPPERS METHODS

Exits 1 with one line per mismatch.
"""

import collections
import json
import math
import sys

from rerun.experimental import RrdReader

VIEWPOINTS = range(6)


def read(path):
    """{(entity, pepper): [row dict]} of every non-static row but clears, and
    {(entity, pepper): clears}."""
    rows = collections.defaultdict(list)
    clears = collections.Counter()
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        # log_time (a timestamp) is not needed and not convertible everywhere.
        names = [n for n in batch.schema.names if n != "log_time"]
        if "pepper" not in names:
            continue
        cols = {n: batch.column(n).to_pylist() for n in names}
        for i in range(batch.num_rows):
            row = {n: cols[n][i] for n in names}
            if row.get("Clear:is_recursive") is not None:
                clears[(chunk.entity_path, row["pepper"])] += 1
            else:
                rows[(chunk.entity_path, row["pepper"])].append(row)
    for v in rows.values():
        v.sort(key=lambda r: (r.get("view") or 0, r["rerun.controls.RowId"]))
    return rows, clears


class Checker:
    def __init__(self):
        self.errors = []

    def eq(self, what, got, want):
        if got != want:
            self.errors.append(f"{what}: got {got!r}, want {want!r}")

    def close(self, what, got, want, tol=1e-6):
        if got is None or not math.isclose(got, want, rel_tol=tol, abs_tol=tol):
            self.errors.append(f"{what}: got {got!r}, want {want!r}")

    def true(self, what, ok):
        if not ok:
            self.errors.append(what)


def scalar(row):
    return row["Scalars:scalars"][0]


def check_view(c, rows, p, j, tag):
    """One view's frame entities; returns the image size."""
    base = f"/world/view/{j}"
    for e in (base, f"{base}/image", f"{base}/image/rgb", f"{base}/image/depth",
              f"{base}/image/mask", f"/world/cloud/view/{j}"):
        c.eq(f"{tag}: rows of {e}", len(rows.get((e, p), [])), 1)
    rgb = rows.get((f"{base}/image/rgb", p))
    mask = rows.get((f"{base}/image/mask", p))
    depth = rows.get((f"{base}/image/depth", p))
    if not (rgb and mask and depth):
        return
    fmt = rgb[0]["Image:format"][0]
    w, h = fmt["width"], fmt["height"]
    c.eq(f"{tag}: view {j} colour bytes", len(rgb[0]["Image:buffer"][0]), w * h * 3)
    c.eq(f"{tag}: view {j} depth bytes", len(depth[0]["DepthImage:buffer"][0]), w * h * 2)
    m = mask[0]["SegmentationImage:buffer"][0]
    c.eq(f"{tag}: view {j} mask bytes", len(m), w * h)
    c.true(f"{tag}: view {j} mask has no pepper pixel", 255 in set(m))
    cloud = rows.get((f"/world/cloud/view/{j}", p))
    if cloud:
        c.true(f"{tag}: view {j} cloud is empty", len(cloud[0]["Points3D:positions"][0]) > 0)


def decision_log_lines(jsonl):
    """`run`'s decision log lines as `offline` prints them."""
    out = []
    for x in open(jsonl):
        if x.strip():
            d = json.loads(x)
            out.append({"pepper_id": d["pepper_id"], "viewpoints": d["views"],
                        "certainty": d["verdict"]["certainty"], "rule": d["rule"],
                        "chosen_box": d["chosen_box"], "entropies": d["entropies"],
                        "steps": d["steps"]})
    return out


def check_record(path, shots):
    rows, _ = read(path)
    c = Checker()
    c.eq("shots on the timeline", sorted({p for (_, p) in rows}), list(range(shots)))
    for p in range(shots):
        for j in VIEWPOINTS:
            check_view(c, rows, p, j, f"shot #{p}")
        c.eq(f"shot #{p}: log lines", len(rows.get(("/decision/log", p), [])), 6)
    return c, shots, rows


def check_agent(path, jsonl, lines=None):
    if lines is None:
        lines = [json.loads(x) for x in open(jsonl) if x.strip()]
    rows, clears = read(path)
    c = Checker()
    peppers = sorted({p for (_, p) in rows})
    c.eq("peppers on the timeline", peppers, list(range(len(lines))))
    seen = set()
    for p, line in enumerate(lines):
        tag = f"pepper {line['pepper_id']} (#{p})"
        views = line["viewpoints"]
        ids = rows.get(("/pepper/id", p), [])
        c.eq(f"{tag}: /pepper/id", [scalar(r) for r in ids], [float(line["pepper_id"])])
        for j in VIEWPOINTS:
            if j in views:
                check_view(c, rows, p, j, tag)
            else:
                for e in (f"/world/view/{j}", f"/world/view/{j}/image/rgb", f"/world/cloud/view/{j}"):
                    c.eq(f"{tag}: rows of {e} (view not taken)", len(rows.get((e, p), [])), 0)
                # An earlier pepper's view j is cleared at this pepper's time.
                for e in (f"/world/view/{j}", f"/world/cloud/view/{j}"):
                    c.eq(f"{tag}: clears of {e}", clears[(e, p)], int(j in seen))
        seen |= set(views)
        merged = rows.get(("/world/cloud/merged", p), [])
        c.eq(f"{tag}: merged clouds", len(merged), len(views))
        if merged:
            c.true(f"{tag}: last merged cloud empty", len(merged[-1]["Points3D:positions"][0]) > 0)
        boxes = rows.get(("/world/view/0/boxes", p), [])
        c.eq(f"{tag}: box rows", len(boxes), 1)
        if boxes:
            labels = boxes[0]["Boxes3D:labels"]
            c.eq(f"{tag}: boxes", len(labels), 5)
            chosen = [x for x in labels if x.endswith("(chosen)")]
            c.eq(f"{tag}: chosen box", [x.split(":")[0] for x in chosen], [f"box {line['chosen_box']}"])
            for x in labels:
                i = int(x.split(":")[0].split()[1])
                h = float(x.split("H=")[1].split()[0])
                c.close(f"{tag}: box {i} entropy", h, line["entropies"][i - 1], 1e-3)
        cert = rows.get(("/decision/certainty", p), [])
        c.eq(f"{tag}: certainties", len(cert), len(views))
        if cert:
            c.close(f"{tag}: final certainty", scalar(cert[-1]), line["certainty"])
        for side in ("expected_gain", "move_cost"):
            r = rows.get((f"/decision/eq1/{side}", p), [])
            c.eq(f"{tag}: eq. 1 {side} rows", len(r), 1)
            if r:
                c.close(f"{tag}: eq. 1 {side}", scalar(r[0]), line["rule"][side])
        ch = rows.get(("/decision/chosen_viewpoint", p), [])
        c.eq(f"{tag}: chosen viewpoint", [scalar(r) for r in ch], [float(line["chosen_box"])])
        c.eq(f"{tag}: decision lines", len(rows.get(("/decision/log", p), [])), len(views))
        want = collections.defaultdict(list)
        for step in line["steps"]:
            for cand in step["candidates"]:
                want[cand["id"]].append(cand["saving"])
        for j in range(1, 6):
            got = [scalar(r) for r in rows.get((f"/decision/policy/saving/{j}", p), [])]
            c.eq(f"{tag}: savings of view {j} (count)", len(got), len(want[j]))
            for g, w in zip(got, want[j]):
                c.close(f"{tag}: saving of view {j}", g, w)
        c.eq(f"{tag}: policy P(mature) rows", len(rows.get(("/decision/policy/p_mature", p), [])),
             len(line["steps"]))
    return c, len(lines), rows


def check_evaluate(path, peppers, methods):
    rows, _ = read(path)
    c = Checker()
    got = sorted({p for (_, p) in rows})
    c.eq("peppers on the timeline", got, list(range(peppers)))
    for p in range(peppers):
        tag = f"pepper #{p}"
        for j in VIEWPOINTS:
            check_view(c, rows, p, j, tag)
        c.eq(f"{tag}: truth rows", len(rows.get(("/evaluate/truth/mature", p), [])), 1)
        truth = rows.get(("/evaluate/truth/mature", p), [{}])[0].get("Scalars:scalars", [None])[0]
        for m in methods:
            mat = rows.get((f"/evaluate/{m}/mature", p), [])
            cor = rows.get((f"/evaluate/{m}/correct", p), [])
            c.eq(f"{tag}: {m} rows", (len(mat), len(cor)), (1, 1))
            if mat and cor:
                c.eq(f"{tag}: {m} correct", scalar(cor[0]), float(scalar(mat[0]) == truth))
        c.eq(f"{tag}: log lines", len(rows.get(("/decision/log", p), [])), 1 + len(methods))
    return c, peppers, rows


def main(argv):
    if len(argv) == 4 and argv[1] == "agent":
        c, n, rows = check_agent(argv[2], argv[3])
    elif len(argv) == 4 and argv[1] == "run":
        c, n, rows = check_agent(argv[2], None, decision_log_lines(argv[3]))
    elif len(argv) == 4 and argv[1] == "record":
        c, n, rows = check_record(argv[2], int(argv[3]))
    elif len(argv) == 5 and argv[1] == "evaluate":
        c, n, rows = check_evaluate(argv[2], int(argv[3]), argv[4].split(","))
    else:
        print(__doc__, file=sys.stderr)
        return 2
    for e in c.errors:
        print(f"{argv[2]}: {e}", file=sys.stderr)
    if c.errors:
        return 1
    entities = sorted({e for (e, _) in rows})
    print(f"{argv[2]}: {n} peppers, {len(entities)} entities, "
          f"{sum(len(v) for v in rows.values())} rows: all as expected")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
