#!/usr/bin/env python3
"""Independent Foxglove WebSocket client for foxglove-live's tests.

Usage: ws_client.py ws://127.0.0.1:PORT TOPIC

Connects with the foxglove.websocket.v1 subprotocol (the `websockets`
package), reads serverInfo and advertise, subscribes to TOPIC by name,
receives one binary messageData and checks its opcode and subscription id,
then prints one JSON line: server name, advertised topics, subscription id,
log time, payload length, first payload bytes and the payload in hex.
Exits non-zero on any protocol error.
"""

import asyncio
import json
import struct
import sys

import websockets

SUBSCRIPTION_ID = 42


async def run(url: str, topic: str) -> dict:
    async with websockets.connect(
        url, subprotocols=["foxglove.websocket.v1"], max_size=None
    ) as ws:
        if ws.subprotocol != "foxglove.websocket.v1":
            raise SystemExit(f"server chose subprotocol {ws.subprotocol!r}")
        info = json.loads(await ws.recv())
        if info.get("op") != "serverInfo":
            raise SystemExit(f"first message is not serverInfo: {info}")
        channels = {}
        while topic not in channels:
            msg = await ws.recv()
            if isinstance(msg, bytes):
                raise SystemExit("binary message before subscribing")
            msg = json.loads(msg)
            if msg.get("op") == "advertise":
                for ch in msg["channels"]:
                    channels[ch["topic"]] = ch
        channel = channels[topic]
        await ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": SUBSCRIPTION_ID, "channelId": channel["id"]}],
                }
            )
        )
        while True:
            msg = await ws.recv()
            if isinstance(msg, str):
                continue  # status or a later advertise
            if len(msg) < 13:
                raise SystemExit(f"binary message of {len(msg)} bytes")
            opcode, subscription_id, log_time = struct.unpack_from("<BIQ", msg, 0)
            if opcode != 0x01:
                raise SystemExit(f"opcode {opcode:#x}, expected messageData 0x01")
            if subscription_id != SUBSCRIPTION_ID:
                raise SystemExit(f"subscription id {subscription_id}, expected {SUBSCRIPTION_ID}")
            if log_time == 0:
                raise SystemExit("log time 0")
            payload = msg[13:]
            return {
                "server_name": info["name"],
                "topics": sorted(channels),
                "channel": {k: channel[k] for k in ("id", "encoding", "schemaName", "schemaEncoding")},
                "subscription_id": subscription_id,
                "log_time_ns": log_time,
                "payload_len": len(payload),
                "payload_head": list(payload[:16]),
                "payload_hex": payload.hex(),
            }


def main() -> None:
    url, topic = sys.argv[1], sys.argv[2]
    result = asyncio.run(asyncio.wait_for(run(url, topic), timeout=20))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
