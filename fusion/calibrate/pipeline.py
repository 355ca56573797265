"""All of the calibration for one log: read it, fit every figure the base robot has a
localizer for, judge whether the log identifies each (:mod:`fusion.calibrate.identify`:
those it does not keep the base's value), and render the robot file (and the report)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import yaml

from fusion.calibrate.figures import Figure
from fusion.calibrate.identify import identify
from fusion.calibrate.logdata import LogData, read_log
from fusion.calibrate.odometry import WINDOW_S, fit_odometry
from fusion.calibrate.rangefix import fit_range_localizer
from fusion.calibrate.robotfile import render_robot
from fusion.calibrate.sensors import fit_compass, fit_landmarks
from fusion.maps import load_map
from fusion.robot import default_robot_path, load_robot
from localizers.hough import HoughConfig

__all__ = ["Calibration", "CalibrationOptions", "calibrate"]

_POSITIVE = {"sigma_deg": 1e-3, "bearing_sigma_deg": 1e-3, "range_sigma_min_m": 1e-4}
"""Keys a backend requires above zero, and the least value written for them."""


@dataclass(frozen=True, slots=True)
class CalibrationOptions:
    """``max_frames``: range frames re-run per configuration; ``reps``: bootstrap resamples;
    ``seed``: of the bootstrap; ``window_s``: the odometry windows the alphas are fitted
    on (:data:`fusion.calibrate.odometry.WINDOW_S`)."""

    max_frames: int = 300
    reps: int = 50
    seed: int = 0
    window_s: float = WINDOW_S


@dataclass(frozen=True, slots=True, eq=False)
class Calibration:
    """The result: every figure (robot-file ones first in each section; each says whether
    the log identifies it, :mod:`fusion.calibrate.identify`), the robot file's text, the
    base file's values by figure name, and the sections left out with why."""

    figures: tuple[Figure, ...]
    robot_text: str
    base_values: dict[str, str]
    skipped: tuple[str, ...]
    data: LogData


def _placed(fig: Figure, name: str, kind: str) -> Figure:
    """A localizer figure under its robot-file name: ``kind.x`` -> ``name.x``, key
    ``("localizers", "", k)`` -> ``("localizers", name, k)``, clamped where required."""
    key = fig.key
    value = fig.value
    if key and key[0] == "localizers":
        key = ("localizers", name, key[2])
        floor = _POSITIVE.get(key[2])
        if floor is not None:
            value = max(value, floor)
    return replace(fig, name=name + fig.name[len(kind):], key=key, value=value)


def _base_value(raw: dict[str, object], key: tuple[str, ...], default: object) -> str:
    node: object = raw
    for part in key:
        if not isinstance(node, dict) or part not in node:
            return f"{default} (default)"
        node = node[part]
    return str(node)


def _number(text: str) -> float | None:
    """The base value as a number (the text of :func:`_base_value`), None when it is not
    one."""
    try:
        return float(text.removesuffix(" (default)"))
    except ValueError:
        return None


def _note(f: Figure, source: str) -> str:
    """The comment line of a figure without a robot-file key."""
    name = f.name.split(".", 1)[1]
    if f.not_identifiable is not None:
        return f"{name}: not identifiable from {source}: {f.not_identifiable}"
    return f"{name}: {f.text()} ({f.method})"


