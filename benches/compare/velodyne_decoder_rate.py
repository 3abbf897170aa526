"""Decode-only rate of velodyne-decoder 3.1.0 on the same captures.

For BENCHMARKS.md only; velodyne-decoder is no dependency of HydraView
(`pip install velodyne-decoder==3.1.0` in a scratch venv). The packets are
read and turned into a PacketVector first; only ScanDecoder.decode is timed,
best of N runs. Usage: python velodyne_decoder_rate.py PCAP [PCAP...]
"""

import struct
import sys
import time

import velodyne_decoder as vd


def data_packets(path):
    with open(path, "rb") as f:
        b = f.read()
    out = []
    at = 24
    while at + 16 <= len(b):
        ts_s, ts_us, incl = struct.unpack("<III", b[at : at + 12])
        frame = b[at + 16 : at + 16 + incl]
        at += 16 + incl
        ihl = (frame[14] & 0x0F) * 4
        udp = frame[14 + ihl :]
        if len(udp) - 8 == 1206:
            out.append(vd.VelodynePacket(ts_s + ts_us * 1e-6, list(udp[8:])))
    return vd.PacketVector(out)


def main() -> None:
    for path in sys.argv[1:]:
        packets = data_packets(path)
        decoder = vd.ScanDecoder(vd.Config())
        _, cloud = decoder.decode(packets)
        points = len(cloud)
        best = float("inf")
        for _ in range(30):
            t0 = time.perf_counter()
            decoder.decode(packets)
            best = min(best, time.perf_counter() - t0)
        print(f"{path}: {len(packets)} packets, {points} points, best {best * 1e3:.3f} ms, {points / best / 1e6:.1f} M points/s")


if __name__ == "__main__":
    main()
