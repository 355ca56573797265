# The RoboCup Standard Platform League (SPL) field of the 2020 rules: field lines only
# (the SPL field has no walls), the goal posts, and the L/T/X line intersections.
#
# Frame (docs/conventions.md): origin at the field centre, +x towards one goal, +y to the
# left of a robot looking along +x. Metres. In ids "n"/"s" mean +y/-y and "e"/"w" mean
# +x/-x. The field is symmetric: both goals are white (no colour on the goal posts), so
# a pose and its half-turn about the centre look the same to every sensor of this map.
#
# Where each number comes from. "Rules" = the RoboCup SPL rule book 2020, section 1 (the
# field figure and its table of dimensions), as we know it: its text was not at hand when
# this file was written. "B-Human" = the B-Human team's field configuration for the
# "indoor SPL field 2020", which gives positions of line centres; it agrees with every x
# value below (goal line 4.5, goal area 3.9, penalty area 2.85, goal post 4.525).
# - field length 9.0 m (goal lines at x = +-4.5), width 6.0 m (touchlines at
#   y = +-3.0): rules, B-Human. Sure.
# - penalty area 1.65 m deep x 4.0 m wide (front line at x = +-2.85, side lines at
#   y = +-2.0): rules; depth also B-Human. Fairly sure of the 4.0 m width.
# - goal area 0.6 m deep x 2.2 m wide (front line at x = +-3.9, side lines at y = +-1.1):
#   rules; depth also B-Human. Fairly sure of the 2.2 m width.
# - centre circle diameter 1.5 m (radius 0.75 m): rules. Fairly sure. Drawn as a regular
#   16-gon with its vertices on the circle (at 0, 22.5, 45... degrees, so the two points
#   where the centre line crosses it are vertices), rounded to 0.1 mm: the chords are
#   at most r * (1 - cos(pi / 16)) = 14.4 mm inside the true circle, less than half
#   the 50 mm line width.
# - line centres: every coordinate is the centre of a 50 mm wide line (rules: line
#   width), as in B-Human. UNCERTAIN by up to 25 mm: whether the rule book's figures
#   measure to line centres or to line edges.
# - goal posts: inner width of the goal 1.5 m, posts 0.1 m in diameter, so the post
#   centres are at y = +-0.8 (rules: goal width and post diameter); x = +-4.525, the
#   post centre 25 mm behind the goal line centre (B-Human). UNCERTAIN by a few cm.
# - not in the map: the penalty marks (100 mm crosses 1.3 m in front of the goal
#   lines, x = +-3.2) and the centre mark; they are not intersections of field lines,
#   and the map format has no kind for them.
name: spl-2020
description: >-
  RoboCup SPL field (2020 rules): 9 x 6 m, penalty and goal areas, centre line and
  circle (16 chords), white goal posts, the 24 L/T/X line intersections.
segments:
  # The outer lines.
  - {id: touchline_n, kind: line, start: [-4.5, 3.0], end: [4.5, 3.0]}
  - {id: touchline_s, kind: line, start: [-4.5, -3.0], end: [4.5, -3.0]}
  - {id: goal_line_e, kind: line, start: [4.5, -3.0], end: [4.5, 3.0]}
  - {id: goal_line_w, kind: line, start: [-4.5, -3.0], end: [-4.5, 3.0]}
  - {id: centre_line, kind: line, start: [0.0, -3.0], end: [0.0, 3.0]}
  # Penalty areas: 1.65 m deep, 4.0 m wide.
  - {id: penalty_area_e_front, kind: line, start: [2.85, -2.0], end: [2.85, 2.0]}
  - {id: penalty_area_e_n, kind: line, start: [2.85, 2.0], end: [4.5, 2.0]}
  - {id: penalty_area_e_s, kind: line, start: [2.85, -2.0], end: [4.5, -2.0]}
  - {id: penalty_area_w_front, kind: line, start: [-2.85, -2.0], end: [-2.85, 2.0]}
  - {id: penalty_area_w_n, kind: line, start: [-4.5, 2.0], end: [-2.85, 2.0]}
  - {id: penalty_area_w_s, kind: line, start: [-4.5, -2.0], end: [-2.85, -2.0]}
  # Goal areas: 0.6 m deep, 2.2 m wide.
  - {id: goal_area_e_front, kind: line, start: [3.9, -1.1], end: [3.9, 1.1]}
  - {id: goal_area_e_n, kind: line, start: [3.9, 1.1], end: [4.5, 1.1]}
  - {id: goal_area_e_s, kind: line, start: [3.9, -1.1], end: [4.5, -1.1]}
  - {id: goal_area_w_front, kind: line, start: [-3.9, -1.1], end: [-3.9, 1.1]}
  - {id: goal_area_w_n, kind: line, start: [-4.5, 1.1], end: [-3.9, 1.1]}
  - {id: goal_area_w_s, kind: line, start: [-4.5, -1.1], end: [-3.9, -1.1]}
  # Centre circle, radius 0.75 m: 16 chords, counter-clockwise from (0.75, 0).
  - {id: centre_circle_00, kind: line, start: [0.75, 0.0], end: [0.6929, 0.287]}
  - {id: centre_circle_01, kind: line, start: [0.6929, 0.287], end: [0.5303, 0.5303]}
  - {id: centre_circle_02, kind: line, start: [0.5303, 0.5303], end: [0.287, 0.6929]}
  - {id: centre_circle_03, kind: line, start: [0.287, 0.6929], end: [0.0, 0.75]}
  - {id: centre_circle_04, kind: line, start: [0.0, 0.75], end: [-0.287, 0.6929]}
  - {id: centre_circle_05, kind: line, start: [-0.287, 0.6929], end: [-0.5303, 0.5303]}
  - {id: centre_circle_06, kind: line, start: [-0.5303, 0.5303], end: [-0.6929, 0.287]}
  - {id: centre_circle_07, kind: line, start: [-0.6929, 0.287], end: [-0.75, 0.0]}
  - {id: centre_circle_08, kind: line, start: [-0.75, 0.0], end: [-0.6929, -0.287]}
  - {id: centre_circle_09, kind: line, start: [-0.6929, -0.287], end: [-0.5303, -0.5303]}
  - {id: centre_circle_10, kind: line, start: [-0.5303, -0.5303], end: [-0.287, -0.6929]}
  - {id: centre_circle_11, kind: line, start: [-0.287, -0.6929], end: [0.0, -0.75]}
  - {id: centre_circle_12, kind: line, start: [0.0, -0.75], end: [0.287, -0.6929]}
  - {id: centre_circle_13, kind: line, start: [0.287, -0.6929], end: [0.5303, -0.5303]}
  - {id: centre_circle_14, kind: line, start: [0.5303, -0.5303], end: [0.6929, -0.287]}
  - {id: centre_circle_15, kind: line, start: [0.6929, -0.287], end: [0.75, 0.0]}
