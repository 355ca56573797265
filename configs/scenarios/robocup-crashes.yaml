# Crashes and other surprises: two crashes announced by the context (crash: true), one
# that is not, a silent kidnap (the robot is carried elsewhere, nothing in the log says
# so), a kick restart (the robot is placed at the kick-off spot and waits, the context
# says kick_restart: true) and task changes. Odometry never sees any displacement.
# Keys: docs/simulator.md.
name: robocup-crashes
description: "RoboCup F-2000 1999 field: flagged and unflagged crashes, a silent kidnap, a kick restart, task changes."
map: configs/maps/robocup-f2000-1999.yaml
duration_s: 75.0
rate_hz: 30.0
seed: 4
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
events:
  - {kind: crash, t: 10.0, displacement_m: 0.8, rotation_deg: 40.0, flagged: true}
  - {kind: task, t: 18.0, task: kick_positioning}
  - {kind: task, t: 22.0, task: play}
  - {kind: crash, t: 25.0, displacement_m: 1.0, rotation_deg: -45.0, flagged: true}
  - {kind: crash, t: 35.0, displacement_m: 0.5, rotation_deg: 25.0, flagged: false}
  - {kind: kidnap, t: 45.0}
  - {kind: kick_restart, t: 58.0, to: {x: -0.8, y: 0.0, heading_deg: 0.0}, wait_s: 2.0}
  - {kind: crash, t: 68.0, displacement_m: 0.7, rotation_deg: 30.0, duration_s: 0.2}
