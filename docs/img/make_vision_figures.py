"""Make the figures of docs/vision.md: ``python docs/img/make_vision_figures.py``.

Writes docs/img/vision-frame.png (a rendered camera frame of the F-2000 field with the
extracted boundary points), vision-points.png (the same points on the map, top view),
vision-internal.png (a stripe image before and after undistortion with the calibrated
camera) and, when ../shared/data/torso21 is present, vision-torso21.png (line pixels
found on a real image).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fusion.geometry import transform_points  # noqa: E402
from fusion.maps import load_map  # noqa: E402
from fusion.vision.calib import calibrate_colors, calibrate_internal  # noqa: E402
from fusion.vision.camera import Camera, default_camera  # noqa: E402
from fusion.vision.extract import (  # noqa: E402
    ExtractConfig,
    detect,
    image_to_points,
    line_pixel_mask,
)
from fusion.vision.render import RobotObstacle, render_field, render_stripes  # noqa: E402

OUT = Path(__file__).resolve().parent
TORSO = ROOT.parent / "shared" / "data" / "torso21"


def frame_and_points() -> None:
    cam = default_camera()
    fm = load_map(ROOT / "configs" / "maps" / "robocup-f2000-1999.yaml")
    pose = (-1.6, -0.6, 0.5)
    img = render_field(cam, fm, pose, robots=[RobotObstacle(-0.2, 0.4)], line_width_m=0.125,
                       noise_sigma=6.0, rng=np.random.default_rng(4))
    pts = image_to_points(img, cam)
    pix, ok = cam.project(pts)
    over = img.copy()
    for i, j in pix[ok]:
        cv2.circle(over, (round(i), round(j)), 1, (0, 0, 255), -1)
    cv2.imwrite(str(OUT / "vision-frame.png"), np.hstack([img, over]))
    # top view: 100 px per metre
    s, w, h = 80.0, 9.6, 5.6
    top = np.full((int(h * s), int(w * s), 3), 255, np.uint8)

    def px(p: np.ndarray) -> tuple[int, int]:
        return (round(float(p[0] + w / 2) * s), round(float(h / 2 - p[1]) * s))

    for seg in fm.segments:
        color = (0, 0, 0) if seg.kind == "wall" else (0, 160, 0)
        cv2.line(top, px(np.array(seg.start)), px(np.array(seg.end)), color, 2)
    for p in transform_points(pose, pts):
        cv2.circle(top, px(p), 1, (0, 0, 255), -1)
    c = px(np.array(pose[:2]))
    tip = px(np.array(pose[:2]) + 0.4 * np.array([math.cos(pose[2]), math.sin(pose[2])]))
    cv2.circle(top, c, 6, (255, 0, 0), 2)
    cv2.line(top, c, tip, (255, 0, 0), 2)
    cv2.imwrite(str(OUT / "vision-points.png"), top)


def internal() -> None:
    cam = default_camera()
    imgs = [render_stripes(cam, a) for a in (0.0, math.pi / 2, math.pi / 4, -math.pi / 4)]
    res = calibrate_internal(cam.with_internal(0.0, (319.5, 239.5)), imgs)
    calib: Camera = res.camera
    # undistorted image: for each output pixel (ideal plane, same scale), the distorted pixel
    jj, ii = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
    ideal = np.stack([(ii.ravel() - calib.center_px[0]) * cam.pixel_size_mm[0],
                      (jj.ravel() - calib.center_px[1]) * cam.pixel_size_mm[1]], axis=1)
    src, _ = calib.ideal_to_distorted(ideal)
    mx = src[:, 0].reshape(cam.height, cam.width).astype(np.float32)
    my = src[:, 1].reshape(cam.height, cam.width).astype(np.float32)
    und = cv2.remap(imgs[2], mx, my, cv2.INTER_LINEAR, borderValue=128)
    pair = np.hstack([imgs[2], np.full((cam.height, 8), 255, np.uint8), und])
    cv2.imwrite(str(OUT / "vision-internal.png"), pair)


def torso21() -> None:
    if not TORSO.is_dir():
        return
    img = cv2.imread(str(TORSO / "segmentation_1_1.png"), cv2.IMREAD_COLOR)
    mask = cv2.imread(str(TORSO / "segmentation_1_0.png"), cv2.IMREAD_COLOR)[:, :, 0]
    line = mask == 127
    classes = calibrate_colors(img, {"green": mask >= 200, "white": line}, blur_px=5)
    base = default_camera()
    cam = Camera(img.shape[1], img.shape[0], base.focal_length_mm, base.pixel_size_mm, 0.0,
                 (img.shape[1] / 2, img.shape[0] / 2), base.mount_xyz, base.mount_rpy, classes)
    found = line_pixel_mask(detect(img, cam, ExtractConfig(blur_px=5)), img.shape[:2])
    vis = img.copy()
    vis[found & line] = (0, 255, 0)
    vis[found & ~line] = (0, 0, 255)
    vis[~found & line] = (255, 0, 0)
    cv2.imwrite(str(OUT / "vision-torso21.png"), cv2.resize(vis, (600, 450)))


if __name__ == "__main__":
    frame_and_points()
    internal()
    torso21()
    print("wrote", ", ".join(sorted(p.name for p in OUT.glob("vision-*.png"))))
