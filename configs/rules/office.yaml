# An indoor robot with a 360-degree laser (range points for Hough map matching) and wheel
# odometry, no compass, no landmarks: the CARMEN office logs.
name: office
description: laser Hough matching with odometry, for offices and corridors
defaults:
  strategy: passive
  # Only what the robot has; anything else is never applied.
  use: [hough, odometry]
  merge:
    default: {pose: inverse_covariance}
  gates:
    # Offices are rectilinear: a wrong match is usually off by a corridor width or 90
    # degrees, so a large jump needs 3 agreeing scans.
    hough: {max_correction_m: 0.4, max_correction_deg: 15, confirmations: 3,
            min_quality: "hough.matched >= 2 and hough.inliers >= 40 and hough.residual_m < 0.08"}

rules:
  # Situation: no idea where the robot is (no initial pose, or the engine lost it).
  - name: lost-active
    when: estimate.lost
    then: {strategy: active, stop: true}

  # Situation: a long corridor, or symmetric rooms: the match is ambiguous (only the
  # position across the corridor is observed, or several rooms fit). Do not apply it.
  - name: hough-ambiguous
    when: hough.ambiguous
    then: {ignore: [hough]}

  # Situation: people walking close by hide the walls and add points that match nothing.
  - name: crowd-nearby
    description: someone within 0.8 m; the scan is mostly legs
    when: nearest_robot_m < 0.8
    then: {ignore: [hough]}

  # Situation: no usable scan match for 10 s while driving: odometry has drifted;
  # re-localize globally until a strong match comes back (hysteresis with latch()).
  - name: long-without-fix
    when: latch(held(not hough.valid, 10.0) and odometry.dist_since_fix_m > 2.0,
                hough.valid and hough.inliers >= 80)
    then: {strategy: active}

  # Situation: a wheel slip or a bump (odometry jump): accept a large correction at once.
  - name: odometry-jump
    when: within(odometry.jump, 1.0)
    then:
      gates: {hough: {max_correction_m: 2.0, max_correction_deg: 90, confirmations: 1}}
