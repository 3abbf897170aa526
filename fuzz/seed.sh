#!/usr/bin/env bash
# Builds the seed corpora of every fuzz target from the repository's real
# data: packets cut out of the checked-in and shared captures, the demo
# camera recordings and JPEGs, the rig files, and small hand-written
# calibration files. Seeds land in fuzz/corpus/<target>/ (git-ignored);
# running it again adds nothing new.
#
#   fuzz/seed.sh            # from the repository root or from fuzz/
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
shared=$root/../shared/data/velodyne
out=$root/fuzz/corpus
mkdir -p "$out"

python3 - "$root" "$shared" "$out" <<'PY'
import glob, hashlib, os, struct, sys

root, shared, out = sys.argv[1:4]

def put(target, data):
    d = os.path.join(out, target)
    os.makedirs(d, exist_ok=True)
    name = hashlib.sha1(data).hexdigest()
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)

def records(path):
    """(header, [(record header, frame)]) of a classic pcap file."""
    b = open(path, "rb").read()
    magic = b[:4]
    end = "<" if magic in (b"\xd4\xc3\xb2\xa1", b"\x4d\x3c\xb2\xa1") else ">"
    recs, pos = [], 24
    while pos + 16 <= len(b):
        incl = struct.unpack(end + "I", b[pos + 8:pos + 12])[0]
        recs.append((b[pos:pos + 16], b[pos + 16:pos + 16 + incl]))
        pos += 16 + incl
    return b[:24], recs, end

def udp_payload(frame):
    # Ethernet II, IPv4, UDP: what Velodyne captures hold.
    if len(frame) < 42 or frame[12:14] != b"\x08\x00":
        return None, None
    ihl = (frame[14] & 0x0F) * 4
    udp = 14 + ihl
    port = struct.unpack(">H", frame[udp + 2:udp + 4])[0]
    return port, frame[udp + 8:]

captures = sorted(glob.glob(os.path.join(shared, "*.pcap"))) + [
    os.path.join(root, "fixtures/vlp16_sample.pcap"),
    os.path.join(root, "fixtures/demo/lidar.pcap"),
]
sentences = set()
for cap in captures:
    if not os.path.exists(cap):
        print(f"seed.sh: {cap} missing, skipped", file=sys.stderr)
        continue
    header, recs, end = records(cap)
    data = [p for port, p in map(lambda r: udp_payload(r[1]), recs) if p and len(p) == 1206]
    pos = [p for port, p in map(lambda r: udp_payload(r[1]), recs) if p and len(p) == 512]
    # Packets spread over the capture; the selector byte picks the decoder
    # (0 = by product id, 1..5 = forced model, 6 = mismatched calibration).
    for i, p in enumerate(data[:: max(1, len(data) // 24)]):
        put("velodyne_decode", bytes([i % 7]) + p)
    for i, p in enumerate(pos[:: max(1, len(pos) // 8)]):
        put("velodyne_position", b"\x00" + p)
        s = p[0xCE:].split(b"\r\n")[0]
        if s and s[0] != 0:
            sentences.add(s + b"\r\n")
    # Short captures (a few records) keep executions fast; the fuzzer
    # splices them into longer ones. One seed per chunk size class.
    for n, sel in ((3, 0), (6, 7), (12, 63)):
        small = header + b"".join(h + f for h, f in recs[:n])
        put("pcap_reader", bytes([sel]) + small)
    # The same packets as pcapng: section header, interface description,
    # enhanced packet blocks.
    def block(t, body):
        body += b"\0" * (-len(body) % 4)
        n = 12 + len(body)
        return struct.pack("<II", t, n) + body + struct.pack("<I", n)
    shb = block(0x0A0D0D0A, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1))
    idb = block(1, struct.pack("<HHI", 1, 0, 65535))
    epbs = b""
    for h, f in recs[:4]:
        sec, usec = struct.unpack(end + "II", h[:8])
        ts = sec * 1_000_000 + usec
        epbs += block(6, struct.pack("<IIIII", 0, ts >> 32, ts & 0xFFFFFFFF, len(f), len(f)) + f)
    put("pcap_reader", b"\x05" + shb + idb + epbs)

for s in sorted(sentences)[:16]:
    put("velodyne_nmea", b"\x00" + s)
for s in (b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n",
          b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"):
    put("velodyne_nmea", b"\x00" + s)
    put("velodyne_nmea", b"\x01" + s)

for d in sorted(glob.glob(os.path.join(root, "fixtures/demo/cameras/*"))):
    index = open(os.path.join(d, "frames.csv"), "rb").read().splitlines(keepends=True)
    put("camera_recording", b"".join(index[:12]))
    for jpg in sorted(glob.glob(os.path.join(d, "*.jpg")))[:2]:
        put("camera_jpeg", open(jpg, "rb").read())

for toml in sorted(glob.glob(os.path.join(root, "config/**/*.toml"), recursive=True)) + [
        os.path.join(root, "fixtures/demo/rig.toml")]:
    text = open(toml, "rb").read()
    if b"[[cameras]]" in text or b"[lidar]" in text:
        put("rig_toml", text)

for toml in sorted(glob.glob(os.path.join(root, "config/*.toml"))):
    text = open(toml, "rb").read()
    if b"[[cameras]]" not in text:
        put("daemon_config", text)

put("rig_camera_info", b"""image_width: 640
image_height: 480
camera_name: front
camera_matrix:
  rows: 3
  cols: 3
  data: [520.5, 0, 320.25, 0, 521.0, 240.75, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.28, 0.07, 0.0005, -0.0002, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [520.5, 0, 320.25, 0, 0, 521.0, 240.75, 0, 0, 0, 1, 0]
""")
put("rig_opencv_yaml", b"""%YAML:1.0
---
image_width: 640
image_height: 480
camera_name: "front"
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 520.5, 0., 320.25, 0., 521., 240.75, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.28, 0.07, 5.0e-04, -2.0e-04,
       0. ]
avg_reprojection_error: 0.21
""")

# VLP-16 in the ROS velodyne_pointcloud format (elevations -15..15 degrees,
# interleaved as the sensor fires them).
import math
lines = ["lasers:"]
for i in range(16):
    el = [-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15][i]
    lines.append(f"- {{laser_id: {i}, rot_correction: 0.0, vert_correction: {math.radians(el):.10f}, "
                 f"dist_correction: 0.0, vert_offset_correction: {0.0117 if el < 0 else -0.0117}, "
                 f"horiz_offset_correction: 0.0}}")
lines += ["num_lasers: 16", "distance_resolution: 0.002", ""]
put("velodyne_calibration", "\n".join(lines).encode())

# ROS 2 CDR messages as rosbags serializes them (crates/ros2-msgs' fixtures),
# behind the selector byte of each decoder (0 image, 1 scan, 2 odometry).
fixtures = os.path.join(root, "crates", "ros2-msgs", "tests", "fixtures")
for sel, name in [(0, "compressed_image"), (1, "velodyne_scan"), (2, "odometry")]:
    p = os.path.join(fixtures, name + ".cdr")
    if os.path.exists(p):
        b = open(p, "rb").read()
        put("ros2_cdr", bytes([sel]) + b)
        put("ros2_cdr", bytes([sel]) + b[: len(b) // 2])
PY

for t in "$out"/*/; do
    printf '%-22s %3d seeds\n' "$(basename "$t")" "$(ls "$t" | wc -l)"
done
