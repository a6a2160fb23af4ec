"""Accuracy metrics for trajectories and maps."""

from tagloc.eval.relations import RelationErrors, match_times, relation_errors

__all__ = ["RelationErrors", "match_times", "relation_errors"]
