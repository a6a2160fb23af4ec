#!/usr/bin/env bash
# Set up tagloc on Debian 12 as root: Debian packages, a venv in .venv on Debian's python3
# (with system site packages, so that Debian's ROS 1 rospy imports), and the package itself.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian 12's ROS 1 (tagloc.ros): the master, roslaunch, rospy, rosbag, tf2 and the message packages.
ros_apt=(ros-core python3-rospy python3-rosbag python3-tf2-ros python3-genpy python3-std-msgs python3-std-srvs
         python3-sensor-msgs python3-nav-msgs python3-geometry-msgs python3-visualization-msgs python3-tf2-msgs
         python3-rosgraph-msgs)
need_apt=()
[ -x /usr/bin/python3 ] || need_apt+=(python3)
/usr/bin/python3 -c 'import venv, ensurepip' 2>/dev/null || need_apt+=(python3-venv)
command -v ip >/dev/null || need_apt+=(iproute2)  # the two-computer ROS test's network namespaces
for pkg in "${ros_apt[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q 'install ok installed' || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
    echo "setup: installing Debian packages: ${need_apt[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv"
    /usr/bin/python3 -m venv --system-site-packages .venv
fi
stamp=.venv/.tagloc-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    echo "setup: installing tagloc and its dependencies into .venv (first run takes a few minutes)"
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -e ".[test]"
    touch "$stamp"
fi
