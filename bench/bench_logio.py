"""Benchmark of fusion.logio: reading a 10-minute, 30 Hz log and writing its estimates.

Target (issue 2): reading and replaying a 10-minute, 30 Hz log of about 100,000 records
in under 3 s on the project's 2-core machine. This script measures the log I/O part of
that budget: streaming every cycle out of the log (parse, validate, group) and writing
one estimate per cycle. The engine's own per-cycle work is not included.

It generates the log in a temporary folder (seeded, so every run reads the same file):

- ``odometry`` and ``ground_truth`` every cycle (30 Hz, full-precision floats),
- ``compass`` at 60 Hz (one at each cycle's time, one half-way between cycles),
- ``landmarks`` every cycle (0 to 3 observations),
- ``range_points`` every 3rd cycle (10 Hz), 160 to 200 points rounded to 1 mm,
- ``context`` every 10 s, and one ``initial_pose``.

and prints, best of three runs each, the figures of the reader and writer against
references measured in the same run on the same file: bare ``json.loads`` and bare
``orjson.loads`` of every line (parsing only: no validation, no numpy, no grouping), and
pydantic ``TypeAdapter.validate_json`` over a discriminated union of the record types
(parsing and validation, but no numpy arrays, dataclasses or grouping).

Run: ``.venv/bin/python bench/bench_logio.py``.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import orjson
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from fusion.logio import EstimatesWriter, LogWriter, read_cycles
from fusion.replay import DeadReckoning, replay
from fusion.types import (
    CompassRecord,
    ContextRecord,
    Estimate,
    FloatArray,
    GroundTruthRecord,
    InitialPoseRecord,
    LandmarkObservation,
    LandmarksRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
)

RATE_HZ = 30.0
DURATION_S = 600.0
TARGET_S = 3.0
REPEATS = 3


def generate(
    path: Path,
    n_cycles: int = int(DURATION_S * RATE_HZ),
    scan_every: int = 3,
    scan_points: tuple[int, int] = (160, 200),
    seed: int = 7,
) -> int:
    """Write a benchmark log to ``path``; returns the number of records written.

    ``range_points`` every ``scan_every`` cycles with ``scan_points`` (inclusive range)
    points each; the other records as in the module docstring.
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / RATE_HZ
    t0 = 1000.0
    x = y = th = 0.0
    cov = np.diag([0.01, 0.01, 0.005])
    with LogWriter(path) as w:
        w.write(InitialPoseRecord(t0, Pose(-1.0, 0.5, 0.0), cov))
        for i in range(n_cycles):
            t = t0 + i * dt
            v, omega = 0.4 + 0.1 * rng.standard_normal(), 0.3 * rng.standard_normal()
            x += v * dt * math.cos(th)
            y += v * dt * math.sin(th)
            th += omega * dt
            w.write(OdometryRecord(t, Pose(x, y, th)))
            w.write(GroundTruthRecord(t, Pose(x - 1.0, y + 0.5, th + 0.01)))
            w.write(CompassRecord(t, th + 0.05 * rng.standard_normal()))
            w.write(CompassRecord(t + dt / 2, th + 0.05 * rng.standard_normal(), 48.5))
            k = int(rng.integers(0, 4))
            obs = tuple(
                LandmarkObservation(
                    "goal_post" if j % 2 == 0 else "corner",
                    float(rng.uniform(-1.5, 1.5)),
                    float(rng.uniform(0.3, 6.0)),
                    color="yellow" if j % 2 == 0 else None,
                )
                for j in range(k)
            )
            w.write(LandmarksRecord(t, obs))
            if i % scan_every == 0:
                n = int(rng.integers(scan_points[0], scan_points[1] + 1))
                ang = np.linspace(-math.pi / 2, math.pi / 2, n)
                r = rng.uniform(0.5, 5.0, n)
                pts: FloatArray = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
                pts = np.round(pts, 3)
                w.write(RangePointsRecord(t, pts))
            if i % 300 == 150:
                w.write(ContextRecord(t, {"nearest_robot_m": round(float(rng.uniform(0.2, 3)), 2),
                                          "task": "kick_positioning", "crash": False}))
        return w.count


class _Rec(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False, strict=True)
    t: float


class _Pose(_Rec):
    type: Literal["odometry", "ground_truth"]
    pose: tuple[float, float, float]


class _Initial(_Rec):
    type: Literal["initial_pose"]
    pose: tuple[float, float, float]
    cov: tuple[tuple[float, float, float], ...] | None = None


class _Compass(_Rec):
    type: Literal["compass"]
    heading: float
    field_strength: float | None = None


class _Obs(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False, strict=True)
    kind: Literal["goal_post", "corner"]
    bearing: float
    range: float | None = None
    id: str | None = None
    color: str | None = None
    shape: str | None = None


class _Landmarks(_Rec):
    type: Literal["landmarks"]
    observations: list[_Obs]


class _Points(_Rec):
    type: Literal["range_points"]
    points: list[tuple[float, float]]


class _Context(_Rec):
    type: Literal["context"]
    values: dict[str, bool | int | float | str | None]


