"""``tagloc view RUN.mcap``: serve a recorded run to Foxglove (WebSocket), at its own pace."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "view", help="serve a run.mcap to Foxglove over WebSocket, at the pace it was recorded",
        description="Serve an MCAP file (the run.mcap of tagloc localize, simulate or experiment --record) on "
        "Foxglove's WebSocket protocol: open Foxglove, 'Open connection', Foxglove WebSocket, ws://HOST:PORT. "
        "Playback starts when the first client subscribes. A run in progress is served live by "
        "tagloc localize --live and tagloc simulate --live instead.")
    p.add_argument("recording", type=Path, help="MCAP file (run.mcap)")
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 picks a free one)")
    p.add_argument("--host", default="127.0.0.1", help="interface (default 127.0.0.1: this machine only)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed, x the recorded pace (default 1)")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_view)


def _view(args: argparse.Namespace) -> int:
    from tagloc.io.runview import serve_recording

    def ready(port: int) -> None:
        print(f"serving {args.recording} on ws://{args.host}:{port} (Foxglove WebSocket); "
              "playback starts when a client subscribes", file=sys.stderr, flush=True)

    t0 = time.monotonic()
    sent = serve_recording(args.recording, port=args.port, host=args.host, speed=args.speed, loop=args.loop,
                           on_ready=ready, progress=not args.quiet)
    print(f"sent {sent} messages in {time.monotonic() - t0:.1f} s", file=sys.stderr)
    return 0
