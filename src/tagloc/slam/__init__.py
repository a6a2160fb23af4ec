"""2-D laser graph SLAM: submaps, scan matching, loop closure, sparse pose graph."""

from tagloc.slam.config import SlamConfig
from tagloc.slam.mapper import SlamResult, run_slam

__all__ = ["SlamConfig", "SlamResult", "run_slam"]
