"""Scenario families drawn at random: fields, rooms and sensor set-ups nobody tuned on.

The shipped scenarios are a handful of fixed worlds; a figure that holds only on them says
little about a user's field. A *family* draws, from a seed, a whole world — a map with
lines and walls at random places and angles — and a sensor set-up within stated ranges:

``field``
    A RoboCup-like field (boards around, 2-5 lines inside at random places and angles,
    goal posts of two colours, corners), a camera-like range sensor at 10-30 Hz with
    0-0.5 deg pitch jitter and 0-30 % outliers, a compass disturbed near 0-4 other
    robots, landmarks, odometry scale errors up to +-5 %, and 1-2 kick-positioning holds
    of 2-6 s.
``symmetric-field``
    The same, but every line has its mirror image through the centre and the goal posts
    are all white (an SPL-like field: only the compass tells the halves apart).
``field-crashes``
    A ``field`` world with two flagged crashes (0.4-1.0 m, 15-45 deg) and one silent
    kidnap to a random pose: recovery on fields and sensor rates not shipped.
``f2000-crashes``
    The crashes and the kidnap of ``field-crashes`` on an F-2000-like field: the boards
    of 8-10 m x 4.5-6 m, 2-4 lines inside at random places but at 0 or 90 degrees (most
    across the field, as the centre line and the penalty areas' fronts run), so that
    views of one line, or of parallel ones, repeat along the field.
``field-rates``
    A ``field`` or ``symmetric-field`` world (one in two) with its clocks drawn too: the
    control cycle (odometry) at 20, 50 or 100 Hz instead of 30, the camera at 10-30 Hz,
    the compass at 5, 10 or 30 Hz and the landmarks at 2, 5 or 15 Hz, none faster than the
    cycle. Found the engine's lost test taking stray lines for a kidnap, which the
    30 Hz worlds showed too rarely to see (docs/engine.md, "Lost").
``room-laser``
    A room of 5-12 m with a cut corner at 30-60 deg and 1-3 inner walls at 30/45/90/135
    deg, a 360-degree laser of 180-720 beams at 5-20 Hz with 0.5-2 cm range noise, 0-3
    walkers, odometry scale errors up to +-5 %.

:func:`draw` returns the scenario and its map for a family and a seed; the same seed gives
the same world. ``python -m bench engine`` replays them with the default set-up on seeds
it was tuned on and on seeds it never was (:data:`TUNING_SEEDS`, :data:`HELD_OUT_SEEDS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from fusion.sim.scenario import Scenario

__all__ = ["FAMILIES", "HELD_OUT_SEEDS", "TUNING_SEEDS", "Drawn", "Family", "draw"]

Family = Literal["field", "symmetric-field", "field-crashes", "room-laser", "f2000-crashes",
                 "field-rates"]
FAMILIES: tuple[Family, ...] = ("field", "symmetric-field", "field-crashes", "room-laser",
                                "f2000-crashes", "field-rates")

TUNING_SEEDS: tuple[int, ...] = (1, 2, 3)
"""The seeds any figure of the project may be chosen on."""

HELD_OUT_SEEDS: tuple[int, ...] = (101, 102, 103, 104, 105, 106)
"""The seeds nothing is chosen on: the benchmark's report of how the defaults generalize."""

DURATION_S = 60.0

_SALT: dict[Family, int] = {"field": 0, "symmetric-field": 1, "room-laser": 2,
                            "field-crashes": 3, "f2000-crashes": 4, "field-rates": 5}
"""Each family's own random stream (a family added later does not change the others')."""


@dataclass(frozen=True)
class Drawn:
    """One drawn world.

    Attributes
    ----------
    family : str
    seed : int
    scenario : Scenario
        Its ``map`` names :attr:`map_doc`'s ``name`` (write the map and pass it as the
        simulation's ``field_map``).
    map_doc : dict
        The map in the contract's YAML structure (``name``, ``segments``, ``landmarks``).
    summary : str
        What was drawn, in a few words (the benchmark prints it).
    """

    family: Family
    seed: int
    scenario: Scenario
    map_doc: dict[str, Any]
    summary: str


