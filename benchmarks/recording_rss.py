"""Benchmark: peak memory (RSS) and speed of streaming a large recording through ``tagloc.io.recordings``.

Writes a ROS 1 bag of about ``--gb`` GB into ``--dir`` (10 Hz: a 1081-beam LaserScan, a 640×480
mono8 Image; 50 Hz Odometry), then reads every message back through ``Recording.replay`` in a fresh
process and reports that process's peak RSS, the bag size and the read rate. The bag is deleted
afterwards unless ``--keep``.

    python benchmarks/recording_rss.py --dir /tmp/rss --gb 1.0 --out /tmp/rss/summary.json
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tagloc.atomic import write_text_atomic

IMAGE_BYTES = 640 * 480


def write_bag(path: Path, gb: float) -> int:
    from tagloc.geometry import transform_from_se2
    from tagloc.io.bagwriter import RecordingWriter

    rng = np.random.default_rng(8380)
    image = rng.integers(0, 255, (480, 640), dtype=np.uint8)
    ranges = rng.uniform(0.1, 10.0, 1081).astype(np.float32)
    frames = int(gb * 1e9 / (IMAGE_BYTES + 4 * 1081))
    with RecordingWriter(path, "ros1") as w:
        w.tf(0.0, [("base_link", "laser", transform_from_se2([0.2, 0.0, 0.0])),
                   ("base_link", "camera", transform_from_se2([0.0, 0.0, 0.0]))], topic="/tf_static")
        for k in range(frames):
            t = 1.0 + 0.1 * k
            for j in range(5):
                w.odom(t + 0.02 * j, [0.01 * k, 0.0, 0.0])
            w.scan(t + 0.01, ranges, -2.35619, 0.004363, 0.06, 10.0)
            w.image(t + 0.015, image)
    return frames


def read_all(path: Path) -> dict:
    from tagloc.io.recordings import ReadStats, Recording

    t0 = time.perf_counter()
    stats = ReadStats()
    n = 0
    with Recording(path) as rec:
        for _ in rec.replay(["scan", "image"], stats=stats):
            n += 1
    wall = time.perf_counter() - t0
    return {"events": n, "read_s": wall, "reader": stats.as_dict(),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, required=True, help="scratch folder for the bag")
    ap.add_argument("--gb", type=float, default=1.0, help="bag size to write [GB] (default 1.0)")
    ap.add_argument("--out", type=Path, help="write the summary JSON here")
    ap.add_argument("--keep", action="store_true", help="keep the bag")
    ap.add_argument("--read", type=Path, help=argparse.SUPPRESS)  # the child process's job
    args = ap.parse_args()
    if args.read:
        print(json.dumps(read_all(args.read)))
        return 0
    args.dir.mkdir(parents=True, exist_ok=True)
    bag = args.dir / "large.bag"
    bag.unlink(missing_ok=True)
    t0 = time.perf_counter()
    frames = write_bag(bag, args.gb)
    write_s = time.perf_counter() - t0
    child = subprocess.run([sys.executable, __file__, "--dir", str(args.dir), "--read", str(bag)],
                           check=True, capture_output=True, text=True)
    result = json.loads(child.stdout)
    size = bag.stat().st_size
    summary = {"bag_bytes": size, "frames": frames, "write_s": write_s, **result,
               "read_mb_per_s": size / 1e6 / result["read_s"]}
    if not args.keep:
        bag.unlink()
    print(f"bag {size / 1e9:.2f} GB ({frames} scans + images): read {result['events']} events in "
          f"{result['read_s']:.1f} s ({summary['read_mb_per_s']:.0f} MB/s), peak RSS {result['peak_rss_mb']:.0f} MB")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
