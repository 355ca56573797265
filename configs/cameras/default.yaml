# The shipped default camera of the vision range sensor (format: interface.md, camera
# file; guide: docs/vision.md). A 640x480 colour camera with a 3.6 mm lens and 5.6 um
# pixels (about 55 x 42 degrees), mild barrel distortion, 0.6 m above the ground on the
# robot's centre, pitched 0.45 rad (26 degrees) down: it sees the ground from about
# 0.55 m to the horizon. Calibrate your own with `fusion vision calibrate-internal`,
# `calibrate-external` and `calibrate-colors`.
image_size: [640, 480]
focal_length_mm: 3.6
pixel_size_mm: [0.0056, 0.0056]
distortion: {k1: 0.025, center_px: [322.0, 237.0]}
mount:
  xyz: [0.0, 0.0, 0.6]
  rpy: [0.0, 0.45, 0.0]
colors:
  green: {h: [35, 85], s: [60, 255], v: [40, 255]}
  white: {h: [0, 179], s: [0, 60], v: [170, 255]}
