#!/usr/bin/env python3
"""Write RealSense recordings (`view<i>.bag`) from the pinned per-view files.

For each requested view of a shot folder (see DATASET_VIEW_FORMAT.md) it reads
`view<i>_color.png` (8-bit RGB), `view<i>_depth.png` (16-bit grey, depth units) and
`view<i>.json` (intrinsics, depth_scale), builds a pyrealsense2 `software_device` with a
depth sensor (z16, the depth units as its read-only option) and a colour sensor (rgb8),
both with the JSON's intrinsics and identity depth-to-colour extrinsics (the depth PNG is
already aligned to colour), and records `--frames` identical frame pairs with
`rs.recorder` into `<out>/view<i>.bag` (ROS1 bag: librealsense 2.56.5 writes .bag).
With `--vary` the pairs differ: frame k (from 0) adds k to every non-zero depth value
and to every colour byte (mod 256), so a reader can tell which pair it got.

Frame k of both streams has frame number k + 1 and the timestamp
`t0 + k * 1000 / fps` milliseconds (hardware clock domain). The frames are also fed
1/fps apart in wall time, because real-time playback (librealsense's default, in force
until a reader switches the playback device to non-real-time) paces frames by their
recorded arrival times: fed back to back, a reader would see only the last pair. After
the first pair the feed pauses `--lead-in-s` (default LEAD_IN_S), so that a reader that
switches playback to non-real-time only once it holds a frame (as pyrealsense2 users do)
has time to before the second pair arrives. The agent needs no pause: it switches before
the pipeline starts (agent/src/realsense/playback.rs); its determinism test records
with `--lead-in-s 0`.

Needs python 3.11 with pyrealsense2==2.56.5.9235, numpy and pypng; run it through
`scripts/make-recording.sh`, which sets that venv up.

Usage: make_recording.py SHOT_DIR [--views 0 1 ...] [--out DIR] [--frames N] [--fps F]
       [--t0-ms T] [--lead-in-s S] [--vary] [--depth-only]
"""

import argparse
import json
import os
import sys
import time

import numpy as np
import png
import pyrealsense2 as rs

DISTORTION = {
    "none": rs.distortion.none,
    "modified_brown_conrady": rs.distortion.modified_brown_conrady,
    "inverse_brown_conrady": rs.distortion.inverse_brown_conrady,
    "brown_conrady": rs.distortion.brown_conrady,
}


# Wall-time pause after the first frame pair (see the module doc).
LEAD_IN_S = 0.25


class InputError(Exception):
    """A view file is missing or malformed; the message names it."""


def read_png(path, want_planes, want_depth):
    """Returns an HxWxplanes numpy array of the PNG at `path`, checking its format."""
    if not os.path.isfile(path):
        raise InputError(f"{path}: file not found")
    try:
        width, height, rows, info = png.Reader(filename=path).asDirect()
        data = np.vstack([np.asarray(r) for r in rows])
    except Exception as e:  # pypng raises several kinds; name the file
        raise InputError(f"{path}: not a readable PNG ({e})") from e
    planes, depth = info["planes"], info["bitdepth"]
    if planes != want_planes or depth != want_depth:
        raise InputError(
            f"{path}: expected {want_planes} plane(s) of {want_depth} bits, "
            f"found {planes} plane(s) of {depth} bits"
        )
    return data.reshape(height, width, planes)


