# The robots of the corrected Radish CARMEN logs (Freiburg 079, Intel): a 180-degree SICK
# laser (180 or 360 beams, ranges to ~80 m, ~1 cm noise) and odometry, no compass, no
# landmarks. Tuned on those logs against maps built from them (docs/real-data.md, section 4):
# - max_range_m 30: the SICK sees the far end of a corridor, the only line across it that
#   fixes the position along it (10 m leaves the along-corridor position to odometry);
# - min_votes 6, min_relative 0, max_peaks 80: that far wall is 10-15 m away, where the
#   beams are 10 cm apart and its ~20 points split over two or three Hough cells (about 8
#   votes); with min_votes 10 and min_relative 0.05 it was never found, and the corridor
#   walls' side lobes filled the 40 peaks. Found, it fixes the position along the corridor
#   (Freiburg, cycles 140-200: 24 cm of drift became under 10 cm);
# - map_sigma_m 0.03: a built map's walls sit 2-3 cm from the hits (the corrected poses are
#   good to a few cm), so each matched line is given that much map uncertainty;
# - line_sigma_m 0.02, map_sigma_deg 0.5: each scan line gets the angle error of a wall that
#   is not straight (2 line_sigma_m^2 / length^2), so short lines weigh less, and each
#   matched line 0.5 deg of model error (a built map's segment and the part of the wall a
#   scan sees differ); map_sigma_deg 1.0 without line_sigma_m left Freiburg's heading at
#   1.10 deg. This set-up lost Intel's seed 3 until the map got its corner steps and the
#   rule file its one-line-turn rule (docs/real-data.md, section 4, item 7).
# - max_angle_diff_deg stays off (0): an absolute angle gate loses the track in turns.
# - heading_vote_sigma_deg 10 (15 before item 9): when the prior's heading is that
#   uncertain (Intel's in-place turns between scans 3.4 s apart, odometry 20-40 deg off),
#   the heading is also found first from the lines' angles and tracking runs again from
#   there (a full fix with more points on matched lines wins): Intel's heading RMSE 1.735
#   -> 1.372 deg on 700 cycles (item 8); on the full logs 10 also catches priors of 10-15
#   deg (Freiburg seed 1, cycle 4394; Intel seed 3, cycle 628; item 9).
# - odometry: twice the variances of the importer's synthetic model (a1 0.01, a2 0.0005,
#   a3 0.01, a4 0.0001) to cover its 1 % scale error, which the four alphas cannot express;
#   the importer's own alphas (1x) lost Intel more often (11.6 against 9.5 cm RMSE).
# - jump_margin_m 0.2, jump_margin_deg 60: the corrected logs have consecutive scans
#   0.01-0.05 s apart whose poses differ by up to 8 cm and 43 deg (Intel: about 12 such
#   pairs per seed, most after cycle 700; the time stamps are not the acquisition times),
#   so the odometry between them is no jump; taken as one, the pose was held, the heading
#   left 30 deg off, and Intel's seed 3 lost its track at cycle 871 (docs/real-data.md,
#   section 4, item 9). With the margins, a jump is a motion 20 cm or 60 deg beyond what
#   the speed limits allow in one cycle.
# - refine: true (the default is auto, which refines once the learned range scale error
#   is a laser's): the Hough fix (or, with none, the prior) refined with every range
#   point near a map segment (point-to-segment Gauss-Newton; the defaults: pairing reach
#   0.3 m down to 5 cm, Huber 3 cm; refine_sigma_m 0.19, a point's effective sigma,
#   in place of the default covariance from the data, docs/hough.md step 9). In the
#   cluttered rooms the line match rests on 2-4 short lines a few degrees off their
#   walls: on the whole logs
#   (with carmen.yaml's rules) Freiburg's heading RMSE 1.46 -> 0.79 deg and position
#   4.1 -> 3.1 cm, Intel's 1.07 -> 0.95 deg and 6.9 -> 3.4 cm (docs/real-data.md,
#   section 4, item 12).
# - explained_tol_m 0.05: every tracking report carries the fraction of the scan's points
#   within 5 cm of the map at the estimate (Report.explained, hough.explained in the
#   rules); carmen.yaml relocalizes globally when it collapses (docs/real-data.md).
# Keys of each localizer: docs/localizers.md and docs/hough.md.
name: carmen-laser
description: differential-drive robot with a 180-degree SICK laser and odometry (CARMEN logs)

odometry:
  # The systematic error is estimated online, jointly with the pose (the robot's
  # defaults): these logs scan every 1.5-5 s, and the cross-covariance of the calibration
  # and the pose carries what the odometry got wrong between two scans, however far apart
  # (fhw seed 1, every 2,000 cycles: 1.000-1.007 / 1.010-1.021 / -0.013 to -0.016 rad/m
  # against the drift odometry's draw 1.001 / 1.018 / -0.0142). Off, acapulco's heading
  # drift bends the track in its hall until it is lost at 670 s (docs/real-data.md,
  # section 3b).
  self_calibrate: {enabled: true}
  # The random error's alphas below are scaled by what the fixes' innovations show
  # (docs/engine.md, "The odometry's random error, learnt from the fixes"): on the nine
  # logs (seed 1) the position RMSE falls on eight (2.34 -> 2.04 cm on acapulco, 1.75 ->
  # 1.56 on edmonton, held out) and rises on freiburg-079 (2.42 -> 2.69 cm); csail's
  # heading 1.74 -> 1.09 deg.
  learn_noise: {enabled: true}
  a1: 0.02
  a2: 0.001
  a3: 0.02
  a4: 0.0005
  max_linear_speed_mps: 1.0
  max_angular_speed_dps: 180.0
  jump_margin_m: 0.2
  jump_margin_deg: 60.0

localizers:
  odometry:
    kind: odometry
  hough:
    kind: hough
    max_range_m: 30.0
    min_votes: 6
    min_relative: 0.0
    max_peaks: 80
    map_sigma_m: 0.03
    map_sigma_deg: 0.5
    line_sigma_m: 0.02
    heading_vote_sigma_deg: 10.0
    refine: true
    # the fixed effective point sigma tuned on these logs: with the default covariance from
    # the data (docs/hough.md step 9) the nine logs give 1.61-2.51 cm instead of 1.58-2.27
    # (held out too: edmonton 1.62 -> 1.86, acapulco 2.12 -> 2.51 cm)
    refine_sigma_m: 0.19
    explained_tol_m: 0.05
