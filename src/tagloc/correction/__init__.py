"""Marker-based correction of a particle filter: policies, consistency check, triggers."""
