#!/usr/bin/env python3
"""Read HydraView's fused 360° frames from Python, zero-copy, into NumPy.

    pip install iceoryx2==0.10.0 numpy
    python3 examples/python_subscriber.py --count 10

The header layout mirrors `hydraview_wire::header` (crates/wire/src/header.rs; see
docs/wire-format.md); its iceoryx2 type name must match the Rust one or the
service will not open. Each layer becomes a NumPy array that points into
the shared-memory sample: drop the arrays before the next receive.
"""

import argparse
import ctypes
import sys
import time

import iceoryx2 as iox2
import numpy as np

WIRE_MAGIC = int.from_bytes(b"HVW1", "little")
WIRE_VERSION = 1
MAX_CAMERAS = 8
MAX_LAYERS = 8
SAMPLE_SENT_EVENT = 1

# Layer kinds and their (NumPy dtype, channels); the discriminants are wire format.
LAYER_KINDS = {
    0: ("rgb", np.uint8, 3),
    1: ("depth", np.float32, 1),
    2: ("intensity", np.uint8, 1),
    3: ("ring", np.uint8, 1),
    4: ("time_offset", np.int32, 1),
}
ELEMENT_TYPES = {0: np.uint8, 1: np.float32, 2: np.int32}
STATUS = {0: "F", 1: "L", 2: "M"}


