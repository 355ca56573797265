# An indoor robot with a 360-degree laser scanner and wheel odometry, no compass and no
# landmark detector (the CARMEN office logs). Its range points are matched with the Hough
# transform against the office map. Keys of each localizer: docs/localizers.md.
name: laser-office
description: differential-drive robot with a 360-degree laser and odometry, no compass

odometry:
  a1: 0.02
  a2: 0.001
  a3: 0.02
  a4: 0.0005
  max_linear_speed_mps: 1.0
  max_angular_speed_dps: 180.0

localizers:
  odometry:
    kind: odometry
  hough:
    kind: hough                 # Hough map matching of the laser's range points
    # global mode: also hypotheses from one wall and the points on the walls across it
    # (a 360-degree scan often sees the cross walls only as a few points, not as lines)
    global_sweep_dirs: 2
    # a global pose is reported when it explains at least 20 % of the points (default 30 %):
    # in an office, clutter in front of the walls and people can take half of a 360-degree
    # scan, and the true pose of such a scan explains only 24-29 % of its points (the
    # benchmark's scenes: bench/bench_hough.py, docs/hough.md)
    min_score: 0.2
    # the 3 best global candidates try each matched line's parallel neighbours in its
    # place: an occluder a few centimetres in front of a wall gives the stronger line
    global_swap_candidates: 3
