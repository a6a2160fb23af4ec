"""The core never imports ROS or matplotlib."""

import subprocess
import sys

CORE = [
    "tagloc.geometry",
    "tagloc.config",
    "tagloc.maps",
    "tagloc.models",
    "tagloc.filters",
]
FORBIDDEN = ["rospy", "matplotlib", "genpy", "sensor_msgs", "nav_msgs", "geometry_msgs", "std_msgs"]


def test_core_imports_neither_rospy_nor_matplotlib():
    code = (
        "import importlib, sys\n"
        f"for m in {CORE!r}:\n"
        "    importlib.import_module(m)\n"
        f"print(','.join(m for m in {FORBIDDEN!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
