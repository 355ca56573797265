# A short match at 10 Hz from a random start that the log does not give: the engine starts
# active and asks the robot to look around until it has found itself. The closed-loop
# tests run it as it is; bench/bench_sim.py runs it 6 s long with pauses, for seeds 1-6.
name: closed-loop-test
map: configs/maps/robocup-f2000-1999.yaml
duration_s: 5.0
rate_hz: 10.0
seed: 5
start: {known: false}
behaviour: {kind: random_play, margin_m: 0.4}
other_robots: {count: 3}
sensors:
  camera: {rate_hz: 10, outlier_fraction: 0.1}
  compass: {rate_hz: 10, interference: {radius_m: 1.2, max_bias_deg: 40}}
  landmarks: {rate_hz: 5, range_sigma_frac: 0.05}
odometry: {scale_trans: 0.03, scale_rot: -0.02, drift_rad_per_m: 0.005}
context: {initial: {task: play}}
