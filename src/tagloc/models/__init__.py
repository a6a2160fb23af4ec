"""Motion and laser models of ROS amcl, and the marker sensor model."""

from tagloc.models.beam import BeamModel
from tagloc.models.lidar import LASER_MODELS, LaserSetup
from tagloc.models.likelihood import LikelihoodFieldModel, LikelihoodFieldProbModel
from tagloc.models.motion import ODOM_MODELS, odom_delta, sample_motion

__all__ = [
    "LASER_MODELS",
    "ODOM_MODELS",
    "BeamModel",
    "LaserSetup",
    "LikelihoodFieldModel",
    "LikelihoodFieldProbModel",
    "odom_delta",
    "sample_motion",
]
