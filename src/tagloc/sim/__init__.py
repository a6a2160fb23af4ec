"""Simulator of the CeDRI hallways: world, robot, odometry, LiDAR, people, runs and logs."""
