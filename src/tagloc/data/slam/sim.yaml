# Preset for tagloc simulator mapping runs (tagloc simulate --route mapping): a 270 deg, 1081-beam,
# 10 m LiDAR at 40 Hz. Same as default.yaml except for the keys below; see docs/slam.md.
# A stronger pull of the refinement towards the odometry prediction suits the simulator's accurate
# odometry: on the cedri mapping run it gives 1.4 cm trajectory RMS and marker 0 at 1.05 cm, against
# 3.5 cm and 7.1 cm with default.yaml.
ceres_translation_weight: 10.0
max_range: 10.0
# The simulator's robot (the Magni preset of tagloc.sim.robot): wheel slip of 2 mm/√m per wheel, so the
# travel (the mean of the two wheels) is good to 1.4 mm/√m; its track is 0.33 m. Wheel odometry's travel
# then enters the graph along the heading and across it (docs/slam.md, *Markers in the graph*).
odometry_travel_sigma: 0.0014
odometry_track: 0.33