def read_view_json(path):
    """Returns (width, height, fx, fy, ppx, ppy, model, coeffs, depth_scale)."""
    if not os.path.isfile(path):
        raise InputError(f"{path}: file not found")
    try:
        with open(path) as f:
            j = json.load(f)
        k = j["intrinsics"]
        width, height = int(k["width"]), int(k["height"])
        m = [float(x) for x in k["intrinsic_matrix"]]
        if len(m) != 9:
            raise InputError(f"{path}: intrinsics.intrinsic_matrix has {len(m)} entries, not 9")
        # Column-major 3x3 (Open3D): fx, 0, 0, 0, fy, 0, cx, cy, 1.
        fx, fy, ppx, ppy = m[0], m[4], m[6], m[7]
        model_name = k.get("distortion_model", "none")
        if model_name not in DISTORTION:
            raise InputError(f"{path}: intrinsics.distortion_model {model_name!r} is not one of "
                             f"{sorted(DISTORTION)}")
        coeffs = [float(x) for x in k.get("distortion_coeffs", [0, 0, 0, 0, 0])]
        if len(coeffs) != 5:
            raise InputError(f"{path}: intrinsics.distortion_coeffs has {len(coeffs)} entries, not 5")
        depth_scale = float(j["depth_scale"])
    except InputError:
        raise
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as e:
        raise InputError(f"{path}: bad view JSON ({type(e).__name__}: {e})") from e
    if width <= 0 or height <= 0 or fx <= 0 or fy <= 0 or not depth_scale > 0:
        raise InputError(f"{path}: width, height, fx, fy and depth_scale must be positive")
    return width, height, fx, fy, ppx, ppy, DISTORTION[model_name], coeffs, depth_scale


def intrinsics(width, height, fx, fy, ppx, ppy, model, coeffs):
    k = rs.intrinsics()
    k.width, k.height = width, height
    k.fx, k.fy, k.ppx, k.ppy = fx, fy, ppx, ppy
    k.model = model
    k.coeffs = coeffs
    return k


def video_stream(kind, uid, fmt, bpp, k, fps):
    s = rs.video_stream()
    s.type, s.index, s.uid = kind, 0, uid
    s.width, s.height, s.fps = k.width, k.height, fps
    s.bpp, s.fmt = bpp, fmt
    s.intrinsics = k
    return s


def frame_pixels(depth, color, k):
    """Depth and colour bytes of frame k (0-based) of a `--vary` recording: every
    non-zero depth value plus k, every colour byte plus k (mod 256)."""
    d = np.where(depth > 0, np.minimum(depth.astype(np.uint32) + k, 65535), 0).astype("<u2")
    c = None if color is None else ((color.astype(np.uint16) + k) % 256).astype(np.uint8)
    return d, c


