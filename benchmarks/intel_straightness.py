"""Are the Intel map's side corridors bent? Fit lines and parabolas to their walls and to the path.

Reads a ``tagloc map`` output folder of the Intel log (``map.yaml``, ``trajectory.tum``) and, for
each side corridor, fits the occupied cells of its outer wall, of the curved boundary on its
inner side, and the trajectory inside it. It prints each fit's RMS about a straight line and the
sagitta (the middle's offset from the chord) of a fitted parabola. If SLAM bent a corridor, both
of its walls would bend by the same sagitta, since both are seen from the same poses.

    python benchmarks/intel_straightness.py /tmp/slam_bench/intel [--json out.json]

The boxes are in the frame of ``tagloc map`` on ``intel.clf.bz2`` (its first pose is the origin).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from tagloc.atomic import write_text_atomic
from tagloc.io import read_tum
from tagloc.maps import load_map

#: name, what, x range [m], y range [m]
BOXES = [
    ("east outer wall", "cells", (13.5, 14.4), (-17.0, -8.0)),
    ("east inner boundary", "cells", (11.0, 12.3), (-17.0, -6.5)),
    ("east corridor path", "path", (12.2, 13.6), (-17.0, -6.5)),
    ("west outer wall", "cells", (-7.2, -6.6), (-15.0, -10.0)),
    ("west inner boundary", "cells", (-6.0, -4.0), (-16.0, -5.0)),
    ("west corridor path", "path", (-6.7, -5.6), (-16.0, -5.0)),
]


def fit(xy: np.ndarray, xr, yr) -> dict:
    """Straight-line RMS and parabola sagitta [m] of the points (K, 2) inside the box, x as a function of y."""
    m = (xy[:, 0] >= xr[0]) & (xy[:, 0] <= xr[1]) & (xy[:, 1] >= yr[0]) & (xy[:, 1] <= yr[1])
    x, y = xy[m, 0], xy[m, 1]
    line = np.polyfit(y, x, 1)
    quad = np.polyfit(y, x, 2)
    half = 0.5 * (yr[1] - yr[0])
    return {"points": int(m.sum()), "line_rms_m": float(np.sqrt(np.mean((x - np.polyval(line, y)) ** 2))),
            "sagitta_m": float(quad[0] * half**2), "length_m": 2 * half}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="tagloc map output folder of the Intel log")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    grid = load_map(args.run / "map.yaml")
    _, poses = read_tum(args.run / "trajectory.tum")
    cells = grid.cell_to_world(*np.nonzero(grid.occupied))
    out = {}
    for name, what, xr, yr in BOXES:
        out[name] = fit(cells if what == "cells" else poses[:, :2], xr, yr)
        r = out[name]
        print(f"{name:22s} {r['points']:5d} points: line RMS {100 * r['line_rms_m']:5.1f} cm, "
              f"sagitta {100 * r['sagitta_m']:6.1f} cm over {r['length_m']:.0f} m")
    if args.json is not None:
        write_text_atomic(args.json, json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
