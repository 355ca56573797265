# Rules for replaying the real CARMEN office logs (a 180-degree laser and odometry, no
# compass): every Hough fix is an EKF update (information-weighted, refused by the EKF's
# own chi-square test beyond the 99 % quantile), so one wrong association moves the
# estimate by its weight, not all the way (the `hough` policy's `replace`).
# No extra gate: on the Freiburg log a correction gate (0.5 m / 10 deg, 3 confirmations)
# took the heading RMSE from 1.1 to 3.1 deg and a quality gate (matched >= 2,
# residual < 8 cm) to 1.9 deg: the fixes they refuse are good ones the EKF needs.
# See docs/real-data.md, section 4.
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
