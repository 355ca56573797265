# The nominal match's shape with denser records than the control loop usually gets (the
# speed target of issue 19): five minutes, a context record almost every cycle (the
# nearest robot's distance at 30 Hz to 2 mm: it changes nearly every cycle), the compass
# at 10 Hz, the landmarks at 5 Hz, the camera's points at 15 Hz. `python -m bench engine`
# replays it for its throughput and Engine.step figures. Keys: docs/simulator.md.
name: robocup-dense
description: RoboCup F-2000 1999 field, five minutes, context every cycle, camera 15 Hz.
map: configs/maps/robocup-f2000-1999.yaml
duration_s: 300.0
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
    rate_hz: 15.0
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
  nearest_robot_rate_hz: 30.0
  nearest_robot_resolution_m: 0.002
