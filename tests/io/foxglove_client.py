"""A real Foxglove WebSocket client for the live-view tests (the ``websockets`` package)."""

from __future__ import annotations

import asyncio
import base64
import json
import struct


async def _collect(port: int, want: dict[str, int], timeout: float):
    import websockets

    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
        channels: dict[str, dict] = {}
        while not all(t in channels for t in want):
            msg = await asyncio.wait_for(ws.recv(), timeout)
            if isinstance(msg, str) and (msg := json.loads(msg)).get("op") == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        subs = {k + 1: topic for k, topic in enumerate(want)}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sub, "channelId": channels[topic]["id"]} for sub, topic in subs.items()]}))
        got: dict[str, list] = {t: [] for t in want}
        while any(len(got[t]) < n for t, n in want.items()):
            data = await asyncio.wait_for(ws.recv(), timeout)
            if isinstance(data, bytes) and data[0] == 1:  # MessageData: opcode, subscription id, log time, payload
                sub, log_time = struct.unpack_from("<IQ", data, 1)
                got[subs[sub]].append((log_time, data[13:]))
        return {t: channels[t] for t in want}, got


def collect(port: int, want: dict[str, int], timeout: float = 10.0):
    """Connect to ``127.0.0.1:port``, wait for the topics of ``want`` to be advertised, subscribe to them
    and collect ``want[topic]`` messages of each. Returns ``(channels, messages)``: the advertised
    channel per topic, and per topic a list of ``(log_time [ns], payload bytes)``."""
    return asyncio.run(_collect(port, want, timeout))


def decoder(channel: dict):
    """A protobuf decoder for an advertised channel, built from the schema it advertises."""
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    schema = Schema(id=1, name=channel["schemaName"], encoding="protobuf", data=base64.b64decode(channel["schema"]))
    return DecoderFactory().decoder_for("protobuf", schema)
