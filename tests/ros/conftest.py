"""A real Debian rosmaster for the ROS tests, and helpers that run tagloc nodes as processes.

One master serves the whole session (rospy can join only one master per process). Each test
gets ``ROS_MASTER_URI``, ``ROS_HOSTNAME`` and a private ``ROS_HOME`` in its environment and
stops every node it started.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rospy", reason="Debian's ROS 1 (python3-rospy) is not installed: run scripts/setup.sh as root")
if shutil.which("rosmaster") is None:
    pytest.skip("Debian's rosmaster (ros-core) is not installed: run scripts/setup.sh as root", allow_module_level=True)

import rosgraph  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def ros_master(tmp_path_factory):
    """Start ``rosmaster --core`` on 127.0.0.1 at a free port; its URI. Stopped after the session."""
    home = tmp_path_factory.mktemp("ros_home")
    port = free_port()
    uri = f"http://127.0.0.1:{port}/"
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_HOSTNAME="127.0.0.1", ROS_HOME=str(home))
    env.pop("ROS_IP", None)
    log = open(home / "rosmaster.log", "wb")
    proc = subprocess.Popen(["rosmaster", "--core", "-p", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT)
    os.environ.update(ROS_MASTER_URI=uri, ROS_HOSTNAME="127.0.0.1", ROS_HOME=str(home))
    os.environ.pop("ROS_IP", None)
    master = rosgraph.Master("/tagloc_test_probe", master_uri=uri)
    deadline = time.monotonic() + 20.0
    while True:
        try:
            master.getPid()
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                pytest.fail(f"rosmaster did not start: {(home / 'rosmaster.log').read_text()}")
            time.sleep(0.05)
    yield uri
    proc.terminate()
    proc.wait(10)
    log.close()


@pytest.fixture(scope="session")
def rospy_node(ros_master):
    """The test process joined to the master as node ``/tagloc_test``; the rospy module."""
    import rospy

    rospy.init_node("tagloc_test", anonymous=True, disable_signals=True)
    return rospy


@pytest.fixture
def ros_env(ros_master, rospy_node, tmp_path, monkeypatch):
    """Environment for node processes of this test (master URI, hostname, a log dir of its own)."""
    monkeypatch.setenv("ROS_MASTER_URI", ros_master)
    monkeypatch.setenv("ROS_HOSTNAME", "127.0.0.1")
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    return dict(os.environ)


class Nodes:
    """tagloc ROS nodes started as processes (``python -m tagloc ros NODE ...``); all stopped at the end."""

    def __init__(self, env: dict, logdir: Path):
        self.env = env
        self.logdir = logdir
        self.procs: list[tuple[subprocess.Popen, Path]] = []

    def start(self, *args: str, env: dict | None = None, prefix: tuple[str, ...] = ()) -> subprocess.Popen:
        log = self.logdir / f"node{len(self.procs)}_{args[0]}.log"
        cmd = [*prefix, sys.executable, "-m", "tagloc", "ros", *args]
        proc = subprocess.Popen(cmd, env=env or self.env, stdout=log.open("wb"), stderr=subprocess.STDOUT)
        self.procs.append((proc, log))
        return proc

    def log(self, proc: subprocess.Popen) -> str:
        return next(log.read_text(errors="replace") for p, log in self.procs if p is proc)

    def stop(self, proc: subprocess.Popen, timeout: float = 10.0) -> int:
        """SIGINT (rospy's shutdown), then SIGKILL after ``timeout``; the exit code."""
        if proc.poll() is None:
            proc.send_signal(2)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def stop_all(self, timeout: float = 10.0) -> None:
        """SIGINT to every node at once, then SIGKILL to those still running after ``timeout``."""
        running = [proc for proc, _ in self.procs if proc.poll() is None]
        for proc in running:
            proc.send_signal(2)
        deadline = time.monotonic() + timeout
        for proc in running:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture
def nodes(ros_env, rospy_node, tmp_path, request):
    """Start nodes for one test; afterwards stop them and clear the parameters they left (saved poses)."""
    n = Nodes(ros_env, tmp_path)
    yield n
    n.stop_all()
    for name in rospy_node.get_param_names():
        if name not in ("/run_id", "/rosdistro", "/rosversion") and rospy_node.has_param(name):
            rospy_node.delete_param(name)
    if request.node.rep_call.failed if hasattr(request.node, "rep_call") else False:
        for proc, log in n.procs:
            print(f"--- {' '.join(proc.args[3:])} (exit {proc.returncode}) ---\n{log.read_text(errors='replace')}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, f"rep_{rep.when}", rep)


def wait_for(predicate, timeout: float, what: str, proc: subprocess.Popen | None = None, nodes: Nodes | None = None):
    """Poll ``predicate`` until it returns a truthy value; fail naming ``what`` after ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.05)
    detail = f"\n{nodes.log(proc)}" if proc is not None and nodes is not None else ""
    pytest.fail(f"timed out waiting for {what}{detail}")
