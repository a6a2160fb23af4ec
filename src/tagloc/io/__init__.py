"""Readers and writers: CARMEN logs, Kümmerle relations, TUM trajectories."""

from tagloc.io.carmen import CarmenLog, read_carmen
from tagloc.io.mines import MinesLog, MinesRobot, load_robot, read_mines
from tagloc.io.relations import Relations, read_relations
from tagloc.io.tum import read_tum, write_tum

__all__ = ["CarmenLog", "MinesLog", "MinesRobot", "Relations", "load_robot", "read_carmen", "read_mines",
           "read_relations", "read_tum", "write_tum"]
