"""Waypoint graph routing and path following."""
