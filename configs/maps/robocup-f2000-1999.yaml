# The RoboCup F-2000 (middle-size league) field of 1999, as modelled by Iocchi & Nardi,
# "Hough transform-based self-localization" (section 5, fig. 4): seven segments, the four
# boards a, e, f, g and the three lines b, c, d, plus the landmarks their section 6 uses
# (the poles of the two goals and the four corners of the field).
#
# Frame (docs/conventions.md): origin at the field centre, +x towards the yellow goal,
# +y to the left of a robot looking along +x. Metres. "n"/"s" in ids mean +y/-y,
# "e"/"w" mean +x/-x.
#
# Where each number comes from, and how sure it is:
# - Field 9.0 m x 5.0 m inside the boards (x = +-4.5, y = +-2.5): RoboCup-99 middle-size
#   rules as we remember them (the earlier 1997/98 field was 8.22 m x 4.57 m, nine
#   ping-pong tables). The same numbers are in the project's interface contract.
#   Fairly sure; not checked against the 1999 rule text (not available here).
# - Goals 2.0 m wide between the posts (posts at y = +-1.0), on the end boards
#   (x = +-4.5): RoboCup-99 rules as remembered. Fairly sure of the width; the post
#   positions are the posts' centres, their 0.05-0.1 m thickness is ignored.
# - Goal colours: yellow at +x, blue at -x. Which team attacks which goal changes from
#   game to game; this map fixes yellow at +x as the contract's example does.
# - Which segment is which letter: fig. 4 is not available. The contract's example fixes
#   a (the board at y = -2.5) and c (the centre line). We read the letters as going
#   a (board, -y side), b, c, d (the three lines across the field, -x to +x),
#   e (board, +y side), f and g (the end boards at +x and -x). UNCERTAIN.
# - Lines b and d: we take them to be the front lines of the two penalty areas, 1.0 m in
#   front of the goal lines (x = +-3.5) and 3.0 m wide (y = +-1.5). UNCERTAIN: both the
#   choice of line and its dimensions (not in the paper; our memory of the 1999 rules).
# - The end boards f and g are modelled over the full width, goal mouths included (the
#   paper models four boards, not six). The goal interior, 0.6 m or so behind the mouth,
#   is not modelled.
# - Corners: the meeting points of the boards (shape L). The field's 45-degree corner
#   pieces, if the 1999 field had them, are not modelled (the paper counts four boards).
name: robocup-f2000-1999
description: >-
  RoboCup F-2000 (middle-size) field of 1999, as in Iocchi & Nardi fig. 4:
  four boards a, e, f, g; three lines b, c, d; blue and yellow goal posts; four corners.
segments:
  - {id: a, kind: wall, start: [-4.5, -2.5], end: [4.5, -2.5]}   # board, right (-y) side
  - {id: b, kind: line, start: [-3.5, -1.5], end: [-3.5, 1.5]}   # blue penalty area front (uncertain)
  - {id: c, kind: line, start: [0.0, -2.5], end: [0.0, 2.5]}     # centre line
  - {id: d, kind: line, start: [3.5, -1.5], end: [3.5, 1.5]}     # yellow penalty area front (uncertain)
  - {id: e, kind: wall, start: [-4.5, 2.5], end: [4.5, 2.5]}     # board, left (+y) side
  - {id: f, kind: wall, start: [4.5, -2.5], end: [4.5, 2.5]}     # end board behind the yellow goal line
  - {id: g, kind: wall, start: [-4.5, -2.5], end: [-4.5, 2.5]}   # end board behind the blue goal line
landmarks:
  # Goal posts: "left" and "right" as seen by a robot looking along +x (left = +y).
  - {id: goal_yellow_left, kind: goal_post, position: [4.5, 1.0], color: yellow}
  - {id: goal_yellow_right, kind: goal_post, position: [4.5, -1.0], color: yellow}
  - {id: goal_blue_left, kind: goal_post, position: [-4.5, 1.0], color: blue}
  - {id: goal_blue_right, kind: goal_post, position: [-4.5, -1.0], color: blue}
  # The four corners of the field, where the boards meet.
  - {id: corner_ne, kind: corner, position: [4.5, 2.5], shape: L}
  - {id: corner_se, kind: corner, position: [4.5, -2.5], shape: L}
  - {id: corner_nw, kind: corner, position: [-4.5, 2.5], shape: L}
  - {id: corner_sw, kind: corner, position: [-4.5, -2.5], shape: L}
