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
# One rule for the whole Freiburg log (item 10): a fix of 3+ lines and 80+ points corrects
# the heading without the chi-square gate (heading first, then x and y through the gated
# EKF update): after a fast turn the prior is 10-17 deg off and the 3-dof gate refused
# such fixes for their position innovation. Item 10's other rule (ignore a one-line fix
# of under 15 points while the heading is known to 5 deg) is gone since the robot's Hough
# fixes are refined with every range point (item 12): without it every seed of both logs
# is better (e.g. Freiburg seed 1 0.860 -> 0.852 deg, Intel seed 1 0.705 -> 0.653 deg).
# See docs/real-data.md, section 4 (items 7, 10 and 12).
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

  # The scans and the estimate disagree: fewer than 15 % of a scan's points lie within
  # 5 cm of the map at the estimate (or at the Hough fix near it), and no scan of the last
  # second was explained better. Tracked, a scan of these logs is 20-70 % explained in
  # its 1st percentile (Freiburg 079 0.45, fhw 0.20, Seattle 0.69); 1-2 m off, 1-8 % in
  # median. Relocalize globally at once, not after the EKF has refused nine fixes (a
  # minute on a log with a scan every 5 s). Chosen on freiburg-079, fhw and seattle. An
  # estimate set 2 m off a third into the log is back in 1.9 s (Freiburg), 5.1 s (fhw),
  # 6.9 s (Intel), 92 s (Seattle: a wrong track there explains 20-50 % of each scan).
  - name: scans-unexplained
    when: hough.explained < 0.15 and since(hough.explained >= 0.15) > 1.0
    then: {strategy: active, displaced: {sigma_m: 3.0, sigma_deg: 45.0}, stop: true}

  # The same, relative to this log: the scans explain under half of what they usually do
  # here (hough.explained_usual: the 5th percentile the engine learned from the fixes it
  # applied while tracking, after 30 of them), and no scan of the last second did better.
  # Tracked, no scan of the nine CARMEN logs falls under 0.71 of it (fhw; the others
  # 0.79-0.93); 2 m off, 0.2-0.6 of it. 0.5 was chosen on freiburg-079, intel, fhw and
  # seattle; the held-out logs' tracked minimum (0.79) supports it. A cluttered building
  # whose tracked scans explain 30 % needs no threshold of its own. A wrong track that
  # explains over half of it (Seattle 2 m off: 0.51-0.58 of it for five scans) is left to
  # the engine's challenger: a scan under 0.8 of it is matched globally beside the track,
  # and a pose explaining 0.2 more on two scans in a row replaces the estimate
  # (docs/engine.md, "The challenger"; Seattle's 2-m shift 61.6 -> 10.8 s).
  - name: scans-below-usual
    when: >-
      hough.explained < 0.5 * hough.explained_usual
      and since(hough.explained >= 0.5 * hough.explained_usual) > 1.0
    then: {strategy: active, displaced: {sigma_m: 3.0, sigma_deg: 45.0}, stop: true}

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

  # A fix of three or more lines and 80+ points: its heading is merged ungated (the
  # information-weighted average), then x and y by the gated EKF update (Freiburg seed 1,
  # cycles 1357, 3949: fixes 1 deg off refused with the prior 15-16 deg off).
  - name: full-fix-heading
    when: hough.matched >= 3 and hough.inliers >= 80
    then: {merge: {hough: {x: ekf, y: ekf, theta: inverse_covariance}}}