_ANY = Annotated[
    _Pose | _Initial | _Compass | _Landmarks | _Points | _Context, Field(discriminator="type")
]


def _best(fn: Callable[[], object]) -> tuple[float, object]:
    best = math.inf
    out: object = None
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    """Generate the log, time the reader, the writer and the references, print figures."""
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.jsonl"
        est = Path(tmp) / "estimates.jsonl"
        t0 = time.perf_counter()
        n_written = generate(log)
        t_gen = time.perf_counter() - t0
        size_mb = log.stat().st_size / 1e6
        lines = log.read_bytes().splitlines()

        def bare_json() -> int:
            for raw in lines:
                json.loads(raw)
            return len(lines)

        def bare_orjson() -> int:
            for raw in lines:
                orjson.loads(raw)
            return len(lines)

        adapter: TypeAdapter[object] = TypeAdapter(_ANY)

        def pydantic_validate() -> int:
            for raw in lines:
                adapter.validate_json(raw)
            return len(lines)

        def read_all() -> tuple[int, int]:
            reader = read_cycles(log)
            n = 0
            for _ in reader:
                n += 1
            return n, reader.stats.records

        cov = np.diag([0.01, 0.01, 0.005])

        def read_and_write() -> int:
            n = 0
            with EstimatesWriter(est) as w:
                for c in read_cycles(log):
                    w.write(Estimate(c.t, c.odometry.pose, cov, applied=("odometry",)))
                    n += 1
            return n

        t_json, _ = _best(bare_json)
        t_orjson, _ = _best(bare_orjson)
        t_pyd, _ = _best(pydantic_validate)
        t_read, out = _best(read_all)
        assert isinstance(out, tuple)
        n_cycles, n_records = int(out[0]), int(out[1])
        t_rw, _ = _best(read_and_write)
        t_write = t_rw - t_read
        # Issue 6's case: a scan of 100 to 360 points every cycle.
        scan_log = Path(tmp) / "scans.jsonl"
        generate(scan_log, n_cycles=3000, scan_every=1, scan_points=(100, 360), seed=11)
        scan_mb = scan_log.stat().st_size / 1e6

        def read_scans() -> int:
            return sum(1 for _ in read_cycles(scan_log))

        t_scan, _ = _best(read_scans)

        def replay_odometry() -> int:
            return replay(log, est, DeadReckoning()).cycles

        t_replay, _ = _best(replay_odometry)

    print(f"bench_logio: {n_records:,} records ({n_written:,} written), {n_cycles:,} cycles, "
          f"{size_mb:.1f} MB, generated with LogWriter in {t_gen:.2f} s")
    print("  references (parsing every line, no validation/grouping):")
    print(f"    json.loads (stdlib)        {t_json:6.3f} s  {len(lines) / t_json:>10,.0f} lines/s"
          f"  {size_mb / t_json:6.1f} MB/s")
    print(f"    orjson.loads               {t_orjson:6.3f} s  {len(lines) / t_orjson:>10,.0f}"
          f" lines/s  {size_mb / t_orjson:6.1f} MB/s")
    print(f"    pydantic validate_json     {t_pyd:6.3f} s  {len(lines) / t_pyd:>10,.0f} lines/s"
          f"  {size_mb / t_pyd:6.1f} MB/s  (parse + validate, no arrays/grouping)")
    print("  fusion.logio:")
    print(f"    read_cycles                {t_read:6.3f} s  {n_records / t_read:>10,.0f} rec/s"
          f"  {n_cycles / t_read:>8,.0f} cycles/s  {size_mb / t_read:6.1f} MB/s")
    print(f"    read_cycles + estimates    {t_rw:6.3f} s  {n_records / t_rw:>10,.0f} rec/s"
          f"  {n_cycles / t_rw:>8,.0f} cycles/s  (writing: {t_write * 1e6 / n_cycles:.1f} us"
          " per estimate)")
    print(f"  ratios: read_cycles / json.loads = {t_read / t_json:.2f}, "
          f"/ orjson.loads = {t_read / t_orjson:.2f}, / pydantic = {t_read / t_pyd:.2f}")
    verdict = "PASS" if t_rw < TARGET_S else "FAIL"
    print(f"  target: read + write of a 10-min 30 Hz log < {TARGET_S:.0f} s: {t_rw:.2f} s "
          f"({t_rw / TARGET_S:.0%} of the budget, engine not included) -> {verdict}")
    verdict = "PASS" if t_replay < TARGET_S else "FAIL"
    print(f"  target: fusion.replay.replay of it with the odometry policy (the issue's "
          f"'reading and replaying') < {TARGET_S:.0f} s: {t_replay:.2f} s, "
          f"{n_records / t_replay:,.0f} records/s -> {verdict}")
    print(f"  scan every cycle (100-360 points, {scan_mb:.1f} MB, 3,000 cycles): read_cycles "
          f"{3000 / t_scan:,.0f} cycles/s, i.e. {t_scan / 3000 * 1e6:.0f} us of the "
          f"{1e6 / 3000:.0f} us a cycle has at issue 6's 3,000 cycles/s")


if __name__ == "__main__":
    main()
