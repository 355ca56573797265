"""Noise from the data (issue 19): the default robot on lasers and cameras it was not set up for.

The default robot (``configs/robots/paper-f2000.yaml``, a camera robot) runs on logs of
range sensors of other kinds: a family of office-like maps drawn at random (walls at 30,
135 and other angles, partitions at random angles), a 360- or 180-degree laser with 0.5-3 cm
range noise, and the shipped RoboCup camera scenarios. Each laser log is also replayed with
the laser robot file (``configs/robots/laser-office.yaml``), the reference measured in the
same run; each camera log with the default robot's fixed noise figures
(``range_noise: fixed``, the behaviour before the noise was learned), the "before" of the
same run.

Discipline: the learned-noise parameters (``localizers.hough.noise``) were chosen on the
TUNING cases only (their map seeds and log seeds); the HELD-OUT cases use maps and seeds
never used for tuning. Both are printed, marked.

Run: ``python -m bench noise``.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.paths import F2000, MAPS, ROBOTS, SCENARIOS
from fusion.compare.metrics import Metrics, metrics_from_files
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.robot import RobotConfig, load_robot
from fusion.sim.scenario import LaserSpec, load_scenario
from fusion.sim.simulate import simulate_to_file
from fusion.types import FieldMap, Segment
from localizers.hough import HoughConfig

OFFICE = MAPS / "office.yaml"

DURATION_S = 40.0
"""Seconds of each generated laser log (the shipped office scenario runs its own 60 s)."""

RATIO = 1.5
"""Target: the defaults' RMSE and worst error within this factor of the laser robot file's."""

OFFICE_TARGET = (0.3, 0.1, 1.0)
"""Target on the shipped office scenario with defaults: cm RMSE, deg RMSE, cm worst."""


@dataclass(frozen=True)
class LaserCase:
    """One generated laser log: the map's seed, the log's seed and the sensor."""

    split: str  # "tuning" or "held-out"
    map_seed: int  # -1: the shipped office map and scenario
    seed: int
    fov_deg: float
    sigma_m: float


TUNING = (
    LaserCase("tuning", 1, 1, 360.0, 0.01),
    LaserCase("tuning", 2, 2, 180.0, 0.02),
)
HELD_OUT = (
    LaserCase("held-out", -1, 5, 360.0, 0.01),
    LaserCase("held-out", 11, 21, 360.0, 0.005),
    LaserCase("held-out", 12, 22, 360.0, 0.03),
    LaserCase("held-out", 13, 23, 180.0, 0.01),
    LaserCase("held-out", 14, 24, 180.0, 0.025),
)
CAMERA_SEEDS = {"tuning": (3,), "held-out": (11, 12)}
"""Seeds of the RoboCup camera scenarios (11 is ``python -m bench engine``'s)."""

CAMERA_SLACK = 0.05
"""Target on the camera logs: position and heading RMSE at most this much above before's
(a run of the same log differs by a few percent with any change of the weights)."""


def _rotated(v: tuple[float, float], deg: float) -> tuple[float, float]:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return (v[0] * c - v[1] * s, v[0] * s + v[1] * c)


def office_map(seed: int) -> FieldMap:
    """An office-like floor drawn at random: a hull of width 10-15 m and depth 7-10 m with
    two corners cut by walls at 30 and 135 degrees (their angles jittered by +-8 deg), a
    corridor wall with a door, a divider and two free-standing partitions at random
    angles. The cut corners make it asymmetric. (Not turned: the simulator's robots go
    where the map's bounding box is clear of walls, which a turned hull would leave wide
    open outside it.)"""
    rng = np.random.default_rng(seed)
    w = float(rng.uniform(10.0, 15.0))
    h = float(rng.uniform(7.0, 10.0))
    a30 = math.radians(30.0 + rng.uniform(-8.0, 8.0))
    a135 = math.radians(135.0 + rng.uniform(-8.0, 8.0))
    cut_e = float(rng.uniform(1.5, 3.0))  # south-east corner: a wall at about 30 deg
    cut_w = float(rng.uniform(1.5, 3.0))  # north-west corner: a wall at about 135 deg
    hull = [
        (0.0, 0.0), (w - cut_e, 0.0), (w, cut_e * math.tan(a30)), (w, h),
        (cut_w, h), (0.0, h + cut_w * math.tan(a135)),
    ]
    yc = float(rng.uniform(0.35, 0.55)) * h
    door = float(rng.uniform(0.3, 0.6)) * w
    xd = float(rng.uniform(0.6, 0.75)) * w
    walls: list[tuple[tuple[float, float], tuple[float, float]]] = [
        (hull[i], hull[(i + 1) % len(hull)]) for i in range(len(hull))
    ]
    walls += [((0.0, yc), (door, yc)), ((door + 1.0, yc), (xd - 0.5, yc))]
    walls += [((xd, yc + 1.0), (xd, h))]
    for k in range(2):  # in the south rooms, clear of the hull and the corridor wall
        c = (float(rng.uniform(0.15 + 0.3 * k, 0.3 + 0.3 * k)) * w,
             float(rng.uniform(1.2, max(1.25, yc - 1.2))))
        half = _rotated((float(rng.uniform(0.5, 0.9)), 0.0), float(rng.uniform(20.0, 160.0)))
        walls.append(((c[0] - half[0], c[1] - half[1]), (c[0] + half[0], c[1] + half[1])))
    segs = tuple(Segment(f"w{i}", "wall", a, b) for i, (a, b) in enumerate(walls))
    return FieldMap(f"office-{seed}", segs)


def run(log: Path, field_map: FieldMap, robot: RobotConfig | None, out: Path) -> Metrics:
    return run_timed(log, field_map, robot, out)[0]


def run_timed(log: Path, field_map: FieldMap, robot: RobotConfig | None,
              out: Path) -> tuple[Metrics, float]:
    """The metrics of a replay and its rate, cycles per second."""
    summary = replay(log, out, make_policy(None, field_map, robot))
    return metrics_from_files(out, log), summary.cycles / summary.seconds


def figures(m: Metrics) -> tuple[float, float, float]:
    """cm RMSE, deg RMSE, cm worst."""
    s = m.stats
    return 100 * (s.pos_rmse_m or 0.0), s.head_rmse_deg or 0.0, 100 * (s.pos_max_m or 0.0)


def fmt(f: Sequence[float]) -> str:
    return f"{f[0]:5.2f} cm {f[1]:6.3f} deg worst {f[2]:5.2f} cm"


def laser_log(case: LaserCase, tmp: Path) -> tuple[Path, FieldMap]:
    base = load_scenario(SCENARIOS / "office-laser.yaml")
    log = tmp / f"laser-{case.map_seed}-{case.seed}.jsonl"
    if case.map_seed < 0:
        simulate_to_file(base, log, seed=case.seed)
        return log, load_map(OFFICE)
    field_map = office_map(case.map_seed)
    sc = base.scenario
    laser = LaserSpec(**{**sc.sensors.laser.model_dump(), "fov_deg": case.fov_deg,  # type: ignore[union-attr]
                         "range_sigma_m": case.sigma_m})
    sc = sc.model_copy(update={"duration_s": DURATION_S,
                               "sensors": sc.sensors.model_copy(update={"laser": laser})})
    simulate_to_file(sc, log, seed=case.seed, field_map=field_map)
    return log, field_map


def fixed_noise(robot: RobotConfig) -> RobotConfig:
    """``robot`` with its Hough localizers' range noise fixed (``range_noise: fixed``, the
    robot file's ``range_sigma_rel`` as it stands and no residual scale): the "before"."""
    specs = tuple(
        dataclasses.replace(spec, config=spec.config.model_copy(update={"range_noise": "fixed"}))
        if isinstance(spec.config, HoughConfig) else spec
        for spec in robot.localizers
    )
    return dataclasses.replace(robot, localizers=specs)


def main() -> None:
    laser_robot = load_robot(ROBOTS / "laser-office.yaml")
    before = fixed_noise(load_robot(ROBOTS / "paper-f2000.yaml"))
    print("laser logs: defaults (no robot file) vs the laser robot file, same log; "
          f"target: RMSE and worst <= {RATIO}x the laser robot's")
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for case in (*TUNING, *HELD_OUT):
            log, field_map = laser_log(case, tmp)
            d = figures(run(log, field_map, None, tmp / "d.jsonl"))
            r = figures(run(log, field_map, laser_robot, tmp / "r.jsonl"))
            b = figures(run(log, field_map, before, tmp / "b.jsonl"))
            ok = d[0] <= RATIO * r[0] and d[2] <= RATIO * r[2]
            name = "office (shipped)" if case.map_seed < 0 else f"map {case.map_seed}"
            print(f"  [{case.split:>8}] {name:<16} seed {case.seed:>2} "
                  f"{case.fov_deg:3.0f} deg {100 * case.sigma_m:3.1f} cm | "
                  f"defaults {fmt(d)} | laser robot {fmt(r)} | before {fmt(b)} | "
                  f"{'PASS' if ok else 'FAIL'}")
            if case.map_seed < 0:
                t = OFFICE_TARGET
                ok = d[0] <= t[0] and d[1] <= t[1] and d[2] <= t[2]
                print(f"  {'':>10} office with defaults, target {t[0]} cm / {t[1]} deg / "
                      f"{t[2]} cm worst: {'PASS' if ok else 'FAIL'}")
        print("camera logs (RoboCup, F-2000 map): defaults (learned noise) vs before (the "
              "default robot's fixed figures), same log; target: no worse than before "
              f"(RMSE within {CAMERA_SLACK:.0%})")
        f2000 = load_map(F2000)
        for split, seeds in CAMERA_SEEDS.items():
            for name in ("robocup-nominal", "robocup-crowded"):
                for seed in seeds:
                    log = tmp / f"{name}-{seed}.jsonl"
                    simulate_to_file(SCENARIOS / f"{name}.yaml", log, seed=seed)
                    md, rate_d = run_timed(log, f2000, None, tmp / "d.jsonl")
                    mb, rate_b = run_timed(log, f2000, before, tmp / "b.jsonl")
                    d, b = figures(md), figures(mb)
                    ok = d[0] <= (1 + CAMERA_SLACK) * b[0] and d[1] <= (1 + CAMERA_SLACK) * b[1]
                    print(f"  [{split:>8}] {name:<16} seed {seed:>2} | defaults {fmt(d)} | "
                          f"before {fmt(b)} | {'PASS' if ok else 'FAIL'} | "
                          f"{rate_d:.0f} vs {rate_b:.0f} cycles/s ({rate_d / rate_b:.2f}x)")
