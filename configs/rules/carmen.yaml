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
# See docs/real-data.md, section 4 (item 7).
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
