# Localizer parameters of the CeDRI experiments, global localization (S3, S4, S4+).
# ROS amcl names; everything not listed keeps the default of `tagloc dump-config`.
# Why each value: docs/experiments.md ("AMCL parameters").
min_particles: 500
max_particles: 10000
laser_model_type: likelihood_field
laser_max_beams: 60
laser_sigma_hit: 0.1
laser_z_hit: 0.9
laser_z_rand: 0.1
laser_likelihood_max_dist: 2.0
laser_likelihood_surface: true
odom_model_type: diff-corrected
update_min_d: 0.1
update_min_a: 0.1
resample_interval: 1
recovery_alpha_slow: 0.001
recovery_alpha_fast: 0.1
odom_alpha1: 0.05
odom_alpha2: 0.05
odom_alpha3: 0.05
odom_alpha4: 0.05