def calibrate(map_path: str | Path, log_path: str | Path, robot_path: str | Path | None = None,
              options: CalibrationOptions | None = None) -> Calibration:
    """Calibrate the base robot (default: the shipped default robot) from a log.

    Raises
    ------
    InputError
        A bad map, robot file or log.
    UsageError
        The log has no ground truth.
    """
    opt = options or CalibrationOptions()
    base_path = Path(robot_path) if robot_path is not None else default_robot_path()
    field_map = load_map(map_path)
    robot = load_robot(base_path)
    base_text = base_path.read_text(encoding="utf-8")
    raw = yaml.safe_load(base_text)
    data = read_log(log_path)
    figures: list[Figure] = []
    skipped: list[str] = []
    notes: dict[tuple[str, ...], list[str]] = {}
    base_values: dict[str, str] = {}
    sections: list[tuple[tuple[str, ...], list[str]]] = []  # keyless figures per section

    odo = fit_odometry(data, window_s=opt.window_s, reps=opt.reps, seed=opt.seed)
    if odo is None:
        skipped.append("odometry: fewer than 20 moving increments with ground truth")
    else:
        figures += odo.figures()
        for f, r in zip(odo.alphas, odo.random_alphas, strict=True):
            base_values[f.name] = _base_value(raw, f.key, getattr(robot.odometry, f.key[-1]))
            # the random alphas are an alternative value of the same keys
            base_values[r.name] = base_values[f.name]
        for f in odo.systematic:
            base_values[f.name] = _base_value(
                raw, f.key, getattr(robot.odometry.systematic, f.key[-1]))
    compass_fit = landmarks_fit = None
    for spec in robot.localizers:
        section: tuple[str, ...] = ("localizers", spec.name)
        found: list[Figure] = []
        if spec.kind == "compass":
            compass_fit = compass_fit or fit_compass(data, reps=opt.reps, seed=opt.seed)
            if compass_fit is None:
                skipped.append(f"{spec.name}: fewer than 20 compass readings with ground truth")
                continue
            found = [_placed(f, spec.name, "compass") for f in compass_fit.figures]
        elif spec.kind == "landmarks":
            landmarks_fit = landmarks_fit or fit_landmarks(data, field_map, reps=opt.reps,
                                                           seed=opt.seed)
            if landmarks_fit is None:
                skipped.append(f"{spec.name}: fewer than 20 landmark observations")
                continue
            found = [_placed(f, spec.name, "landmarks") for f in landmarks_fit.figures]
        elif spec.kind == "hough" and isinstance(spec.config, HoughConfig):
            fit = fit_range_localizer(spec.name, spec.config, field_map, data.range_cycles,
                                      max_frames=opt.max_frames, reps=opt.reps, seed=opt.seed)
            if fit is None:
                skipped.append(f"{spec.name}: fewer than 20 range-point frames with a fix")
                continue
            found = list(fit.figures)
        else:
            continue
        for f in found:
            if f.key:
                base_values[f.name] = _base_value(raw, f.key, getattr(spec.config, f.key[-1]))
        figures += found
        sections.append((section, [f.name for f in found if not f.key]))
    figures = [identify(f, _number(base_values[f.name]) if f.name in base_values else None)
               for f in figures]
    random_alphas = [f for f in figures if f.name.startswith("odometry.random.")]
    if random_alphas:
        notes[("odometry",)] = [
            "systematic: the starting values of the odometry's online self-calibration",
            "(measured / true); the alphas above also cover the systematic error, so they",
            "stay valid before the self-calibration has converged (or with it disabled);",
            "alphas of the random error alone: "
            + ", ".join(f"{f.name.rsplit('.', 1)[-1]}: {f.value:.4g}"
                        + ("" if f.identified else " (not identifiable)")
                        for f in random_alphas),
        ]
    by_name = {f.name: f for f in figures}
    for section, names in sections:
        notes[section] = [_note(by_name[n], str(log_path)) for n in names]
    kept = [f.name for f in figures if f.key and not f.identified]
    header = [
        f"Calibrated by `fusion calibrate` from {log_path}",
        f"(map {map_path}, base {base_path.name}): each figure it set has a comment with",
        "its uncertainty (1 sigma) and the log; the figures without a key are comment lines",
        "under their section (docs/calibration.md). A figure the log does not identify",
        "keeps the base's value, with a comment saying why.",
        *(f"Not calibrated: {s}." for s in skipped),
        *([f"Kept at the base's value (not identifiable from the log): {', '.join(kept)}."]
          if kept else []),
    ]
    text = render_robot(base_text, figures, str(log_path), notes, header)
    if any(not math.isfinite(f.written) for f in figures if f.key):
        raise RuntimeError("a calibrated figure is not finite")  # a bug, not bad input
    return Calibration(tuple(figures), text, base_values, tuple(skipped), data)
