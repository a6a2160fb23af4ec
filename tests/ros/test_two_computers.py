"""The dissertation's two computers: two network namespaces joined by a veth pair (198.18.0.0/15).

Namespace ``a`` (the driver side) runs rosmaster, map_server and the simulator with ROS_IP
198.18.0.1; namespace ``b`` runs amcl and the router with ROS_IP 198.18.0.2. The closed loop
(route 1) must work across them. The namespaces are removed afterwards.
"""

import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from tests.ros.conftest import free_port

A_IP, B_IP = "198.18.0.1", "198.18.0.2"


def ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


@pytest.fixture
def namespaces():
    tag = uuid.uuid4().hex[:6]
    a, b = f"tl_a_{tag}", f"tl_b_{tag}"
    probe = ip("netns", "add", a, check=False)
    if probe.returncode != 0:
        pytest.skip(f"the kernel refuses network namespaces here: {probe.stderr.strip()}")
    try:
        ip("netns", "add", b)
        ip("link", "add", f"tlva{tag}", "type", "veth", "peer", "name", f"tlvb{tag}")
        for ns, dev, addr in ((a, f"tlva{tag}", A_IP), (b, f"tlvb{tag}", B_IP)):
            ip("link", "set", dev, "netns", ns)
            ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            ip("-n", ns, "link", "set", dev, "up")
            ip("-n", ns, "link", "set", "lo", "up")
        yield a, b
    finally:
        for ns in (a, b):
            ip("netns", "del", ns, check=False)
        assert not {a, b} & set(ip("netns", "list").stdout.split())


def test_closed_loop_across_two_network_namespaces(namespaces, tmp_path):
    from tagloc.sim.world import export_map
    from tests.ros.test_amcl import route_start

    a, b = namespaces
    map_yaml = export_map("cedri", tmp_path / "map")
    port = free_port()
    master = f"http://{A_IP}:{port}/"
    base = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    env_a = dict(base, ROS_MASTER_URI=master, ROS_IP=A_IP, ROS_HOME=str(tmp_path / "a"))
    env_b = dict(base, ROS_MASTER_URI=master, ROS_IP=B_IP, ROS_HOME=str(tmp_path / "b"))
    procs = []

    def run(ns, env, name, *cmd):
        log = (tmp_path / f"{name}.log").open("wb")
        p = subprocess.Popen(["ip", "netns", "exec", ns, *cmd], env=env, stdout=log, stderr=subprocess.STDOUT)
        procs.append((p, name))
        return p

    node = (sys.executable, "-m", "tagloc", "ros")
    x, y, yaw = route_start("1", 3)
    try:
        run(a, env_a, "rosmaster", "rosmaster", "--core", "-p", str(port))
        assert subprocess.run(["ip", "netns", "exec", a, sys.executable, "-c",
                               "import rosgraph, time\n"
                               "for _ in range(200):\n"
                               "    try:\n"
                               f"        rosgraph.Master('/probe', master_uri='{master}').getPid(); break\n"
                               "    except OSError: time.sleep(0.05)\n"
                               "rosgraph.Master('/probe').setParam('/use_sim_time', True)\n"],
                              env=env_a, timeout=30).returncode == 0
        run(a, env_a, "map_server", *node, "map_server", str(map_yaml))
        run(b, env_b, "amcl", *node, "amcl", "_config:=cedri_tracking", f"_initial_pose_x:={x}",
            f"_initial_pose_y:={y}", f"_initial_pose_a:={yaw}", "_initial_cov_xx:=0.0025",
            "_initial_cov_yy:=0.0025", "_initial_cov_aa:=0.0027")
        run(a, env_a, "sim", *node, "sim", "_camera:=false", "_route:=1", "_drive:=cmd_vel", "_seed:=1")
        run(b, env_b, "route", *node, "route", "_route:=1", "_request_at_waypoints:=false")
        out = tmp_path / "errors.json"
        recorder = run(a, env_a, "recorder", sys.executable, str(Path(__file__).with_name("record_errors.py")),
                       str(out), "120")
        recorder.wait(150)
    finally:
        for p, _ in reversed(procs):
            if p.poll() is None:
                p.send_signal(2)
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    data = json.loads(out.read_text())
    logs = {name: (tmp_path / f"{name}.log").read_text(errors="replace")[-2000:] for _, name in procs}
    assert data["goal"], f"route not completed across namespaces: {logs}"
    t_gt, x_gt, y_gt = np.array(data["truth"]).T
    poses = np.array(data["poses"])
    keep = (poses[:, 0] >= t_gt[0]) & (poses[:, 0] <= t_gt[-1])
    err = np.hypot(poses[keep, 1] - np.interp(poses[keep, 0], t_gt, x_gt),
                   poses[keep, 2] - np.interp(poses[keep, 0], t_gt, y_gt))
    print(f"two namespaces, route 1: {err.size} poses, mean {err.mean():.3f} m, max {err.max():.3f} m")
    assert err.size >= 20 and err.mean() < 0.1
