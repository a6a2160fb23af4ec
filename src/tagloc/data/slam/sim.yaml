# Preset for tagloc simulator mapping runs (tagloc simulate --route mapping): a 270 deg, 1081-beam,
# 10 m LiDAR at 40 Hz. Same as default.yaml except where noted; see docs/slam.md.
# A stronger pull of the refinement towards the odometry prediction: with the weaker default (1.0)
# the matcher stalls in the featureless west end of the cedri main hallway (2.5 m behind at the end).
ceres_translation_weight: 10.0
max_range: 10.0