def _seg(sid: str, kind: str, a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    return {"id": sid, "kind": kind, "start": [round(float(a[0]), 4), round(float(a[1]), 4)],
            "end": [round(float(b[0]), 4), round(float(b[1]), 4)]}


def _inner_line(rng: np.random.Generator, half_w: float, half_h: float,
                angles_deg: tuple[float, ...] | None) -> tuple[np.ndarray, np.ndarray]:
    """A segment inside the rectangle ``|x| < half_w - 0.5, |y| < half_h - 0.5``: a random
    centre, angle (from ``angles_deg`` when given) and length, shortened to fit."""
    lim = np.array([half_w - 0.5, half_h - 0.5])
    c = rng.uniform(-lim * 0.8, lim * 0.8)
    ang = math.radians(float(rng.choice(angles_deg))) if angles_deg else rng.uniform(0, math.pi)
    d = np.array([math.cos(ang), math.sin(ang)])
    length = rng.uniform(1.2, 0.8 * min(2 * half_w, 2 * half_h))
    # the largest half length along d that keeps both ends inside
    with np.errstate(divide="ignore"):
        room = np.where(np.abs(d) > 1e-9, (lim - np.abs(c)) / np.abs(d), np.inf)
    half = min(0.5 * length, float(room.min()))
    return c - half * d, c + half * d


def _field(rng: np.random.Generator, name: str, symmetric: bool,
           f2000: bool = False) -> tuple[dict[str, Any], str]:
    if f2000:
        hw, hh = rng.uniform(4.0, 5.0), rng.uniform(2.25, 3.0)
    else:
        hw, hh = rng.uniform(3.5, 6.0), rng.uniform(2.0, 3.5)
    corners = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
    segs = [_seg(f"board{k}", "wall", corners[k], corners[(k + 1) % 4]) for k in range(4)]
    if f2000:
        n = int(rng.integers(2, 5))
    else:
        n = int(rng.integers(1, 3)) if symmetric else int(rng.integers(2, 6))
    # an F-2000-like field's lines run across it (the centre line, the penalty areas'
    # fronts) or along it (their sides)
    angles = (90.0, 90.0, 0.0) if f2000 else None
    for k in range(n):
        a, b = _inner_line(rng, hw, hh, angles)
        segs.append(_seg(f"line{k}", "line", a, b))
        if symmetric:
            segs.append(_seg(f"line{k}m", "line", -a, -b))
    g = rng.uniform(0.6, min(1.2, hh - 0.3))
    colors = ("white", "white") if symmetric else ("yellow", "blue")
    lms: list[dict[str, Any]] = []
    for side, color in ((1.0, colors[0]), (-1.0, colors[1])):
        for s, tag in ((1.0, "left"), (-1.0, "right")):
            lms.append({"id": f"goal_{'e' if side > 0 else 'w'}_{tag}", "kind": "goal_post",
                        "position": [round(side * hw, 4), round(s * g, 4)], "color": color})
    for k, p in enumerate(corners):
        lms.append({"id": f"corner{k}", "kind": "corner",
                    "position": [round(float(p[0]), 4), round(float(p[1]), 4)], "shape": "L"})
    doc = {"name": name, "description": "a randomly drawn field", "segments": segs,
           "landmarks": lms}
    return doc, f"{2 * hw:.1f} x {2 * hh:.1f} m, {len(segs) - 4} lines"


def _room(rng: np.random.Generator, name: str) -> tuple[dict[str, Any], str]:
    hw, hh = rng.uniform(2.5, 6.0), rng.uniform(2.0, 4.5)
    cut = rng.uniform(0.8, 0.45 * min(2 * hw, 2 * hh))
    tilt = math.radians(rng.uniform(30.0, 60.0))
    # a cut corner (north-east): a wall at 30-60 deg instead of the corner
    p_e = np.array([hw, hh - cut * math.tan(tilt) if math.tan(tilt) * cut < 2 * hh - 0.5
                    else -hh + 0.5])
    p_n = np.array([hw - cut, hh])
    hull = [np.array([-hw, -hh]), np.array([hw, -hh]), p_e, p_n, np.array([-hw, hh])]
    segs = [_seg(f"wall{k}", "wall", hull[k], hull[(k + 1) % len(hull)])
            for k in range(len(hull))]
    for k in range(int(rng.integers(1, 4))):
        a, b = _inner_line(rng, hw, hh, (30.0, 45.0, 90.0, 135.0, 0.0))
        segs.append(_seg(f"inner{k}", "wall", a, b))
    doc = {"name": name, "description": "a randomly drawn room", "segments": segs,
           "landmarks": []}
    return doc, f"{2 * hw:.1f} x {2 * hh:.1f} m room, {len(segs) - len(hull)} inner walls"


def _odometry(rng: np.random.Generator) -> dict[str, float]:
    return {"scale_trans": float(rng.uniform(-0.05, 0.05)),
            "scale_rot": float(rng.uniform(-0.03, 0.03)),
            "drift_rad_per_m": float(rng.uniform(-0.01, 0.01)),
            "trans_sigma": 0.005, "lateral_sigma": 0.002, "rot_sigma": 0.01,
            "rot_sigma_per_m": 0.003}


def _holds(rng: np.random.Generator) -> list[dict[str, Any]]:
    """1-2 kick-positioning holds of 2-6 s, then play again."""
    events: list[dict[str, Any]] = []
    t = rng.uniform(8.0, 20.0)
    for _ in range(int(rng.integers(1, 3))):
        length = rng.uniform(2.0, 6.0)
        events.append({"kind": "task", "t": round(t, 2), "task": "kick_positioning"})
        events.append({"kind": "task", "t": round(t + length, 2), "task": "play"})
        t += length + rng.uniform(8.0, 15.0)
    return events


def _crashes(rng: np.random.Generator) -> list[dict[str, Any]]:
    """Two flagged crashes and a silent kidnap, apart from each other and the holds."""
    events: list[dict[str, Any]] = []
    for t in (rng.uniform(10.0, 20.0), rng.uniform(28.0, 38.0)):
        events.append({"kind": "crash", "t": round(float(t), 2),
                       "displacement_m": round(float(rng.uniform(0.4, 1.0)), 3),
                       "rotation_deg": round(float(rng.choice([-1.0, 1.0])
                                                   * rng.uniform(15.0, 45.0)), 1),
                       "flagged": True})
    events.append({"kind": "kidnap", "t": round(float(rng.uniform(44.0, 50.0)), 2)})
    return events


def draw(family: Family, seed: int) -> Drawn:
    """The world of ``family`` drawn from ``seed`` (the same seed, the same world).

    Raises
    ------
    ValueError
        For an unknown family.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown scenario family {family!r}; known: {', '.join(FAMILIES)}")
    rng = np.random.default_rng([seed, _SALT[family]])
    name = f"{family}-{seed}"
    doc: dict[str, Any]
    rate_hz = 30.0  # the control cycle's (odometry's)
    if family == "room-laser":
        doc, what = _room(rng, name)
        laser = {"rate_hz": float(rng.choice([5.0, 10.0, 20.0])),
                 "beams": int(rng.choice([180, 360, 720])), "fov_deg": 360.0,
                 "max_range_m": 10.0, "range_sigma_m": float(rng.uniform(0.005, 0.02))}
        walkers = int(rng.integers(0, 4))
        spec: dict[str, Any] = {
            "robot": {"radius_m": 0.25, "max_speed_mps": 0.6, "max_turn_dps": 90.0},
            "behaviour": {"kind": "random_play", "margin_m": 0.4, "pause_s": [0.0, 0.5]},
            "other_robots": {"count": walkers, "radius_m": 0.2, "speed_mps": 0.5},
            "sensors": {"laser": laser},
            "context": {"nearest_robot": False},
        }
        what += (f"; laser {laser['beams']} beams at {laser['rate_hz']:g} Hz, "
                 f"{100 * laser['range_sigma_m']:.1f} cm; {walkers} walkers")
    else:
        symmetric = (family == "symmetric-field"
                     or (family == "field-rates" and bool(rng.integers(0, 2))))
        doc, what = _field(rng, name, symmetric, family == "f2000-crashes")
        crashes = family in ("field-crashes", "f2000-crashes")
        events = _crashes(rng) if crashes else _holds(rng)
        cam_hz = float(rng.choice([10.0, 15.0, 20.0, 30.0]))
        compass_hz, landmarks_hz = 10.0, 5.0
        if family == "field-rates":
            rate_hz = float(rng.choice([20.0, 50.0, 100.0]))
            cam_hz = min(cam_hz, rate_hz)
            # no sensor faster than the cycle (a scenario refuses one)
            compass_hz = min(float(rng.choice([5.0, 10.0, 30.0])), rate_hz)
            landmarks_hz = min(float(rng.choice([2.0, 5.0, 15.0])), rate_hz)
        jitter = float(rng.uniform(0.0, 0.5))
        outliers = float(rng.uniform(0.0, 0.3))
        others = int(rng.integers(0, 5))
        spec = {
            "robot": {"radius_m": 0.25, "max_speed_mps": 0.8, "max_turn_dps": 120.0},
            "behaviour": {"kind": "random_play", "margin_m": 0.5, "pause_s": [0.0, 1.0]},
            "other_robots": {"count": others, "radius_m": 0.25, "speed_mps": 0.5},
            "sensors": {
                "camera": {"rate_hz": cam_hz, "fov_deg": 90.0, "min_range_m": 0.3,
                           "max_range_m": 4.0, "height_m": 0.8, "pitch_jitter_deg": jitter,
                           "pixel_sigma_deg": 0.05, "spacing_m": 0.05,
                           "outlier_fraction": outliers},
                "compass": {"rate_hz": compass_hz, "sigma_deg": 1.0,
                            "interference": {"radius_m": 1.2, "max_bias_deg": 40.0}},
                "landmarks": {"rate_hz": landmarks_hz, "fov_deg": 90.0, "max_range_m": 5.0,
                              "bearing_sigma_deg": 1.0, "range_sigma_frac": 0.05},
            },
            "context": {"initial": {"task": "play"}},
            "events": events,
        }
        what += (f"; camera {cam_hz:g} Hz, pitch jitter {jitter:.2f} deg, "
                 f"{100 * outliers:.0f} % outliers; {others} other robots")
        if family == "field-rates":
            what = (f"{'symmetric, ' if symmetric else ''}{what}; cycle {rate_hz:g} Hz, "
                    f"compass {compass_hz:g} Hz, landmarks {landmarks_hz:g} Hz")
        if crashes:
            what += "; 2 flagged crashes, 1 silent kidnap"
    odo = _odometry(rng)
    what += f"; odometry scale {100 * odo['scale_trans']:+.1f} %"
    scenario = Scenario.model_validate({
        "name": name, "map": name, "duration_s": DURATION_S, "rate_hz": rate_hz, "seed": seed,
        "start": {"std": [0.05, 0.05, 0.05]}, "odometry": odo, **spec})
    return Drawn(family, seed, scenario, doc, what)
