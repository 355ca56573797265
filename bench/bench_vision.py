"""Benchmark of the vision range sensor (issue 8): accuracy, calibration, speed, real images.

Targets (docs/vision.md):
- rendered 640x480 images of the shipped fields from the shipped camera: extracted points
  within 3 m lie within 3 cm (median) of the true lines;
- internal calibration recovers k1 within 5 % and the centre within 2 px;
- external calibration recovers the mount within 1 cm and 0.5 deg from 8 points with
  0.5 px noise (worst of 50 noisy trials);
- one 640x480 frame through the whole chain <= 10 ms median;
- torso21 real images: line-pixel precision and recall >= 0.8 (colour classes tuned on the
  same images' masks: optimistic).

Run: ``.venv/bin/python -m bench vision`` (or ``python bench/bench_vision.py``).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # pragma: no cover - when run as a script
    sys.path.insert(0, str(ROOT))

from fusion.geometry import point_segment_distance, transform_points  # noqa: E402
from fusion.maps import load_map  # noqa: E402
from fusion.types import FieldMap  # noqa: E402
from fusion.vision.calib import (  # noqa: E402
    calibrate_colors,
    calibrate_external,
    calibrate_internal,
)
from fusion.vision.camera import Camera, default_camera  # noqa: E402
from fusion.vision.extract import (  # noqa: E402
    ExtractConfig,
    detect,
    image_to_points,
    line_pixel_mask,
)
from fusion.vision.render import RobotObstacle, render_field, render_stripes  # noqa: E402

TORSO = ROOT.parent / "shared" / "data" / "torso21"
MAPS = {"robocup-f2000-1999": 0.125, "spl-2020": 0.05}  # map -> rendered line width, m


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def _poses(fm: FieldMap, n: int, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    xmin, ymin, xmax, ymax = fm.bounds()
    return [
        (float(rng.uniform(xmin + 0.8, xmax - 0.8)), float(rng.uniform(ymin + 0.6, ymax - 0.6)),
         float(rng.uniform(-math.pi, math.pi)))
        for _ in range(n)
    ]


def bench_accuracy_and_speed(cam: Camera) -> list[np.ndarray]:
    rng = np.random.default_rng(8)
    frames: list[np.ndarray] = []
    for name, width in MAPS.items():
        path = ROOT / "configs" / "maps" / f"{name}.yaml"
        fm = load_map(path)
        errs = []
        counts = []
        for pose in _poses(fm, 8, rng):
            robots = [RobotObstacle(pose[0] + 1.5 * math.cos(pose[2] + 0.3),
                                    pose[1] + 1.5 * math.sin(pose[2] + 0.3))]
            img = render_field(cam, fm, pose, robots=robots, line_width_m=width,
                               noise_sigma=6.0, rng=rng)
            frames.append(img)
            pts = image_to_points(img, cam)
            near = np.hypot(pts[:, 0], pts[:, 1]) <= 3.0
            counts.append(int(near.sum()))
            if near.any():
                errs.append(point_segment_distance(transform_points(pose, pts[near]), fm.seg_start,
                                                   fm.seg_end).min(axis=1))
        e = np.concatenate(errs) if errs else np.array([np.inf])
        med = float(np.median(e))
        print(f"  {name} (lines {width * 100:.1f} cm, 8 poses, noise 6, one robot): "
              f"{int(np.sum(counts))} points within 3 m; error median {med * 100:.2f} cm, "
              f"p90 {np.percentile(e, 90) * 100:.2f} cm  target median <= 3 cm  "
              f"{_verdict(med <= 0.03)}")
    return frames


def bench_speed(cam: Camera, frames: list[np.ndarray]) -> None:
    times, ref = [], []
    for _ in range(3):
        for img in frames:
            t0 = time.perf_counter()
            image_to_points(img, cam)
            t1 = time.perf_counter()
            cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
            t2 = time.perf_counter()
            times.append(t1 - t0)
            ref.append(t2 - t1)
    med = float(np.median(times)) * 1e3
    r = float(np.median(ref)) * 1e3
    print(f"  whole chain, 640x480: median {med:.2f} ms over {len(times)} frames "
          f"({med / r:.1f}x one cv2.cvtColor BGR->HSV of {r:.2f} ms)  target <= 10 ms  "
          f"{_verdict(med <= 10.0)}")


def bench_internal(cam: Camera) -> None:
    rng = np.random.default_rng(1)
    imgs = []
    for n, a in enumerate((0.0, math.pi / 2, math.pi / 4, -math.pi / 4)):
        img = render_stripes(cam, a, offset_mm=0.1 * n).astype(np.float64)
        imgs.append(np.clip(img + rng.normal(0.0, 3.0, img.shape), 0, 255).astype(np.uint8))
    start = cam.with_internal(0.0, ((cam.width - 1) / 2.0, (cam.height - 1) / 2.0))
    t0 = time.perf_counter()
    res = calibrate_internal(start, imgs)
    dt = time.perf_counter() - t0
    k_err = abs(res.k1 - cam.k1) / abs(cam.k1)
    c_err = math.hypot(res.center_px[0] - cam.center_px[0], res.center_px[1] - cam.center_px[1])
    print(f"  internal: 4 stripe images (noise 3 grey levels), {res.chains} lines, "
          f"{res.points} points, {dt:.2f} s; straightness RMS {res.rms_before_px:.2f} -> "
          f"{res.rms_after_px:.2f} px")
    print(f"    k1 {res.k1:.5f} (true {cam.k1:.5f}): error {k_err * 100:.2f} %  "
          f"target <= 5 %  {_verdict(k_err <= 0.05)}")
    print(f"    centre ({res.center_px[0]:.2f}, {res.center_px[1]:.2f}) (true "
          f"{cam.center_px[0]:.1f}, {cam.center_px[1]:.1f}): error {c_err:.2f} px  "
          f"target <= 2 px  {_verdict(c_err <= 2.0)}")


def bench_external(cam: Camera) -> None:
    ground = np.array([[0.8, -0.3], [0.8, 0.35], [1.2, 0.0], [1.6, -0.7], [1.6, 0.7],
                       [2.2, -0.4], [2.5, 0.6], [3.0, 0.0]])
    pix, _ = cam.project(ground)
    rng = np.random.default_rng(2)
    pos_err, ang_err = [], []
    start = cam.with_mount((0.05, 0.05, 0.45), (0.05, 0.3, 0.1))
    for _ in range(50):
        res = calibrate_external(start, pix + rng.normal(0.0, 0.5, pix.shape), ground)
        pos_err.append(float(np.linalg.norm(np.subtract(res.xyz, cam.mount_xyz))))
        ang_err.append(math.degrees(float(np.max(np.abs(np.subtract(res.rpy, cam.mount_rpy))))))
    pe, ae = np.array(pos_err), np.array(ang_err)
    print("  external: 8 ground points 0.8-3 m, 0.5 px noise, 50 trials")
    print(f"    position error median {np.median(pe) * 100:.2f} cm, worst {pe.max() * 100:.2f} cm"
          f"  target <= 1 cm  {_verdict(pe.max() <= 0.01)}")
    print(f"    angle error median {np.median(ae):.3f} deg, worst {ae.max():.3f} deg  "
          f"target <= 0.5 deg  {_verdict(ae.max() <= 0.5)}")


def bench_torso21(cam: Camera) -> None:
    if not TORSO.is_dir():
        print(f"  torso21: {TORSO} not found, skipped")
        return
    cfg = ExtractConfig(blur_px=5)
    for n in (1, 2):
        raw = cv2.imread(str(TORSO / f"segmentation_{n}_1.png"), cv2.IMREAD_COLOR)
        raw_mask = cv2.imread(str(TORSO / f"segmentation_{n}_0.png"), cv2.IMREAD_COLOR)
        if raw is None or raw_mask is None:
            print(f"  torso21 image {n}: cannot be read, skipped")
            continue
        img = np.asarray(raw, dtype=np.uint8)
        mask = np.asarray(raw_mask, dtype=np.uint8)[:, :, 0]
        line = mask == 127
        classes = calibrate_colors(img, {"green": mask >= 200, "white": line}, blur_px=5)
        c = Camera(img.shape[1], img.shape[0], cam.focal_length_mm, cam.pixel_size_mm, 0.0,
                   (img.shape[1] / 2.0, img.shape[0] / 2.0), cam.mount_xyz, cam.mount_rpy,
                   classes)
        found = line_pixel_mask(detect(img, c, cfg), img.shape[:2])
        tp = int(np.count_nonzero(found & line))
        n_found, n_line = int(np.count_nonzero(found)), int(np.count_nonzero(line))
        prec = tp / max(n_found, 1)
        rec = tp / max(n_line, 1)
        # the same within 2 px (a detected pixel within 2 px of a mask line pixel counts)
        near_line = cv2.dilate(line.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        near_found = cv2.dilate(found.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        prec2 = int(np.count_nonzero(found & near_line)) / max(n_found, 1)
        rec2 = int(np.count_nonzero(line & near_found)) / max(n_line, 1)
        g, w = classes
        print(f"  torso21 image {n} ({img.shape[1]}x{img.shape[0]}): green h[{g.h_lo},{g.h_hi}] "
              f"s[{g.s_lo},{g.s_hi}] v[{g.v_lo},{g.v_hi}], white h[{w.h_lo},{w.h_hi}] "
              f"s[{w.s_lo},{w.s_hi}] v[{w.v_lo},{w.v_hi}] (tuned on this image's mask)")
        print(f"    line pixels: precision {prec:.3f} {_verdict(prec >= 0.8)}, recall {rec:.3f} "
              f"{_verdict(rec >= 0.8)}  target >= 0.8 each; within 2 px: precision "
              f"{prec2:.3f}, recall {rec2:.3f}")


def main() -> None:
    """Print every figure with its target and PASS/FAIL."""
    cam = default_camera()
    print("vision range sensor (shipped camera configs/cameras/default.yaml)")
    frames = bench_accuracy_and_speed(cam)
    bench_speed(cam, frames)
    bench_internal(cam)
    bench_external(cam)
    bench_torso21(cam)


if __name__ == "__main__":
    main()
