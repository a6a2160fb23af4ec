"""The marker, correction and ceiling-camera modules import neither matplotlib nor ROS."""

import os
import subprocess
import sys

from tests.conftest import REPO

MODULES = [
    "tagloc.markers.camera",
    "tagloc.markers.database",
    "tagloc.markers.detection",
    "tagloc.markers.pose",
    "tagloc.markers.localize",
    "tagloc.markers.files",
    "tagloc.bench.markers",
    "tagloc.correction.policies",
    "tagloc.correction.consistency",
    "tagloc.correction.triggers",
    "tagloc.sim.camera",
]


def test_no_matplotlib_or_ros():
    code = (
        "import importlib, sys\n"
        f"for m in {MODULES!r}:\n"
        "    importlib.import_module(m)\n"
        "print(','.join(m for m in ('matplotlib', 'rospy', 'sensor_msgs') if m in sys.modules))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip() == ""
