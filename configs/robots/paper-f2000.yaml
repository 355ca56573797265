# The robot of Iocchi & Nardi's paper (RoboCup F-2000, a Pioneer with a colour camera):
# range points extracted from the camera image (boards and lines) matched with the Hough
# transform, an electronic compass, the Pioneer's odometry, and triangulation on the goal
# poles and field corners (section 6).
#
# This is also the default robot of `fusion run` (no --robot): every localizer reports
# NONE in a cycle without its data, so a log without compass or landmark records, or one
# with a 360-degree laser's range points instead of the camera's, is fine.
# Keys of each localizer: docs/localizers.md.
name: paper-f2000
description: Pioneer with a camera-based range sensor, compass and odometry (Iocchi & Nardi)

odometry:                       # the engine's error model (four-alpha) and speed limits
  a1: 0.01                      # rotation noise from rotation      (rad^2 / rad^2)
  a2: 0.0005                    # rotation noise from translation   (rad^2 / m^2)
  a3: 0.01                      # translation noise from translation (m^2 / m^2)
  a4: 0.0001                    # translation noise from rotation   (m^2 / rad^2)
  max_linear_speed_mps: 1.5     # faster than this in one cycle is an odometry jump
  max_angular_speed_dps: 300.0
  # the odometry's systematic error (measured / true), applied to every increment and
  # estimated online from the engine's corrections within the prior's widths
  # (docs/engine.md, "Self-calibrating odometry")
  systematic: {trans_scale: 1.0, rot_scale: 1.0, drift_per_m: 0.0}
  self_calibrate: {enabled: true, trans_scale_sigma: 0.05, rot_scale_sigma: 0.05,
                   drift_sigma_per_m: 0.03}

localizers:                     # merged in this order
  odometry:
    kind: odometry              # jump detection, distance/time since the last fix
  hough:
    kind: hough                 # Hough map matching of the range points (camera or laser)
    # The range noise is learned from the fixes' residuals (range_noise: learned, the
    # default; docs/hough.md, "Noise from the data"): this is only the prior of the shared
    # scale error of a frame's ranges (a camera's per-frame pitch error), worth 2 learning
    # fixes (range_noise_prior_fixes).
    # A laser's log takes it to about 0.003 within a second or two of scans; the camera's
    # logs to 0.04-0.09. max_range_m is left at the default 30 m, beyond the camera's
    # points and within a laser's (docs/hough.md).
    range_sigma_rel: 0.03
    # refine: auto (the default): once the learned scale error of a frame's ranges is a
    # laser's (under 2 %), every fix is refined with all the points near the map's
    # segments; a camera's frames, whose ranges share a pitch error, keep the line match
    # (docs/hough.md, step 9)
  landmarks:
    kind: landmarks             # goal poles and corners seen by the camera
    bearing_sigma_deg: 1.5
    range_sigma_rel: 0.08       # ranges from the camera: 8 % of the distance
    range_sigma_min_m: 0.05
  compass:
    kind: compass
    offset_deg: 0.0             # compass heading + offset = heading in the field frame
    sigma_deg: 3.0              # both learnt from the readings from here (docs/localizers.md)
    gate_sigma: 2.75
    turn_gate_deg: 6.0
    turn_window_s: 5.0
