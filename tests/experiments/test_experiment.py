"""A short experiment in CI: one route segment, one seed, AMCL-only against markers."""

import json
from pathlib import Path

import numpy as np
import pytest

from tagloc.errors import ConfigError
from tagloc.experiments.experiment import run_experiment
from tagloc.experiments.scenarios import SCENARIOS, parse_routes, parse_scenarios

SUMMARY_KEYS = {
    "scenario", "route", "err_min_m", "err_max_m", "err_mean_m", "err_mean_std_m", "err_rmse_m", "err_p95_m",
    "heading_err_mean_deg", "goal_reached", "seeds", "first_fix_s", "corrections_accepted", "corrections_rejected",
}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "out"
    scns = [SCENARIOS[n] for n in ("S1", "S2", "S2+")]
    results = run_experiment(scns, [1], 1, out, workers=1, waypoints=4, progress=False)
    return out, results


def test_schema_and_files(short_run):
    out, results = short_run
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(results))
    assert [s["scenario"] for s in results["summary"]] == ["S1", "S2", "S2+"]
    for s in results["summary"]:
        assert SUMMARY_KEYS <= set(s)
        assert s["seeds"] == 1 and s["route"] == 1
    assert len(results["runs"]) == 3
    for name in ("S1_r1_s0", "S2+_r1_s0"):
        est = np.loadtxt(out / "traj" / f"{name}_est.tum")
        assert est.shape[1] == 8 and len(est) > 20
        assert (out / "runs" / f"{name}.json").exists()


def test_markers_beat_amcl_only(short_run):
    _, results = short_run
    by = {s["scenario"]: s for s in results["summary"]}
    assert all(s["goal_reached"] == 1.0 for s in by.values())
    assert by["S2+"]["err_mean_m"] < by["S1"]["err_mean_m"]
    assert by["S2"]["err_mean_m"] < by["S1"]["err_mean_m"]
    assert by["S2+"]["corrections_accepted"] > by["S2"]["corrections_accepted"] > 0
    assert by["S2+"]["err_max_m"] < 0.10


def test_marker_runs_update_the_lidar_as_often_as_amcl_alone(short_run):
    """Frames never move the update gate: S2 and S2+ weigh about as many scans as S1 (issue 9)."""
    _, results = short_run
    runs = {r["scenario"]: r for r in results["runs"]}
    assert runs["S1"]["fixes_applied"] == 0 and runs["S1"]["laser_updates"] > 40
    for name in ("S2", "S2+"):
        assert runs[name]["fixes_applied"] > 0
        assert runs[name]["laser_updates"] >= 0.8 * runs["S1"]["laser_updates"]


def test_same_seed_same_results(short_run, tmp_path):
    _, first = short_run
    again = run_experiment([SCENARIOS["S2+"]], [1], 1, tmp_path / "again", workers=1, waypoints=4, progress=False)
    ours = next(r for r in first["runs"] if r["scenario"] == "S2+")
    assert again["runs"][0] == ours


def test_output_directory_is_not_overwritten(short_run):
    out, _ = short_run
    with pytest.raises(ConfigError, match="--force"):
        run_experiment([SCENARIOS["S1"]], [1], 1, out, workers=1, waypoints=3, progress=False)


def test_bad_scenario_route_and_map(tmp_path):
    with pytest.raises(ConfigError, match="unknown scenario S9"):
        parse_scenarios("S1,S9")
    with pytest.raises(ConfigError, match="unknown route '7'"):
        parse_routes("1,7")
    from tagloc.maps import OccupancyGrid, save_map

    small = save_map(OccupancyGrid(np.zeros((20, 20), np.int8), 0.05, (0.0, 0.0, 0.0)), tmp_path / "m.yaml")
    with pytest.raises(ConfigError, match="does not cover the route"):
        run_experiment([SCENARIOS["S1"]], [2], 1, tmp_path / "o", map_path=str(small), progress=False)
    assert not (tmp_path / "o").exists()


