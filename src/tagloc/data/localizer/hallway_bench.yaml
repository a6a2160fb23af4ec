# AMCL parameters of `tagloc bench amcl` on the peer's hallway log (all models, both modes),
# tuned away from ROS's defaults; the harness adds the per-configuration ones (model, particles,
# beams, gates). Why each value: the docstring of tagloc.bench.amcl and docs/amcl.md.
laser_likelihood_surface: true
odom_model_type: diff-corrected
odom_alpha1: 0.08
odom_alpha2: 0.08
odom_alpha3: 0.08
odom_alpha4: 0.08