landmarks:
  # Goal posts (white, so no colour: the two goals look the same).
  - {id: goal_post_en, kind: goal_post, position: [4.525, 0.8]}
  - {id: goal_post_es, kind: goal_post, position: [4.525, -0.8]}
  - {id: goal_post_wn, kind: goal_post, position: [-4.525, 0.8]}
  - {id: goal_post_ws, kind: goal_post, position: [-4.525, -0.8]}
  # L: the field corners.
  - {id: corner_ne, kind: corner, position: [4.5, 3.0], shape: L}
  - {id: corner_se, kind: corner, position: [4.5, -3.0], shape: L}
  - {id: corner_nw, kind: corner, position: [-4.5, 3.0], shape: L}
  - {id: corner_sw, kind: corner, position: [-4.5, -3.0], shape: L}
  # T: the centre line meets the touchlines.
  - {id: centre_t_n, kind: corner, position: [0.0, 3.0], shape: T}
  - {id: centre_t_s, kind: corner, position: [0.0, -3.0], shape: T}
  # X: the centre line crosses the centre circle.
  - {id: centre_x_n, kind: corner, position: [0.0, 0.75], shape: X}
  - {id: centre_x_s, kind: corner, position: [0.0, -0.75], shape: X}
  # T: the penalty area side lines meet the goal lines.
  - {id: penalty_t_en, kind: corner, position: [4.5, 2.0], shape: T}
  - {id: penalty_t_es, kind: corner, position: [4.5, -2.0], shape: T}
  - {id: penalty_t_wn, kind: corner, position: [-4.5, 2.0], shape: T}
  - {id: penalty_t_ws, kind: corner, position: [-4.5, -2.0], shape: T}
  # L: the front corners of the penalty areas.
  - {id: penalty_l_en, kind: corner, position: [2.85, 2.0], shape: L}
  - {id: penalty_l_es, kind: corner, position: [2.85, -2.0], shape: L}
  - {id: penalty_l_wn, kind: corner, position: [-2.85, 2.0], shape: L}
  - {id: penalty_l_ws, kind: corner, position: [-2.85, -2.0], shape: L}
  # T: the goal area side lines meet the goal lines.
  - {id: goal_area_t_en, kind: corner, position: [4.5, 1.1], shape: T}
  - {id: goal_area_t_es, kind: corner, position: [4.5, -1.1], shape: T}
  - {id: goal_area_t_wn, kind: corner, position: [-4.5, 1.1], shape: T}
  - {id: goal_area_t_ws, kind: corner, position: [-4.5, -1.1], shape: T}
  # L: the front corners of the goal areas.
  - {id: goal_area_l_en, kind: corner, position: [3.9, 1.1], shape: L}
  - {id: goal_area_l_es, kind: corner, position: [3.9, -1.1], shape: L}
  - {id: goal_area_l_wn, kind: corner, position: [-3.9, 1.1], shape: L}
  - {id: goal_area_l_ws, kind: corner, position: [-3.9, -1.1], shape: L}