def record_view(shot_dir, view, out_dir, frames, fps, t0_ms, depth_only, vary=False,
                lead_in_s=LEAD_IN_S):
    base = os.path.join(shot_dir, f"view{view}")
    width, height, fx, fy, ppx, ppy, model, coeffs, scale = read_view_json(base + ".json")
    depth = read_png(base + "_depth.png", 1, 16).astype("<u2")
    color = None if depth_only else read_png(base + "_color.png", 3, 8).astype(np.uint8)
    for name, img in (("_depth.png", depth), ("_color.png", color)):
        if img is not None and img.shape[:2] != (height, width):
            raise InputError(f"{base}{name}: image is {img.shape[1]}x{img.shape[0]} but "
                             f"{base}.json says {width}x{height}")
    k = intrinsics(width, height, fx, fy, ppx, ppy, model, coeffs)

    dev = rs.software_device()
    dev.register_info(rs.camera_info.name, "pepper synthetic D435")
    dev.register_info(rs.camera_info.serial_number, f"sim{view:06d}")
    depth_sensor = dev.add_sensor("Stereo Module")
    depth_sensor.add_read_only_option(rs.option.depth_units, scale)
    depth_profile = depth_sensor.add_video_stream(
        video_stream(rs.stream.depth, 0, rs.format.z16, 2, k, fps))
    sensors = [(depth_sensor, depth_profile, 0, 2 * width, 2)]
    if color is not None:
        color_sensor = dev.add_sensor("RGB Camera")
        color_profile = color_sensor.add_video_stream(
            video_stream(rs.stream.color, 1, rs.format.rgb8, 3, k, fps))
        identity = rs.extrinsics()
        identity.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        identity.translation = [0.0, 0.0, 0.0]
        depth_profile.register_extrinsics_to(color_profile, identity)
        sensors.append((color_sensor, color_profile, 1, 3 * width, 3))

    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"view{view}.bag")
    recorder = rs.recorder(path, dev)
    # The recorder wraps the device's sensors: open and start them through it.
    rec_sensors = recorder.query_sensors()
    names = [s.get_info(rs.camera_info.name) for s in rec_sensors]
    delivered = []
    for sensor, profile, _, _, _ in sensors:
        rec = rec_sensors[names.index(sensor.get_info(rs.camera_info.name))]
        rec.open(profile)
        rec.start(lambda f: delivered.append(f.get_frame_number()))
    start = time.monotonic()
    same = [depth.tobytes(), None if color is None else color.tobytes()]
    for i in range(frames):
        pixels = [p.tobytes() if p is not None else None
                  for p in frame_pixels(depth, color, i)] if vary else same
        time.sleep(max(0.0, start + (lead_in_s if i else 0.0) + i / fps - time.monotonic()))
        for sensor, profile, which, stride, bpp in sensors:
            f = rs.software_video_frame()
            f.pixels = pixels[which]
            f.stride, f.bpp = stride, bpp
            f.timestamp = t0_ms + i * 1000.0 / fps
            f.domain = rs.timestamp_domain.hardware_clock
            f.frame_number = i + 1
            f.profile = profile.as_video_stream_profile()
            if sensor is depth_sensor:
                f.depth_units = scale
            sensor.on_video_frame(f)
    for sensor, _, _, _, _ in sensors:
        rec = rec_sensors[names.index(sensor.get_info(rs.camera_info.name))]
        rec.stop()
        rec.close()
    del rec_sensors, recorder
    want = frames * len(sensors)
    if len(delivered) != want:
        raise RuntimeError(f"{path}: recorded {len(delivered)} frames, expected {want}")
    return path


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("shot_dir", help="folder with view<i>_color.png, view<i>_depth.png, view<i>.json")
    p.add_argument("--views", type=int, nargs="+", help="view indices (default: every view<i>.json)")
    p.add_argument("--out", help="output folder (default: SHOT_DIR)")
    p.add_argument("--frames", type=int, default=5, help="frames per stream (default 5)")
    p.add_argument("--fps", type=int, default=30, help="stream rate (default 30)")
    p.add_argument("--t0-ms", type=float, default=1000.0, help="first timestamp, ms (default 1000)")
    p.add_argument("--lead-in-s", type=float, default=LEAD_IN_S,
                   help=f"wall-time pause after the first pair, s (default {LEAD_IN_S}; 0 paces "
                        "every frame 1/fps apart, as a camera does)")
    p.add_argument("--vary", action="store_true",
                   help="frame k (from 0) adds k to every non-zero depth value and to every "
                        "colour byte (mod 256), so a reader can tell the frames apart")
    p.add_argument("--depth-only", action="store_true",
                   help="record no colour stream (to test the reader's stream check)")
    a = p.parse_args(argv)
    views = a.views
    if views is None:
        views = sorted(int(n[4:-5]) for n in os.listdir(a.shot_dir)
                       if n.startswith("view") and n.endswith(".json") and n[4:-5].isdigit())
        if not views:
            print(f"make_recording: {a.shot_dir}: no view<i>.json", file=sys.stderr)
            return 2
    if a.frames < 1 or a.fps < 1:
        print("make_recording: --frames and --fps must be at least 1", file=sys.stderr)
        return 2
    if not 0.0 <= a.lead_in_s <= 10.0:
        print("make_recording: --lead-in-s must be from 0 to 10", file=sys.stderr)
        return 2
    try:
        for v in views:
            print(record_view(a.shot_dir, v, a.out or a.shot_dir, a.frames, a.fps, a.t0_ms,
                              a.depth_only, a.vary, a.lead_in_s))
    except InputError as e:
        print(f"make_recording: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
