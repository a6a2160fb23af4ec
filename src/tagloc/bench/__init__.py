"""Benchmark harnesses behind ``tagloc bench``: they time the core and save JSON (study layer)."""
