"""``tagloc view``: a recorded run.mcap served to a real Foxglove WebSocket client, at its recorded pace."""

import subprocess
import sys
import time

import numpy as np

from tagloc.cli import main
from tagloc.io.runview import RunView
from tests.io.foxglove_client import collect, decoder
from tests.io.test_runview import _grid, _write


def _start(path, *args):
    proc = subprocess.Popen([sys.executable, "-m", "tagloc", "view", str(path), "--port", "0", *args],
                            stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    assert line.startswith(f"serving {path} on ws://127.0.0.1:"), line
    return proc, int(line.split("ws://127.0.0.1:")[1].split()[0])


def test_view_replays_the_file_at_its_pace(tmp_path):
    path = tmp_path / "run.mcap"
    with RunView(path, trajectory_period=1.5) as view:
        _write(view)
    recorded = {}
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            recorded.setdefault(channel.topic, []).append((message.log_time, message.data))
    n_messages = sum(len(v) for v in recorded.values())
    proc, port = _start(path, "--speed", "2")
    try:
        t0 = time.monotonic()
        channels, got = collect(port, {"/estimate": 3, "/map": 1, "/ground_truth": 1})
        elapsed = time.monotonic() - t0
        _, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert f"sent {n_messages} messages" in err
    # the messages are the file's, byte for byte, with its log times
    assert got["/estimate"] == recorded["/estimate"] and got["/ground_truth"] == recorded["/ground_truth"]
    assert got["/map"][0] == recorded["/map"][0]
    # at speed 2: the three estimates span 2 s of data, so at least 1 s of wall time
    assert elapsed >= 0.95
    assert channels["/map"]["schemaName"] == "foxglove.Grid"
    grid = decoder(channels["/map"])(got["/map"][0][1])
    np.testing.assert_array_equal(np.frombuffer(grid.data, np.int8).reshape(4, 6), _grid().data)
    est = decoder(channels["/estimate"])(got["/estimate"][2][1])
    assert (est.pose.position.x, est.pose.position.y) == (2.0, 0.5)


def test_view_latches_the_map_for_a_late_client(tmp_path):
    """A client that subscribes after /map went out still gets it (re-sent), while the run goes on."""
    path = tmp_path / "run.mcap"
    with RunView(path) as view:
        view.map(0.0, _grid())
        for i in range(60):  # 59 s: no loop restart re-sends /map during the test
            view.update(1.0 * i, [0.1 * i, 0.0, 0.0], np.eye(3) * 0.01)
    proc, port = _start(path, "--loop")
    try:
        collect(port, {"/estimate": 2})  # the first client starts the playback; /map is out
        channels, got = collect(port, {"/map": 1, "/estimate": 1})
    finally:
        proc.terminate()
        proc.wait(10)
    assert got["/map"][0][0] == 0
    assert decoder(channels["/map"])(got["/map"][0][1]).column_count == 6


def test_view_rejects_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    assert main(["view", str(bad), "--port", "0"]) == 1
    assert "not a readable MCAP file" in capsys.readouterr().err
    assert main(["view", str(bad), "--port", "0", "--speed", "0"]) == 1
    assert "--speed 0.0: must be a positive number" in capsys.readouterr().err


def test_view_bad_host(tmp_path, capsys):
    host = "256.0.0.1"
    path = tmp_path / "run.mcap"
    with RunView(path) as view:
        view.map(0.0, _grid())
    assert main(["view", str(path), "--host", host]) == 1
    assert f"cannot serve the live view on {host}:8765" in capsys.readouterr().err


def test_live_flags_default_to_foxglove_port():
    from tagloc.cli import build_parser

    parser = build_parser()
    base = {"localize": ["localize", "run.bag", "--map", "m.yaml", "--out", "o"],
            "simulate": ["simulate", "--out", "o"], "view": ["view", "run.mcap"]}
    for cmd in ("localize", "simulate"):
        assert parser.parse_args(base[cmd]).live is None
        assert parser.parse_args([*base[cmd], "--live"]).live == 8765
        args = parser.parse_args([*base[cmd], "--live", "9000", "--host", "0.0.0.0"])
        assert (args.live, args.host) == (9000, "0.0.0.0")
    args = parser.parse_args(base["view"])
    assert (args.port, args.host, args.speed, args.loop) == (8765, "127.0.0.1", 1.0, False)
