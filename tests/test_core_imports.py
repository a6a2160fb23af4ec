"""The core never imports ROS or matplotlib: only experiments/, ros/ and cli/ may."""

import subprocess
import sys

EDGES = ("tagloc.experiments", "tagloc.ros", "tagloc.cli")
FORBIDDEN = ["rospy", "matplotlib", "genpy", "sensor_msgs", "nav_msgs", "geometry_msgs", "std_msgs"]


def test_core_imports_neither_rospy_nor_matplotlib():
    code = (
        "import importlib, pkgutil, sys, tagloc\n"
        "names = [m.name for m in pkgutil.walk_packages(tagloc.__path__, 'tagloc.')]\n"
        f"core = [n for n in names if not n.startswith({EDGES!r}) and n != 'tagloc.__main__']\n"
        "for m in core:\n"
        "    importlib.import_module(m)\n"
        "print(len(core))\n"
        f"print(','.join(m for m in {FORBIDDEN!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    count, leaked = (out.stdout.splitlines() + [""])[:2]
    assert int(count) > 30
    assert leaked == ""
