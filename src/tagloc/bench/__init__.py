"""Benchmark harnesses behind ``tagloc bench``: the AMCL log replay and the marker detection timings."""
