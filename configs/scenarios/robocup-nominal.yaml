# A one-minute RoboCup F-2000 match, nominal conditions: the robot plays at random on the
# 1999 field, three other robots move about (occluding lines and boards, adding points of
# their own), the camera-like range sensor sees lines and board bases through a 90-degree
# field of view up to 4 m with 0.3 deg per-frame pitch jitter and 10 % outliers, the
# compass is disturbed near other robots, odometry has a few percent systematic error.
# Keys: docs/simulator.md.
name: robocup-nominal
description: RoboCup F-2000 1999 field, random play, three other robots, 10 % outliers.
map: configs/maps/robocup-f2000-1999.yaml
duration_s: 60.0
rate_hz: 30.0
seed: 1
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
  pause_s: [0.0, 1.0]
other_robots:
  count: 3
  radius_m: 0.25
  speed_mps: 0.5
sensors:
  camera:
    rate_hz: 30.0
    fov_deg: 90.0
    min_range_m: 0.3
    max_range_m: 4.0
    height_m: 0.8
    pitch_jitter_deg: 0.3
    pixel_sigma_deg: 0.05
    spacing_m: 0.05
    outlier_fraction: 0.10
  compass:
    rate_hz: 10.0
    sigma_deg: 1.0
    interference: {radius_m: 1.2, max_bias_deg: 40.0}
  landmarks:
    rate_hz: 5.0
    fov_deg: 90.0
    max_range_m: 5.0
    bearing_sigma_deg: 1.0
    range_sigma_frac: 0.05
odometry:
  scale_trans: 0.03
  scale_rot: -0.02
  drift_rad_per_m: 0.005
  trans_sigma: 0.005
  lateral_sigma: 0.002
  rot_sigma: 0.01
  rot_sigma_per_m: 0.003
context:
  initial: {task: play}
