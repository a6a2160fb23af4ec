"""``tagloc bench amcl`` end to end on a short stretch of the shared hallway log."""

import json

from tagloc.cli import main
from tests.conftest import shared_path

KEYS = ("mode", "particles", "max_beams", "updates", "time_med_ms_min", "time_p95_ms_min", "err_mean_m", "err_max_m",
        "err_second_half_mean_m", "heading_err_mean_deg", "converged", "settled_at_distance_m")


def test_bench_amcl_writes_summary_with_the_peer_keys_and_compares(tmp_path, capsys):
    log = shared_path("bench", "data", "hallway_log.npz")
    peer = shared_path("bench", "results", "peer_nav2_amcl_full.json")
    out = tmp_path / "bench.json"
    argv = ["bench", "amcl", "--log", str(log), "--model", "likelihood_field,beam", "--particles", "200",
            "--beams", "60", "--modes", "tracking", "--repeats", "2", "--max-updates", "15", "--json", str(out),
            "--compare", str(peer)]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert len(result["runs"]) == 4 and len(result["summary"]) == 2
    for s in result["summary"]:
        assert all(k in s for k in KEYS)
        assert s["updates"] == 15 and s["converged"] is None and s["max_beams"] == 60 and s["beams_used"] == 61
        assert s["err_mean_m"] < 0.1
        assert s["time_med_ms_min"] == min(r["time_ms"]["median"] for r in result["runs"]
                                           if r["model"] == s["model"])
    printed = capsys.readouterr().out
    assert "peer med" in printed and "likelihood_field" in printed
    assert main(argv) == 1  # the JSON exists and --force is not given
    assert "exists; pass --force" in capsys.readouterr().err


def test_bench_amcl_rejects_bad_arguments_in_one_line(tmp_path, capsys):
    log = shared_path("bench", "data", "hallway_log.npz")
    assert main(["bench", "amcl", "--log", str(log), "--model", "laser", "--max-updates", "2"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("tagloc: error: --model 'laser'") and "\n" not in err
    assert main(["bench", "amcl", "--log", str(tmp_path / "none.npz"), "--max-updates", "2"]) == 1
    assert "log not found" in capsys.readouterr().err
    assert main(["bench", "amcl", "--log", str(log), "--param", "min_particles=999999", "--particles", "10",
                 "--modes", "tracking", "--beams", "10", "--max-updates", "2"]) == 1
    assert "min_particles=999999 > max_particles=10" in capsys.readouterr().err
    assert main(["bench", "amcl", "--log", str(log), "--param", "laser_z_hitt=1", "--max-updates", "2"]) == 1
    assert "laser_z_hitt" in capsys.readouterr().err
