"""Independent check of the time and depth records of a HydraView MCAP
recording: read with the `mcap` package (metadata records, CRCs) and
`rosbags` (its own CDR deserializer, driven by the schemas in the file).

usage: check.py FILE.mcap [--probes PROBES.json]

PROBES.json: a list of {"camera": NAME, "frame_time_ns": MONO, "pixels":
[[index, value], ...]}: what a HydraView subscriber saw in the fused
frame's depth layer (0 = no point). Each is looked up among the
`<ns>/fused/<camera>/depth` messages by its stamp (the frame's monotonic
time mapped with the recording's `realtime_minus_monotonic_ns`).

Prints one JSON line: the metadata's time records, the stamps of every
`points` message, the depth figures. Exits non-zero on a failed check.
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader


def fail(msg):
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--probes")
    a = ap.parse_args()

    # 1. mcap: the metadata records, in file order.
    hydraview, gps = [], []
    with open(a.file, "rb") as f:
        reader = make_reader(f)
        for m in reader.iter_metadata():
            if m.name == "hydraview":
                hydraview.append(dict(m.metadata))
            elif m.name == "hydraview.gps":
                gps.append(dict(m.metadata))
    if not hydraview:
        fail("no hydraview metadata record")
    for h in hydraview:
        for key in ("realtime_minus_monotonic_ns", "time_source", "time_source_wanted"):
            if key not in h:
                fail(f"hydraview metadata without {key}: {sorted(h)}")
    offset = int(hydraview[-1]["realtime_minus_monotonic_ns"])

    # 2. rosbags: every points stamp; the depth images and camera_info sizes.
    points, info, depth = [], {}, {}
    with AnyReader([Path(a.file)]) as bag:
        for conn, _t, raw in bag.messages():
            topic = conn.topic
            if topic.endswith("/points"):
                msg = bag.deserialize(raw, conn.msgtype)
                points.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            elif topic.endswith("/camera_info"):
                msg = bag.deserialize(raw, conn.msgtype)
                info[topic.split("/")[-2]] = (msg.width, msg.height)
            elif topic.endswith("/depth"):
                if conn.msgtype != "sensor_msgs/msg/Image":
                    fail(f"{topic} is {conn.msgtype}")
                msg = bag.deserialize(raw, conn.msgtype)
                if msg.encoding != "32FC1" or msg.is_bigendian != 0 or msg.step != 4 * msg.width:
                    fail(f"{topic}: encoding {msg.encoding} step {msg.step} width {msg.width}")
                camera = topic.split("/")[-2]
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                values = np.frombuffer(bytes(msg.data), dtype="<f4")
                if values.size != msg.width * msg.height:
                    fail(f"{topic}: {values.size} values for {msg.width}x{msg.height}")
                if msg.header.frame_id != camera:
                    fail(f"{topic}: frame_id {msg.header.frame_id}")
                depth[(camera, stamp)] = (msg.width, msg.height, values)
    for (camera, _), (w, h, _) in depth.items():
        if info.get(camera) != (w, h):
            fail(f"depth of {camera} is {w}x{h}, camera_info says {info.get(camera)}")

    matched = unmatched = pixels = 0
    if a.probes:
        for p in json.loads(Path(a.probes).read_text()):
            stamp = p["frame_time_ns"] + offset
            found = depth.get((p["camera"], stamp))
            if found is None:
                unmatched += 1
                continue
            matched += 1
            values = found[2]
            for index, want in p["pixels"]:
                got = float(values[index])
                if want == 0.0:
                    if not math.isnan(got):
                        fail(f"{p['camera']} pixel {index}: no point in the layer, {got} recorded")
                elif got != want:
                    fail(f"{p['camera']} pixel {index}: layer {want}, recorded {got}")
                pixels += 1

    print(
        json.dumps(
            {
                "hydraview": hydraview,
                "gps": gps,
                "points_stamps": points,
                "depth_messages": len(depth),
                "probes_matched": matched,
                "probes_unmatched": unmatched,
                "pixels_checked": pixels,
            }
        )
    )


main()
