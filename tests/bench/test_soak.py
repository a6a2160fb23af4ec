"""The soak harness (tagloc bench soak) on a short run: its windows, summary and bars are real numbers."""

import json

import pytest

from tagloc.bench.soak import flatness, run_soak
from tagloc.errors import InputError


def test_flatness_of_a_linear_series():
    # 10 ms rising by 1 ms per 600 s window: slope 6 ms/h over a mean of 11.5 ms
    f = flatness([10.0, 11.0, 12.0, 13.0], 600.0)
    assert f["last_over_first"] == pytest.approx(1.3)
    assert f["slope_per_h"] == pytest.approx(6.0 / 11.5)
    assert f["max_over_min"] == pytest.approx(1.3)
    assert flatness([5.0], 600.0)["slope_per_h"] == 0.0


def test_a_short_soak_meets_the_bars(tmp_path):
    """18 s of robot time in three 6 s windows (the full soak: benchmarks/soak.py --hours 2)."""
    out = tmp_path / "soak.json"
    r = run_soak(hours=18 / 3600, window_s=6.0, particles=500, people=2, progress=False, json_path=out)
    s = r["summary"]
    assert json.loads(out.read_text())["windows"] == json.loads(json.dumps(r["windows"]))
    assert s["windows"] == len(s["p99_ms"]) == len(s["err_mean_m"]) == 3
    assert s["robot_time_s"] == pytest.approx(18.0)
    assert 0 < min(s["p99_ms"]) and max(s["p99_ms"]) < 1000.0
    assert len(s["cpu_p99_ms"]) == len(s["load_1min"]) == 3 and 0 < min(s["cpu_p99_ms"])
    for w in r["windows"]:
        assert 0 < w["cpu_p50_ms"] <= w["cpu_p99_ms"] <= w["cpu_max_ms"] and w["cpu_p99_ms"] < 1000.0
    assert s["cpu_p99_flatness"]["last_over_first"] == pytest.approx(s["cpu_p99_ms"][-1] / s["cpu_p99_ms"][0])
    assert max(s["err_mean_m"]) < 0.1 and s["err_max_m"] < 0.3
    assert abs(s["rss_growth"]) < 0.05 and s["meets_rss_bar"]
    assert s["drops"] == {} and s["fixes"].get("applied", 0) > 10
    # 50 Hz odometry + 40 Hz scans + 10 Hz frames
    assert s["events_per_robot_s"] == pytest.approx(100.0, rel=0.02)
    with pytest.raises(InputError):
        run_soak(hours=0.0)
