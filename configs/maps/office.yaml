# An office-like floor for the global-mode benchmark and for a 360-degree laser robot.
#
# Not a real building: a convex outer hull of six walls (two of them slanted, at 45 and
# about 34 degrees), a corridor wall with a door, two room dividers with doors, a
# cabinet, and two free-standing partitions at about 37 and 60 degrees. It is built to
# be asymmetric: no rotation or reflection maps it onto itself, so a 360-degree scan
# has one true pose. Frame: origin at the south-west corner, +x east, +y north; metres.
name: office
description: >-
  Synthetic 14 x 9 m office floor: walls only, several angles, asymmetric
  (for global localization with a 360-degree laser).
segments:
  # Outer hull, counter-clockwise from the south-west corner.
  - {id: south, kind: wall, start: [0.0, 0.0], end: [14.0, 0.0]}
  - {id: east, kind: wall, start: [14.0, 0.0], end: [14.0, 6.0]}
  - {id: north_east, kind: wall, start: [14.0, 6.0], end: [11.0, 9.0]}   # 45 degrees
  - {id: north, kind: wall, start: [11.0, 9.0], end: [3.0, 9.0]}
  - {id: north_west, kind: wall, start: [3.0, 9.0], end: [0.0, 7.0]}     # about 34 degrees
  - {id: west, kind: wall, start: [0.0, 7.0], end: [0.0, 0.0]}
  # Corridor wall along y = 4, a door between x = 5 and 6.
  - {id: corridor_w, kind: wall, start: [0.0, 4.0], end: [5.0, 4.0]}
  - {id: corridor_e, kind: wall, start: [6.0, 4.0], end: [10.0, 4.0]}
  # Divider of the north rooms at x = 5, a door between y = 6.5 and 7.5.
  - {id: divider_n_low, kind: wall, start: [5.0, 4.0], end: [5.0, 6.5]}
  - {id: divider_n_high, kind: wall, start: [5.0, 7.5], end: [5.0, 9.0]}
  # Divider of the south rooms at x = 9.5, open above y = 2.8.
  - {id: divider_s, kind: wall, start: [9.5, 0.0], end: [9.5, 2.8]}
  # A cabinet in the south-west room (two faces).
  - {id: cabinet_n, kind: wall, start: [2.0, 1.5], end: [3.2, 1.5]}
  - {id: cabinet_e, kind: wall, start: [3.2, 1.5], end: [3.2, 2.1]}
  # Free-standing partitions.
  - {id: partition_ne, kind: wall, start: [10.5, 5.5], end: [12.5, 7.0]}  # about 37 degrees
  - {id: partition_n, kind: wall, start: [7.0, 6.0], end: [8.0, 7.732]}   # 60 degrees
