"""Ceiling fiducial markers: camera model, detection, marker pose, database, robot pose (Algorithm 1)."""
