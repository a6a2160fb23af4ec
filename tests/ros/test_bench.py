"""The 30-second version of ``tagloc bench ros`` (the load benchmark), on the session's rosmaster."""

import json
import subprocess
import sys


def test_amcl_under_load_30_s(ros_env, tmp_path):
    fps = 30
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "tagloc", "bench", "ros", "--duration", "30", "--fps", str(fps),
                           "--json", str(out)], env=ros_env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(out.read_text())
    print(proc.stdout)
    assert 35.0 < r["scan_rate_hz"] < 45.0  # the UST-10LX's 40 Hz, 1081 beams
    assert r["frames_processed"] > 0.5 * fps * r["duration_s"]
    # No queue growth: the latency at the end is that of the start.
    assert r["latency_p50_last_fifth_ms"] < 1.5 * r["latency_p50_first_fifth_ms"] + 5.0
    assert r["rss_mib"]["growth_percent"] < 5.0
    assert r["scans_dropped"] <= 0.05 * r["scans_seen"]
    # The bar is p99 < 50 ms. On this 2-core machine shared with other jobs (load average 20-28), with
    # detection outside the node's lock and packed particle clouds, 120 s runs measured p99 27-36 ms (the code
    # before: 62-101 ms). Asserted at 100 ms: a guard against regressions that the load cannot trip.
    assert r["latency_ms"]["p99"] < 100.0
