"""A real Amcl holding a given particle set, for the correction tests."""

import numpy as np

from tagloc.filters import Amcl, AmclConfig
from tagloc.maps import OccupancyGrid

#: An open 80 m x 80 m map centred on the origin: every test pose lies in free space.
OPEN_MAP = OccupancyGrid(np.zeros((800, 800), np.int8), 0.1, (-40.0, -40.0, 0.0))


def particle_filter(particles, weights=None, rng=None):
    """An :class:`Amcl` whose particle set is ``particles`` (N, 3) with ``weights`` (uniform by default)."""
    particles = np.asarray(particles, float)
    n = len(particles)
    rng = rng if rng is not None else np.random.default_rng(0)
    f = Amcl(AmclConfig(min_particles=n, max_particles=n), OPEN_MAP, np.array([-1.0, 0.0, 1.0]), rng=rng,
             range_max=10.0)
    f.set_particles(particles, np.full(n, 1.0 / n) if weights is None else weights)
    return f
