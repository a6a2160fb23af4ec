"""Distance to the nearest obstacle, the basis of the likelihood-field laser model."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from tagloc.maps.grid import OccupancyGrid


def distance_field(grid: OccupancyGrid, max_dist: float) -> np.ndarray:
    """Distance [m] from each cell centre to the nearest obstacle cell centre, capped at ``max_dist``.

    This is ROS amcl's ``map_update_cspace`` (``laser_likelihood_max_dist``), computed exactly
    with scipy's Euclidean distance transform instead of amcl's bounded wavefront. Obstacle
    cells are 0. A map with no obstacle is ``max_dist`` everywhere.

    Returns
    -------
    ndarray, shape (H, W), float32
    """
    if not max_dist > 0:
        raise ValueError(f"max_dist={max_dist} must be > 0")
    occ = grid.occupied
    if not occ.any():
        return np.full(occ.shape, max_dist, dtype=np.float32)
    dist = ndimage.distance_transform_edt(~occ) * grid.resolution
    return np.minimum(dist, max_dist).astype(np.float32)
