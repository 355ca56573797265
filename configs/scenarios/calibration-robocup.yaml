# A calibration session on the RoboCup F-2000 1999 field (fusion calibrate, docs/calibration.md):
# the robot plays at random for two minutes while three other robots move about, with sensor
# noise two to three times what configs/robots/paper-f2000.yaml assumes (a noisier robot than
# the hand-written file): compass 7 deg with a 5 deg bias and interference within 1.5 m,
# landmark bearings 4 deg and ranges 3 cm + 15 %, camera pitch jitter 0.6 deg, and odometry
# errors three times the nominal scenario's. The calibration round trip recovers these
# figures from the log (tests/calibrate/test_calibrate.py, bench/bench_calibrate.py).
# Keys: docs/simulator.md.
name: calibration-robocup
description: RoboCup F-2000 1999 field, random play, noisy sensors for the calibration round trip.
map: configs/maps/robocup-f2000-1999.yaml
duration_s: 120.0
rate_hz: 30.0
seed: 11
start:
  pose: {x: -2.0, y: 0.0, heading_deg: 0.0}
  std: [0.05, 0.05, 0.05]
robot:
  radius_m: 0.25
  max_speed_mps: 0.8
  max_turn_dps: 120.0
behaviour:
  kind: random_play
  margin_m: 0.4
  pause_s: [0.0, 0.5]
other_robots:
  count: 3
  radius_m: 0.25
  speed_mps: 0.5
sensors:
  camera:
    rate_hz: 10.0
    fov_deg: 90.0
    min_range_m: 0.3
    max_range_m: 4.0
    height_m: 0.8
    pitch_jitter_deg: 0.6
    pixel_sigma_deg: 0.05
    spacing_m: 0.05
    outlier_fraction: 0.10
  compass:
    rate_hz: 10.0
    sigma_deg: 7.0
    bias_deg: 5.0
    interference: {radius_m: 1.5, max_bias_deg: 50.0}
  landmarks:
    rate_hz: 5.0
    fov_deg: 90.0
    max_range_m: 5.0
    bearing_sigma_deg: 4.0
    range_sigma_m: 0.03
    range_sigma_frac: 0.15
odometry:
  scale_trans: 0.04
  scale_rot: -0.03
  drift_rad_per_m: 0.01
  trans_sigma: 0.015
  lateral_sigma: 0.006
  rot_sigma: 0.03
  rot_sigma_per_m: 0.01
context:
  initial: {task: play}