def test_same_seeds_give_the_same_results_json(short_run, tmp_path):
    out, _ = short_run
    scns = [SCENARIOS[n] for n in ("S1", "S2", "S2+")]
    run_experiment(scns, [1], 1, tmp_path / "twin", workers=2, waypoints=4, progress=False)
    assert (tmp_path / "twin" / "results.json").read_bytes() == (out / "results.json").read_bytes()


def test_ctrl_c_keeps_the_finished_runs(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.cli.test_interrupt import CHILD

    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-c", CHILD, "experiment", "--scenarios", "S1,S2+", "--routes", "1,2,3", "--seeds", "4",
           "--map", "gt", "--waypoints", "3", "--workers", "1", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2] / "src"))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "runs").glob("*.json"))) < 2:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    results = json.loads((out / "results.json").read_text())
    kept = sorted(p.stem for p in (out / "runs").glob("*.json"))
    assert results["interrupted"] is True
    assert 2 <= len(results["runs"]) == len(kept) < 24
    assert sorted(f"{r['scenario']}_r{r['route']}_s{r['seed']}" for r in results["runs"]) == kept


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster():
    """A real ``dask scheduler`` (with its dashboard on a free port) and two single-threaded ``dask worker``
    processes (no nanny: a killed worker stays dead), stopped afterwards."""
    import subprocess
    import sys

    from distributed import Client

    dask = str(Path(sys.executable).with_name("dask"))
    address = f"tcp://127.0.0.1:{_free_port()}"
    dashboard = f"127.0.0.1:{_free_port()}"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                               "--dashboard-address", dashboard], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs += [subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--no-nanny", "--name", f"w{k}",
                                    "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                  for k in range(2)]
        client = Client(address, timeout=60)
        client.wait_for_workers(2, timeout=120)
        yield address, client, procs[1:], dashboard
        client.close()
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=30)


def test_scheduler_with_two_dask_workers_one_killed_mid_run(short_run, dask_cluster, tmp_path):
    """tagloc experiment --scheduler on a real dask scheduler with two dask workers; one worker is killed
    (SIGKILL) while it runs a task: its run is redone on the other, and results.json is the same, byte
    for byte, as the local cluster's. The dashboard address tagloc prints answers over HTTP."""
    import os
    import signal
    import subprocess
    import sys
    import time
    import urllib.request

    address, client, workers, dashboard = dask_cluster
    pids = client.run(os.getpid)
    by_pid = {p.pid: p for p in workers}
    assert set(pids.values()) == set(by_pid)
    out = tmp_path / "remote"
    cmd = [sys.executable, "-m", "tagloc", "experiment", "--scenarios", "S1,S2,S2+", "--routes", "1", "--seeds", "1",
           "--map", "gt", "--waypoints", "4", "--scheduler", address, "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2] / "src"))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    victim, seen = None, {}
    deadline = time.monotonic() + 300
    while victim is None and time.monotonic() < deadline and proc.poll() is None:
        now = time.monotonic()
        for worker, keys in client.processing().items():
            for key in keys:
                # a run takes 0.4-0.6 s on an idle machine, so a second (as before) was often never reached
                if now - seen.setdefault((worker, key), now) > 0.2:
                    victim = by_pid[pids[worker]]
        time.sleep(0.1)
    assert victim is not None, "no task ran for 0.2 s on a worker"
    victim.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert victim.wait(timeout=30) == -signal.SIGKILL
    assert f"dask: scheduler {address}, 2 worker(s), dashboard http://{dashboard}/status" in err
    with urllib.request.urlopen(f"http://{dashboard}/status", timeout=30) as page:  # bokeh's page
        assert page.status == 200 and b"Bokeh" in page.read()
    assert len(client.scheduler_info()["workers"]) == 1
    assert (out / "results.json").read_bytes() == (short_run[0] / "results.json").read_bytes()
