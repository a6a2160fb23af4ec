"""Readers and writers: CARMEN logs, Kümmerle relations, TUM trajectories."""

from tagloc.io.carmen import CarmenLog, read_carmen
from tagloc.io.relations import Relations, read_relations
from tagloc.io.tum import read_tum, write_tum

__all__ = ["CarmenLog", "Relations", "read_carmen", "read_relations", "read_tum", "write_tum"]
