"""A synthetic room for SLAM tests: exact laser ranges by ray–segment intersection."""

import numpy as np

SEGMENTS = np.array([
    # outer walls of a 10 m × 6 m room
    [0, 0, 10, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0],
    # a box, a pillar and a slanted wall piece to break symmetry
    [2, 2, 3, 2], [3, 2, 3, 3.5], [3, 3.5, 2, 3.5], [2, 3.5, 2, 2],
    [6.5, 4, 7, 4], [7, 4, 7, 4.5], [7, 4.5, 6.5, 4.5], [6.5, 4.5, 6.5, 4],
    [8, 1, 9, 2.2],
], float)


def ranges_at(pose, angles, max_range=30.0):
    """Ranges (B,) [m] seen from laser pose (x, y, yaw) at beam angles (B,); max_range where nothing is hit."""
    x, y, yaw = pose
    d = np.stack([np.cos(yaw + angles), np.sin(yaw + angles)], axis=1)
    p, q = SEGMENTS[:, :2], SEGMENTS[:, 2:]
    e = q - p
    w = p - np.array([x, y])
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / den
        u = (w[None, :, 0] * d[:, None, 1] - w[None, :, 1] * d[:, None, 0]) / den
    ok = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    t = np.where(ok, t, np.inf)
    r = t.min(axis=1)
    return np.where(np.isfinite(r), np.minimum(r, max_range), max_range)
