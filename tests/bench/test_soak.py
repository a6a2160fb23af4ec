"""The soak harness (tagloc bench soak) on a short run: its windows, summary and bars are real numbers."""

import json

import numpy as np
import pytest

from tagloc.bench.soak import PROBE_EVERY_S, flatness, run_soak, state_items
from tagloc.errors import InputError
from tagloc.localizer import _OdomHistory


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
    # the probe: one detection every PROBE_EVERY_S from the first frame with a marker; the p99 in its units
    assert sum(w["probes"] for w in r["windows"]) >= 18 / PROBE_EVERY_S - 1 and min(s["probe_cpu_ms"]) > 0
    assert s["cpu_p99_rel"] == pytest.approx([c / p for c, p in zip(s["cpu_p99_ms"], s["probe_cpu_ms"], strict=True)])
    assert s["cpu_p99_rel_flatness"]["last_over_first"] == pytest.approx(s["cpu_p99_rel"][-1] / s["cpu_p99_rel"][0])
    # No history that grows with the time run: 600 events a window, and the state changes by a few
    # items at most (a marker seen for the first time adds its record; the last fix has 1 or 2 ids).
    items = s["state_items"]
    assert min(items) > 100_000 and max(items) - min(items) < 50
    assert max(s["err_mean_m"]) < 0.1 and s["err_max_m"] < 0.3
    assert abs(s["rss_growth"]) < 0.05 and s["meets_rss_bar"]
    assert s["drops"] == {} and s["fixes"].get("applied", 0) > 10
    # 50 Hz odometry + 40 Hz scans + 10 Hz frames
    assert s["events_per_robot_s"] == pytest.approx(100.0, rel=0.02)
    with pytest.raises(InputError):
        run_soak(hours=0.0)


def test_state_items_counts_the_odometry_history_and_it_is_bounded():
    """An odometry history of 2 s: 10 poses are 10 + 10 stamps and poses + 30 coordinates; at 50 Hz
    for 20 s it keeps 102 (the 2 s and one before), and for 200 s the same 102."""
    hist = _OdomHistory(2.0, 0.1)
    for k in range(10):
        hist.add(0.02 * k, np.array([0.01 * k, 0.0, 0.0]))
    assert state_items(hist) == 10 + 10 + 30
    sizes = []
    for k in range(10, 10_000):
        hist.add(0.02 * k, np.array([0.01 * k, 0.0, 0.0]))
        if k in (999, 9_999):
            sizes.append(state_items(hist))
    assert sizes == [102 * 5, 102 * 5]
