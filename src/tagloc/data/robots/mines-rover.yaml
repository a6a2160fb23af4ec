# The Paris Mines rover of the BreezySLAM "Mines" logs (exp1.dat, exp2.dat; tagloc.io.mines.MinesRobot).
# It holds the physical properties of the robot and its laser that the log does not carry: the wheel geometry
# that turns encoder ticks into odometry, and the URG-04LX's beam geometry and mounting. No SLAM parameter is here.
# Sources: BreezySLAM examples/mines.py (wheel radius 77 mm, half axle 165 mm, 2000 ticks per revolution; laser
# offset 145 mm, which BreezySLAM adds along the robot's heading; detection margin 70 beams at each end) and the
# URG-04LX's own parameters (SCIP "PP": DMIN 20 mm, DMAX 5600 mm, 1024 steps per turn, steps 44..725, front 384).
# SI units: metres, radians. A YAML passed to `tagloc map --robot FILE` overrides any of these keys.

wheel_radius: 0.077              # [m]
half_axle: 0.165                 # [m] half the distance between the two wheels
ticks_per_revolution: 2000       # encoder ticks per wheel turn (fields 2 and 3 are cumulative ticks, left, right)
max_wheel_speed: 10.0            # [m/s] a tick step faster than this is a corrupt line (counter reset), not motion

beams: 682                       # ranges per line (fields 24..705, millimetres)
first_beam_angle: -2.0862138     # [rad] (-119.53 deg) beam 0 = step 44: (44 - 384) * 2 pi / 1024
beam_increment: 0.0061359232     # [rad] (0.3515625 deg) 2 pi / 1024, positive = counter-clockwise seen from above
detection_margin: 70             # beams not used at each end (upstream's margin; beams 0-52 never return, masked)
min_range: 0.02                  # [m] DMIN: readings 1..19 mm are the sensor's error codes; 0 is no return
max_range: 5.6                   # [m] DMAX
laser_x: 0.145                   # [m] laser ahead of the wheel axle's centre (base_link)
laser_y: 0.0                     # [m]
laser_yaw: 0.0                   # [rad]
