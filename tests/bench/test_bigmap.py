"""tagloc bench bigmap's measuring step on a small building floor (the full 73 M-cell run is the benchmark)."""

import numpy as np

from tagloc.bench.bigmap import RESOLUTION, building, measure
from tagloc.filters.resampling import free_cell_index
from tagloc.maps import OccupancyGrid, load_map, save_map


def test_measure_a_small_floor(tmp_path):
    data = building(np.random.default_rng(3), 800, 1200)  # 40 m x 60 m: two rows of blocks
    assert set(np.unique(data)) == {-1, 0, 100}
    path = save_map(OccupancyGrid(data, RESOLUTION), tmp_path / "floor.yaml")
    s = measure(path, 5000, 0)
    assert (s["height"], s["width"], s["cells"]) == (800, 1200, 960000)
    assert s["free_cells"] == int(((data >= 0) & (data <= 25)).sum()) == free_cell_index(load_map(path).free).size
    for key in ("load_s", "distance_field_s", "surface_distance_field_s", "likelihood_field_s",
                "likelihood_field_surface_s", "free_index_s", "first_update_ms", "rss_peak_mb"):
        assert s[key] > 0, key
    # global localization starts with every particle, and KLD shrinks the set as the scans agree
    assert s["first_update_particles"] == 5000 and s["updates_at_max"] >= 1
    assert s["particles_after"] < 5000
    assert s["rss_peak_mb"] >= max(s["step_rss_peak_mb"].values())  # the updates count too
