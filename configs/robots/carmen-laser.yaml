# The robots of the corrected Radish CARMEN logs (Freiburg 079, Intel): a 180-degree SICK
# laser (180 or 360 beams, ranges to ~80 m, ~1 cm noise) and odometry, no compass, no
# landmarks. Tuned on those logs against maps built from them (docs/real-data.md, section 4):
# - max_range_m 30: the SICK sees the far end of a corridor, the only line across it that
#   fixes the position along it (10 m leaves the along-corridor position to odometry);
# - map_sigma_m 0.03: a built map's walls sit 2-3 cm from the hits (the corrected poses are
#   good to a few cm), so each matched line is given that much map uncertainty.
# Keys of each localizer: docs/localizers.md and docs/hough.md.
name: carmen-laser
description: differential-drive robot with a 180-degree SICK laser and odometry (CARMEN logs)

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
    kind: hough
    max_range_m: 30.0
    map_sigma_m: 0.03
