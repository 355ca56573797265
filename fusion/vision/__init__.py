"""The vision front end: range points on the ground from camera images.

Vision is not a localizer: it turns an ``image`` record into the ``range_points`` the
localizers match (the paper's section 4). Its modules:

- :mod:`fusion.vision.camera`: the camera model (distortion, mount, HSV colour classes)
  and the camera file;
- :mod:`fusion.vision.calib`: internal, external and colour calibration;
- :mod:`fusion.vision.extract`: image to ground points (classify, correlate, pair,
  project);
- :mod:`fusion.vision.render`: synthetic camera images of a map, for the tests, the
  benchmark and the figures.

This package is the only importer of OpenCV (``cv2``); its public names are importable
from here (``from fusion.vision import Camera``).
"""

from fusion.vision.calib import (
    ExternalResult,
    InternalResult,
    calibrate_colors,
    calibrate_external,
    calibrate_internal,
    edge_chains,
    fit_color_class,
)
from fusion.vision.camera import (
    DEFAULT_CAMERA_PATH,
    R_BODY_OPTICAL,
    Camera,
    CameraFile,
    ColorClass,
    camera_to_yaml,
    default_camera,
    load_camera,
    rpy_from_matrix,
    rpy_matrix,
    save_camera,
)
from fusion.vision.extract import (
    Detections,
    ExtractConfig,
    classify,
    detect,
    field_top,
    image_record_points,
    image_to_points,
    line_pixel_mask,
    points_from_detections,
    read_image,
)
from fusion.vision.render import (
    DEFAULT_BOARD_HEIGHT_M,
    DEFAULT_LINE_WIDTH_M,
    Palette,
    RobotObstacle,
    render_field,
    render_stripes,
)

__all__ = [
    "DEFAULT_BOARD_HEIGHT_M",
    "DEFAULT_CAMERA_PATH",
    "DEFAULT_LINE_WIDTH_M",
    "R_BODY_OPTICAL",
    "Camera",
    "CameraFile",
    "ColorClass",
    "Detections",
    "ExternalResult",
    "ExtractConfig",
    "InternalResult",
    "Palette",
    "RobotObstacle",
    "calibrate_colors",
    "calibrate_external",
    "calibrate_internal",
    "camera_to_yaml",
    "classify",
    "default_camera",
    "detect",
    "edge_chains",
    "field_top",
    "fit_color_class",
    "image_record_points",
    "image_to_points",
    "line_pixel_mask",
    "load_camera",
    "points_from_detections",
    "read_image",
    "render_field",
    "render_stripes",
    "rpy_from_matrix",
    "rpy_matrix",
    "save_camera",
]
