"""An independent Foxglove WebSocket client for HydraView's live server.

usage: client.py ws://HOST:PORT TOPIC [--timeout S]

Connects with the `websockets` package and the foxglove.websocket.v1
subprotocol (retrying until the server is up), waits for TOPIC to be
advertised, subscribes, takes the first messageData of that subscription
(opcode 0x01, u32 subscription id, u64 log time, payload) and decodes the
payload with `rosbags`, from nothing but the schema the server advertised.
Prints one JSON line describing the message; exits non-zero on failure.
"""

import argparse
import asyncio
import json
import struct
import sys
import time

import websockets
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

SUB_ID = 7


async def connect(url, deadline):
    while True:
        try:
            return await websockets.connect(url, subprotocols=["foxglove.websocket.v1"], max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)


async def run(url, topic, timeout):
    deadline = time.monotonic() + timeout
    ws = await connect(url, deadline)
    try:
        if ws.subprotocol != "foxglove.websocket.v1":
            sys.exit(f"server chose subprotocol {ws.subprotocol!r}")
        channel = None
        server = None
        while channel is None:
            msg = json.loads(await asyncio.wait_for(ws.recv(), deadline - time.monotonic()))
            if msg.get("op") == "serverInfo":
                server = msg.get("name")
            elif msg.get("op") == "advertise":
                channel = next((c for c in msg["channels"] if c["topic"] == topic), None)
        if channel["encoding"] != "cdr" or channel.get("schemaEncoding") != "ros2msg":
            sys.exit(f"channel encodings {channel}")
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": SUB_ID, "channelId": channel["id"]}]}))
        while True:
            frame = await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
            if isinstance(frame, bytes):
                break
        if frame[0] != 0x01:
            sys.exit(f"opcode {frame[0]}")
        sub, log_time = struct.unpack_from("<IQ", frame, 1)
        if sub != SUB_ID:
            sys.exit(f"subscription id {sub}")
        payload = frame[13:]
        ts = get_typestore(Stores.EMPTY)
        ts.register(get_types_from_msg(channel["schema"], channel["schemaName"]))
        msg = ts.deserialize_cdr(payload, channel["schemaName"])
        out = {"server": server, "type": channel["schemaName"], "log_time": log_time}
        if channel["schemaName"] == "sensor_msgs/msg/PointCloud2":
            out.update(
                width=msg.width,
                point_step=msg.point_step,
                data_len=len(msg.data),
                frame_id=msg.header.frame_id,
                stamp_ns=msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                fields=[[f.name, f.offset, f.datatype] for f in msg.fields],
            )
        print(json.dumps(out))
    finally:
        await ws.close()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("topic")
    ap.add_argument("--timeout", type=float, default=60)
    a = ap.parse_args()
    asyncio.run(run(a.url, a.topic, a.timeout))


if __name__ == "__main__":
    main()
