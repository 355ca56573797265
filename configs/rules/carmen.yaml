# Rules for replaying the real CARMEN office logs (a 180-degree laser and odometry, no
# compass): every Hough fix is an EKF update (information-weighted, refused by the EKF's
# own chi-square test beyond the 99 % quantile), so one wrong association moves the
# estimate by its weight, not all the way (the `hough` policy's `replace`).
# No extra gate: on the Freiburg log a correction gate (0.5 m / 10 deg, 3 confirmations)
# took the heading RMSE from 1.1 to 3.1 deg and a quality gate (matched >= 2,
# residual < 8 cm) to 1.9 deg: the fixes they refuse are good ones the EKF needs.
# One rule beyond that: a single short scan line that would turn the estimate by more than
# 45 deg. The synthetic odometry of these logs makes 20-40 deg heading errors in in-place
# turns, and one-line fixes with large corrections are usually right (they are what
# removes those errors), but one of few points can match a wall 50-90 deg off; then the
# engine searches globally (active) instead of following it.
# Two rules for the whole Freiburg log (item 10): a one-line fix of under 15 points is
# ignored when the estimate's heading is already known to 5 deg (in Freiburg's cluttered
# rooms such lines match walls 5-40 deg off; the next scan is 0.1-0.3 s away); and a fix
# of 3+ lines and 80+ points corrects the heading without the chi-square gate (heading
# first, then x and y through the gated EKF update): after a fast turn the prior is
# 10-17 deg off and the 3-dof gate refused such fixes for their position innovation.
# See docs/real-data.md, section 4 (items 7 and 10).
name: carmen
description: every Hough fix an EKF update, for offices and corridors (CARMEN logs)
defaults:
  strategy: passive
  use: [hough, odometry]
  merge:
    default: {pose: ekf}

rules:
  # No idea where the robot is (no initial pose, or the engine lost it): search globally.
  - name: lost-active
    when: estimate.lost
    then: {strategy: active, stop: true}

  # Several poses fit the scan equally well (symmetric rooms): do not apply it.
  - name: hough-ambiguous
    when: hough.ambiguous
    then: {ignore: [hough]}

  # A single short line (few points) that would turn the estimate by more than 45 deg:
  # not enough to trust, nor to ignore (the odometry may be that far off after a turn):
  # localize globally from the scans instead (Intel, seed 3, cycle 393: such a fix took
  # the heading error from 25 to 86 deg and the track was lost).
  - name: one-short-line-large-turn
    when: hough.matched == 1 and hough.inliers < 30 and abs(hough.correction_deg) > 45
    then: {strategy: active}

  # A one-line fix of few points while the heading is known to a few degrees: ignore it
  # (Freiburg seed 1, cycle 4394: 10 points took the heading error to 44 deg). With a
  # heading that uncertain (Intel's in-place turns) such fixes are needed and kept.
  - name: one-line-few-points
    when: >-
      hough.matched == 1 and hough.inliers < 15 and abs(hough.correction_deg) <= 45
      and estimate.sigma_theta_deg < 5
    then: {ignore: [hough]}

  # A fix of three or more lines and 80+ points: its heading is merged ungated (the
  # information-weighted average), then x and y by the gated EKF update (Freiburg seed 1,
  # cycles 1357, 3949: fixes 1 deg off refused with the prior 15-16 deg off).
  - name: full-fix-heading
    when: hough.matched >= 3 and hough.inliers >= 80
    then: {merge: {hough: {x: ekf, y: ekf, theta: inverse_covariance}}}
