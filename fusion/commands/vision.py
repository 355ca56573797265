"""``fusion vision``: calibrate the camera of the vision range sensor and extract range points.

Sub-commands (docs/vision.md has the step-by-step guide):

- ``calibrate-internal IMAGES... --out CAM.yaml [--camera START.yaml]``: ``k1`` and the
  distortion centre from images of straight parallel lines.
- ``calibrate-external --camera CAM.yaml --points POINTS.yaml --out CAM.yaml``: the
  mount from image points of known ground points.
- ``calibrate-colors --camera CAM.yaml --image IMG --mask MASK --label NAME=V ...
  [--region NAME=X0,Y0,X1,Y1 ...] --out CAM.yaml``: HSV colour classes from labelled
  pixels.
- ``extract --camera CAM.yaml --image IMG.png [--out POINTS.json]``: the ground points
  on green-white boundaries, ``{"points": [[x, y], ...]}`` in the robot frame, metres.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fusion.commands.common import add_actions, add_command
from fusion.errors import InputError, reading
from fusion.outputs import safe_outputs
from fusion.vision.calib import calibrate_colors, calibrate_external, calibrate_internal
from fusion.vision.camera import Camera, default_camera, load_camera, save_camera
from fusion.vision.extract import ExtractConfig, image_to_points, read_image
from fusion.yamlio import load_yaml, validate

__all__ = ["load_correspondences", "parse_label", "parse_region", "register", "run"]


def parse_label(text: str) -> tuple[str, int, int]:
    """``NAME=V`` or ``NAME=LO:HI`` (mask grey values, 0-255) -> ``(name, lo, hi)``."""
    name, sep, value = text.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        lo_s, _, hi_s = value.partition(":")
        lo, hi = int(lo_s), int(hi_s or lo_s)
        if not 0 <= lo <= hi <= 255:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected NAME=V or NAME=LO:HI with 0 <= LO <= HI <= 255, got {text!r}"
        ) from None
    return name, lo, hi


def parse_region(text: str) -> tuple[str, int, int, int, int]:
    """``NAME=X0,Y0,X1,Y1`` (pixels, corners included) -> ``(name, x0, y0, x1, y1)``."""
    name, sep, value = text.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        x0, y0, x1, y1 = (int(v) for v in value.split(","))
        if x1 < x0 or y1 < y0 or min(x0, y0) < 0:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected NAME=X0,Y0,X1,Y1 with 0 <= X0 <= X1 and 0 <= Y0 <= Y1, got {text!r}"
        ) from None
    return name, x0, y0, x1, y1


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class _Correspondence(_Strict):
    pixel: tuple[float, float]
    ground: tuple[float, float]


class _CorrespondenceFile(_Strict):
    points: list[_Correspondence] = Field(min_length=4)


def load_correspondences(path: str) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
    """Read ``points: [{pixel: [i, j], ground: [x, y]}, ...]`` (at least 4).

    Returns pixels (N, 2) in pixels and ground points (N, 2) in the ``base`` frame, metres.

    Raises
    ------
    InputError
        At ``file:line:col: key: message`` for any bad key or value.
    """
    doc = load_yaml(path)
    model = validate(doc, _CorrespondenceFile)
    pix = np.array([c.pixel for c in model.points], dtype=np.float64)
    ground = np.array([c.ground for c in model.points], dtype=np.float64)
    return pix, ground


def _image(path: str) -> np.ndarray[Any, Any]:
    try:
        with reading(path):
            return read_image(path)
    except ValueError:
        raise InputError.single(path, 0, 0, "(file)", "not an image OpenCV can read") from None


def _check_size(camera: Camera, img: np.ndarray[Any, Any], path: str) -> None:
    if img.shape[:2] != (camera.height, camera.width):
        raise InputError.single(
            path, 0, 0, "(file)",
            f"image is {img.shape[1]}x{img.shape[0]}, the camera's is "
            f"{camera.width}x{camera.height}",
        )


def register(sub: Any) -> None:
    """Add the ``vision`` parser and its sub-commands to the ``fusion`` sub-parsers."""
    p = add_command(sub, "vision", run, "camera calibration and range points from images")
    vs = add_actions(p, "vision_command", "VISION_COMMAND")

    pi = vs.add_parser("calibrate-internal", help="k1 and distortion centre from line images")
    pi.add_argument("images", nargs="+", metavar="IMAGE",
                    help="images of a drawing of straight, non-crossing lines")
    pi.add_argument("--camera", metavar="CAM",
                    help="starting camera file (default: the shipped camera, resized to "
                    "the images, centre in the middle, k1 = 0)")
    pi.add_argument("--out", required=True, metavar="OUT", help="camera file to write")
    pi.set_defaults(run=_safe(run_internal))

    pe = _camera_to_camera(vs, "calibrate-external", "camera mount from known ground points",
                           run_external)
    pe.add_argument("--points", required=True, metavar="POINTS",
                    help="YAML: points: [{pixel: [i, j], ground: [x, y]}, ...]")

    pc = _camera_to_camera(vs, "calibrate-colors", "HSV colour classes from labelled pixels",
                           run_colors)
    pc.add_argument("--image", required=True, metavar="IMAGE", help="colour image")
    pc.add_argument("--mask", metavar="MASK", help="label image (grey values) for --label")
    pc.add_argument("--label", action="append", default=[], type=parse_label,
                    metavar="NAME=V[:HI]", help="class NAME is the mask pixels of grey V..HI")
    pc.add_argument("--region", action="append", default=[], type=parse_region,
                    metavar="NAME=X0,Y0,X1,Y1", help="class NAME includes this rectangle")
    pc.add_argument("--blur", type=int, default=0, metavar="PX",
                    help="Gaussian blur kernel (odd) before sampling, as extract --blur")
    pc.add_argument("--no-refine", action="store_true",
                    help="keep the percentile boxes (no F1 refinement)")

    px = vs.add_parser("extract", help="ground points on green-white boundaries of an image")
    px.add_argument("--camera", required=True, metavar="CAM", help="camera file")
    px.add_argument("--image", required=True, metavar="IMG", help="image file")
    px.add_argument("--out", metavar="POINTS", help="JSON file to write (default: stdout)")
    px.add_argument("--blur", type=int, default=0, metavar="PX",
                    help="Gaussian blur kernel (odd) before classification")
    px.set_defaults(run=_safe(run_extract))


def _camera_to_camera(vs: Any, name: str, help_text: str,
                      entry: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
    """A calibration sub-command: reads ``--camera``, writes the calibrated one to ``--out``."""
    p: argparse.ArgumentParser = vs.add_parser(name, help=help_text)
    p.add_argument("--camera", required=True, metavar="CAM", help="camera file")
    p.add_argument("--out", required=True, metavar="OUT", help="camera file to write")
    p.set_defaults(run=_safe(entry))
    return p


def _safe(entry: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """``entry`` writing ``--out`` through :func:`fusion.outputs.safe_outputs`: never over
    one of its inputs, renamed into place when it succeeded (``args.write_to`` is the
    temporary file)."""
    def safe(args: argparse.Namespace) -> int:
        inputs = {k: getattr(args, k.lstrip("-"), None)
                  for k in ("--camera", "--points", "--image", "--mask")}
        inputs.update({f"IMAGE ({p})": p for p in getattr(args, "images", None) or ()})
        with safe_outputs({"--out": args.out}, inputs) as outs:
            args.write_to = outs["--out"]
            status = entry(args)
            if status != 0:
                outs.discard()
        return status
    return safe


def run(args: argparse.Namespace) -> int:
    """The vision range sensor: calibrate a camera (internal, external, colours) and
    extract ground points from an image.
    """
    entry = {
        "calibrate-internal": run_internal,
        "calibrate-external": run_external,
        "calibrate-colors": run_colors,
        "extract": run_extract,
    }[args.vision_command]
    return _safe(entry)(args)


def run_internal(args: argparse.Namespace) -> int:
    """``fusion vision calibrate-internal``."""
    images = [_image(p) for p in args.images]
    if args.camera:
        start = load_camera(args.camera)
    else:
        base = default_camera()
        h, w = images[0].shape[:2]
        start = Camera(w, h, base.focal_length_mm, base.pixel_size_mm, 0.0,
                       ((w - 1) / 2.0, (h - 1) / 2.0), base.mount_xyz, base.mount_rpy,
                       base.colors)
    for p, img in zip(args.images, images, strict=True):
        _check_size(start, img, p)
    try:
        res = calibrate_internal(start, images)
    except ValueError as exc:
        print(f"fusion vision calibrate-internal: {exc}", file=sys.stderr)
        return 1
    save_camera(res.camera, args.write_to)
    print(
        f"k1 = {res.k1:.6g} 1/mm^2, centre = ({res.center_px[0]:.2f}, "
        f"{res.center_px[1]:.2f}) px from {res.chains} lines, {res.points} edge points; "
        f"straightness RMS {res.rms_before_px:.3f} px -> {res.rms_after_px:.3f} px; "
        f"wrote {args.out}"
    )
    return 0


def run_external(args: argparse.Namespace) -> int:
    """``fusion vision calibrate-external``."""
    camera = load_camera(args.camera)
    pix, ground = load_correspondences(args.points)
    try:
        res = calibrate_external(camera, pix, ground)
    except ValueError as exc:
        print(f"fusion vision calibrate-external: {exc}", file=sys.stderr)
        return 1
    save_camera(res.camera, args.write_to)
    x, y, z = res.xyz
    r, p, yw = res.rpy
    print(
        f"mount xyz = [{x:.4f}, {y:.4f}, {z:.4f}] m, rpy = [{r:.5f}, {p:.5f}, {yw:.5f}] rad; "
        f"reprojection RMS {res.rms_px:.3f} px from {len(pix)} points; wrote {args.out}"
    )
    return 0


def run_colors(args: argparse.Namespace) -> int:
    """``fusion vision calibrate-colors``."""
    camera = load_camera(args.camera)
    img = _image(args.image)
    h, w = img.shape[:2]
    samples: dict[str, np.ndarray[Any, Any]] = {}
    if args.label:
        if not args.mask:
            print("fusion vision calibrate-colors: --label needs --mask", file=sys.stderr)
            return 2
        mask_img = _image(args.mask)
        if mask_img.shape[:2] != (h, w):
            raise InputError.single(args.mask, 0, 0, "(file)",
                                    f"mask is {mask_img.shape[1]}x{mask_img.shape[0]}, "
                                    f"the image is {w}x{h}")
        grey = mask_img[:, :, 0]
        for name, lo, hi in args.label:
            m = (grey >= lo) & (grey <= hi)
            samples[name] = samples.get(name, np.zeros((h, w), bool)) | m
    for name, x0, y0, x1, y1 in args.region:
        m = np.zeros((h, w), dtype=bool)
        m[y0 : y1 + 1, x0 : x1 + 1] = True
        samples[name] = samples.get(name, np.zeros((h, w), bool)) | m
    if not samples:
        print("fusion vision calibrate-colors: give --mask with --label, or --region",
              file=sys.stderr)
        return 2
    try:
        classes = calibrate_colors(img, samples, refine=not args.no_refine, blur_px=args.blur)
    except ValueError as exc:
        print(f"fusion vision calibrate-colors: {exc}", file=sys.stderr)
        return 1
    kept = {c.name: c for c in camera.colors}
    kept.update({c.name: c for c in classes})
    save_camera(camera.with_colors(tuple(kept.values())), args.write_to)
    for c in classes:
        print(f"{c.name}: h [{c.h_lo}, {c.h_hi}] s [{c.s_lo}, {c.s_hi}] v [{c.v_lo}, {c.v_hi}]")
    print(f"wrote {args.out}")
    return 0


def run_extract(args: argparse.Namespace) -> int:
    """``fusion vision extract``."""
    camera = load_camera(args.camera)
    img = _image(args.image)
    _check_size(camera, img, args.image)
    try:
        cfg = ExtractConfig(blur_px=args.blur)
        pts = image_to_points(img, camera, cfg)
    except (KeyError, ValueError) as exc:
        msg = exc.args[0] if exc.args else str(exc)
        print(f"fusion vision extract: {msg}", file=sys.stderr)
        return 2
    text = json.dumps({"points": [[round(float(x), 4), round(float(y), 4)] for x, y in pts]})
    if args.out:
        Path(args.write_to).write_text(text + "\n", encoding="utf-8")
        print(f"{len(pts)} points; wrote {args.out}", file=sys.stderr)
    else:
        print(text)
    return 0
