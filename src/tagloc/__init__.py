"""tagloc: AMCL on a LiDAR map, corrected by fiducial markers on the ceiling."""

__version__ = "0.1.0"