class WireLayer(ctypes.Structure):
    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("element", ctypes.c_uint32),
        ("channels", ctypes.c_uint32),
        ("row_stride", ctypes.c_uint32),
        ("offset", ctypes.c_uint64),
        ("len", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "hydraview::WireLayer"


class CameraEntry(ctypes.Structure):
    _fields_ = [
        ("status", ctypes.c_uint32),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("layer_count", ctypes.c_uint32),
        ("frame_seq", ctypes.c_uint64),
        ("frame_time_ns", ctypes.c_uint64),
        ("target_ns", ctypes.c_uint64),
        ("gap_ns", ctypes.c_int64),
        ("threshold_ns", ctypes.c_uint64),
        ("offset", ctypes.c_uint64),
        ("len", ctypes.c_uint64),
        ("layers", WireLayer * MAX_LAYERS),
    ]

    @staticmethod
    def type_name() -> str:
        return "hydraview::CameraEntry"


class WireCameraModel(ctypes.Structure):
    """Lens model of a camera's layers: 0 unknown, 1 distorted (K + D of the
    rig), 2 rectified (pinhole K', distortion zero)."""

    _fields_ = [
        ("model", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("fx", ctypes.c_double),
        ("fy", ctypes.c_double),
        ("cx", ctypes.c_double),
        ("cy", ctypes.c_double),
        ("distortion", ctypes.c_double * 5),
    ]

    @staticmethod
    def type_name() -> str:
        return "hydraview::WireCameraModel"


MODELS = {0: "?", 1: "D", 2: "R"}


class FusedHeader(ctypes.Structure):
    _fields_ = [
        ("magic", ctypes.c_uint32),
        ("version", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("scan_seq", ctypes.c_uint64),
        ("scan_start_ns", ctypes.c_uint64),
        ("scan_end_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("payload_len", ctypes.c_uint64),
        ("camera_count", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("cameras", CameraEntry * MAX_CAMERAS),
        ("models", WireCameraModel * MAX_CAMERAS),
    ]

    @staticmethod
    def type_name() -> str:
        return "hydraview::FusedHeader"


assert ctypes.sizeof(WireLayer) == 32
assert ctypes.sizeof(CameraEntry) == 328
assert ctypes.sizeof(WireCameraModel) == 80
assert ctypes.sizeof(FusedHeader) == 3328


class FrameError(Exception):
    """A header that does not describe its payload."""


def camera_layers(cam: CameraEntry, payload: np.ndarray, index: int) -> dict:
    """The camera's layers as NumPy views of the payload, by kind name."""
    out = {}
    for slot in range(min(cam.layer_count, MAX_LAYERS)):
        l = cam.layers[slot]
        if l.kind not in LAYER_KINDS:
            raise FrameError(f"camera {index} slot {slot}: unknown layer kind {l.kind}")
        name, dtype, channels = LAYER_KINDS[l.kind]
        if ELEMENT_TYPES.get(l.element) is not dtype or l.channels != channels:
            raise FrameError(f"camera {index} {name}: element/channels mismatch")
        itemsize = np.dtype(dtype).itemsize
        if l.len != cam.width * cam.height * channels * itemsize:
            raise FrameError(f"camera {index} {name}: len {l.len} does not match the image")
        if l.offset + l.len > payload.size or l.offset % itemsize:
            raise FrameError(f"camera {index} {name}: outside or misaligned in the payload")
        raw = payload[l.offset : l.offset + l.len].view(dtype)
        shape = (cam.height, cam.width, channels) if channels > 1 else (cam.height, cam.width)
        out[name] = raw.reshape(shape)
    return out


def checksum(array: np.ndarray) -> int:
    """Same as hydraview_wire::layer_checksum: sum b_i*((i mod 65521)+1) mod 2^64."""
    b = np.ascontiguousarray(array).view(np.uint8).ravel().astype(np.uint64)
    weights = (np.arange(b.size, dtype=np.uint64) % np.uint64(65521)) + np.uint64(1)
    return int(np.sum(b * weights, dtype=np.uint64))


def describe(h: FusedHeader, cams: list, received_ns: int, sums: bool) -> str:
    latency = max(0, received_ns - h.scan_end_ns) / 1e6
    transport = max(0, received_ns - h.publish_ns) / 1e6
    parts = []
    for i in range(h.camera_count):
        c = h.cameras[i]
        s = STATUS.get(c.status, "?")
        parts.append(s if s == "M" else f"{s}:{c.gap_ns / 1e6:+.2f}")
    line = (
        f"seq={h.sequence} scan={h.scan_seq} latency_ms={latency:.3f} "
        f"transport_ms={transport:.3f} cams={','.join(parts)}"
    )
    models = []
    for i in range(h.camera_count):
        m = h.models[i]
        models.append(f"{MODELS.get(m.model, '?')}:{m.fx:.3f}:{m.cx:.3f}")
    line += " models=" + ",".join(models)
    if sums:
        entries = []
        for i, layers in enumerate(cams):
            for name in ("rgb", "depth", "intensity", "ring", "time_offset"):
                if name in layers:
                    entries.append(f"{i}:{name}={checksum(layers[name]):016x}")
        line += " sums=" + ",".join(entries)
    return line


def open_service(node, name: str, wait_s: float):
    """Opens the pub-sub and event services, waiting for the daemon to create them."""
    service_name = iox2.ServiceName.new(name)
    deadline = time.monotonic() + wait_s
    while True:
        try:
            service = (
                node.service_builder(service_name)
                .publish_subscribe(iox2.Slice[ctypes.c_uint8])
                .user_header(FusedHeader)
                .open()
            )
            event = node.service_builder(service_name).event().open()
            return service, event
        except Exception as e:  # the iceoryx2 open errors share no base class
            if time.monotonic() >= deadline:
                raise SystemExit(f"cannot open {name}: {e}") from e
            time.sleep(0.02)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prefix", default="hydraview")
    ap.add_argument("--count", type=int, default=0, help="frames to read (0: forever)")
    ap.add_argument("--wait", type=float, default=10.0, help="seconds to wait for the service")
    ap.add_argument("--timeout", type=float, default=5.0, help="fail after this long without a frame")
    ap.add_argument("--checksum", action="store_true", help="print per-layer checksums")
    args = ap.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new("hydraview-python"))
        .create(iox2.ServiceType.Ipc)
    )
    # Dead nodes of crashed processes would otherwise hold subscriber slots.
    node.try_cleanup_dead_nodes()
    service, event = open_service(node, f"{args.prefix}/fused", args.wait)
    subscriber = service.subscriber_builder().create()
    listener = event.listener_builder().create()

    received = 0
    last_frame = time.monotonic()
    while args.count == 0 or received < args.count:
        sample = subscriber.receive()
        if sample is None:
            if time.monotonic() - last_frame > args.timeout:
                print(f"no frame for {args.timeout} s ({received} received)", file=sys.stderr)
                return 1
            listener.timed_wait(iox2.Duration.from_millis(100))
            continue
        received_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        last_frame = time.monotonic()
        h = sample.user_header().contents
        if h.magic != WIRE_MAGIC or h.version != WIRE_VERSION:
            raise FrameError(f"magic {h.magic:#x} version {h.version}")
        if h.camera_count > MAX_CAMERAS:
            raise FrameError(f"camera_count {h.camera_count}")
        payload_slice = sample.payload()
        payload = np.frombuffer(payload_slice.as_memory_view(), dtype=np.uint8)
        if h.payload_len > payload.size:
            raise FrameError(f"payload_len {h.payload_len} > sample {payload.size}")
        cams = [camera_layers(h.cameras[i], payload, i) for i in range(h.camera_count)]
        print(describe(h, cams, received_ns, args.checksum), flush=True)
        received += 1
        # The arrays point into the sample: release them with it.
        del cams, payload, payload_slice, h, sample
    return 0


if __name__ == "__main__":
    sys.exit(main())
