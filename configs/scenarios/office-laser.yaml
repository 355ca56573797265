# A 360-degree laser robot driving about the office-like map (walls at several angles):
# 360 beams at 10 Hz, 1 cm range noise, 8 m range; two people-sized robots walk about and
# shadow some beams. No camera, compass or landmarks. Keys: docs/simulator.md.
name: office-laser
description: Office map, 360-degree laser (360 beams, 1 cm noise), random driving, two walkers.
map: configs/maps/office.yaml
duration_s: 60.0
rate_hz: 30.0
seed: 6
start:
  std: [0.05, 0.05, 0.05]
robot:
  radius_m: 0.25
  max_speed_mps: 0.6
  max_turn_dps: 90.0
behaviour:
  kind: random_play
  margin_m: 0.25
  pause_s: [0.0, 0.5]
other_robots:
  count: 2
  radius_m: 0.2
  speed_mps: 0.5
  margin_m: 0.2
sensors:
  laser:
    rate_hz: 10.0
    beams: 360
    fov_deg: 360.0
    min_range_m: 0.05
    max_range_m: 8.0
    range_sigma_m: 0.01
odometry:
  scale_trans: 0.02
  scale_rot: -0.015
  drift_rad_per_m: 0.004
  trans_sigma: 0.005
  lateral_sigma: 0.002
  rot_sigma: 0.01
  rot_sigma_per_m: 0.003
context:
  nearest_robot: false
