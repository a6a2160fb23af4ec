"""The one form in which every reader hands laser scans on: ``sensor_msgs/LaserScan``'s.

A CARMEN log and a ROS bag of it must give SLAM the same arrays, so both readers hold a scan as a
LaserScan does: ranges as float32, and the beam geometry as a float32 ``angle_min`` and
``angle_increment``, beam ``i`` at ``angle_min + i·angle_increment`` computed in float64 (never from
``angle_max``). Nothing physical is lost: CARMEN text gives ranges to 1 cm or 1 mm and angles to
1e-6 rad, while float32 resolves 8e-6 m at 80 m and 1.2e-7 rad at π/2.
"""

from __future__ import annotations

import numpy as np

#: dtype of range readings (sensor_msgs/LaserScan ``float32[] ranges``).
RANGE_DTYPE = np.float32


def scan_angles(angle_min, angle_increment, n: int) -> np.ndarray:
    """Beam angles [rad] of ``n``-beam scans: ``float32(angle_min) + i·float32(angle_increment)`` in float64.

    ``angle_min`` and ``angle_increment`` are scalars (one row, shape (n,)) or arrays of shape (N,)
    (one row per scan, shape (N, n)). Values that are already float32 (a LaserScan's) pass unchanged.
    """
    start = np.asarray(angle_min, np.float32).astype(float)
    step = np.asarray(angle_increment, np.float32).astype(float)
    return start[..., None] + step[..., None] * np.arange(n)
