"""Particle filters: AMCL with KLD-sampling, low-variance resampling and recovery."""

from tagloc.filters.amcl import Amcl, AmclConfig, Estimate
from tagloc.filters.resampling import systematic_resample

__all__ = ["Amcl", "AmclConfig", "Estimate", "systematic_resample"]
