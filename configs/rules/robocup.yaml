# The paper's integration policy for RoboCup F-2000 (Iocchi & Nardi, section 6).
#
# Passive positioning (odometry + Hough map matching) runs all the time; the rules below
# say when an absolute fix is possible, necessary and convenient, and how to merge it.
# Rules are evaluated in order; when several fire, the strategy with the highest
# precedence wins (active > hold > passive), `use`/`ignore` accumulate (ignore wins), and
# merge/gate settings of later rules override earlier ones. See docs/rules.md.
name: robocup
description: >
  Passive Hough positioning with odometry; compass only when no robot is close; no
  repositioning while positioning to kick unless the error is larger than what the
  correction would introduce; active positioning after a crash, a kick restart or when lost.

defaults:
  strategy: passive
  use: all
  merge:
    # Every result is weighed by its covariance against the estimate's: a compass reading
    # (3 deg) barely moves a heading the Hough lines hold to a tenth of a degree, but it
    # holds the heading when no line is in view.
    default: {pose: inverse_covariance}
  gates:
    # A Hough fix that moves the robot by more than 0.5 m or 20 degrees is a large jump:
    # it is applied only after 3 consecutive cycles agree (the Hough grid is 10 cm, 3 deg).
    # One matched line is enough: a partial fix corrects only along that line's normal
    # (and the heading), which is still most of what a camera sees of a field.
    hough: {max_correction_m: 0.5, max_correction_deg: 20, confirmations: 3,
            min_quality: {hough.inliers: 15}}
    # Triangulation from poorly spread landmarks is not trusted.
    landmarks: {min_quality: "landmarks.used >= 2 and landmarks.gdop < 4.0"}

# When a hold ends, the correction the engine held back is applied at 0.5 m/s and 10 deg/s:
# the estimate shown never jumps (docs/rules.md, "The hold").
hold: {release: blend, rate_mps: 0.5, rate_dps: 10}

context:
  # Not a standard context key: the referee box's game phase, logged by some robots.
  game_phase: {type: str, default: playing, description: "referee game phase"}

rules:
  # Situation: the engine has no idea where the robot is (start without initial pose,
  # kidnapping detected). Localize actively, globally; nothing else matters.
  - name: lost-active
    description: the pose is unknown, so find it globally
    when: estimate.lost
    then: {strategy: active, stop: true}

  # Situation: a crash (paper, section 2: "crashes among robots are possible").
  # Odometry is unreliable for a while after it: localize actively for 2 s after the
  # crash flag was last seen, and accept large corrections at once.
  - name: crash-recovery
    description: for 2 s after a crash, take control and re-localize
    when: within(crash, 2.0) or odometry.jump
    then:
      strategy: active
      gates: {hough: {max_correction_m: 3.0, max_correction_deg: 180, confirmations: 1}}

  # Situation: a kick restart (the robot may have been moved by hand by the referee).
  # Carried a few metres to the restart spot, not pushed one metre as in a crash: the
  # hypotheses' prior around the old estimate is widened to 2 m / 90 deg (with the
  # crash's 1 m / 45 deg, seed 23 of the crashes scenario matched a view that fits several
  # places along the field to the one nearest the old estimate, 3.5 m off, for 10 s;
  # 5 m made most restarts slower, the view being ambiguous until the robot moves).
  - name: kick-restart-active
    description: a kick-off or free kick restart, the robot may have been carried
    when: kick_restart or game_phase in ['kickoff', 'free_kick']
    then:
      strategy: active
      displaced: {sigma_m: 2.0, sigma_deg: 90}
      gates: {default: {max_correction_m: 9.0, max_correction_deg: 180, confirmations: 1}}

  # Situation: "if there is a robot moving close around then do not consider compass
  # values" (paper, section 6). Hysteresis: keep ignoring it until 1 s after the robot
  # has gone (since() counts from the last cycle the robot was close).
  - name: no-compass-near-robots
    description: another robot's motors disturb the magnetic field
    when: since(nearest_robot_m < 1.0) < 1.0 or compass.disturbed
    then: {ignore: [compass]}

  # Situation: the compass disagrees wildly with a good estimate: it is disturbed even if
  # nobody said so (a robot we did not see, a metal goal).
  - name: compass-disagrees
    description: compass more than 45 degrees off a confident estimate
    when: compass.disagreement_deg > 45 and estimate.sigma_theta_deg < 10
    then: {ignore: [compass]}

  # Situation: the Hough match is ambiguous (symmetric field): its pose may be the
  # mirror image of the truth. Do not apply it in passive mode. While the engine
  # localizes actively (mode is the previous cycle's strategy) the ambiguity is what
  # its hypotheses resolve (compass, coloured landmarks): the candidates must reach it,
  # or a crash that goes on after a first confirmation could not be followed.
  - name: hough-ambiguous
    when: hough.ambiguous and mode != 'active'
    then: {ignore: [hough]}

  # Situation: positioning to kick the ball towards the opposite goal (paper, section 6):
  # do not re-position, unless the error is larger than what the correction would
  # introduce. The error we would correct is the estimate's position uncertainty; the
  # error a Hough fix introduces is its residual, at least the 10 cm grid. Behind the hold
  # the engine keeps estimating; once the correction it holds back reaches 5 cm the hold
  # ends and that correction is released at the rate of `hold:` above (nominal match with
  # two kick positionings, seed 2: worst error in the hold windows 6.4 -> 4.7 cm).
  - name: kick-positioning-hold
    description: keep the pose steady while lining up a kick
    when: >-
      task in ['kick_positioning', 'penalty']
      and estimate.sigma_pos_m < max(hough.residual_m, 0.10)
      and estimate.held_m < 0.05
    then: {strategy: hold}

  # Situation: no valid Hough fix for 5 s in a row while moving, and the estimate's own
  # uncertainty (the learnt odometry noise since the last fix) past 25 cm: odometry has
  # drifted more than tracking can be trusted to undo (parallel lines of a field or a
  # corridor are 0.5 m and more apart); go active (take control, look around, search
  # globally) until a fix with many inliers arrives. Active throws the estimate away, and
  # global matching needs two lines: on a laser scanning every 2 s, 5 s without a fix is
  # two or three scans, with the estimate still good to a few centimetres (CARMEN
  # edmonton: the time condition alone went active at 10 cm of uncertainty and 1.5 cm of
  # error, then found one line a scan for 60 s; seeds 2 and 3 15.8 and 18.9 -> 6.2 and 8.5 cm
  # RMSE; one family world moved, symmetric-field seed 2 2.45 -> 2.29 cm). latch() keeps the rule on from the set condition
  # until the reset condition.
  - name: long-without-fix
    description: odometry has drifted for too long without an absolute fix
    when: latch(held(not hough.valid, 5.0) and odometry.dist_since_fix_m > 1.0
                and estimate.sigma_pos_m > 0.25,
                hough.valid and hough.inliers >= 30)
    then: {strategy: active}

  # Situation: the robot has travelled far since the last fix: its error may exceed the
  # normal gate, so widen the gate with the distance travelled (10 % of it).
  - name: widen-gate-with-drift
    when: odometry.dist_since_fix_m > 3.0
    then:
      gates: {hough: {max_correction_m: "0.5 + 0.1 * odometry.dist_since_fix_m"}}
