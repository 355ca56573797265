"""Benchmark of ``fusion calibrate`` (issue 22): the round trip on long simulated logs, and
the replay accuracy of the calibrated robot file against the hand-written one.

1. **Round trip.** ``configs/scenarios/calibration-robocup.yaml`` (noise two to three times
   what ``configs/robots/paper-f2000.yaml`` assumes, a 5 deg compass bias, a 4 % / -3 %
   odometry scale error) is simulated for ``DURATION_S`` seconds with the calibration seed
   and calibrated from the default robot file. Every figure the simulator sets is compared
   with its estimate (:mod:`fusion.calibrate.roundtrip`): *recovered* within 20 % or the
   stated uncertainty (1 sigma), whichever is larger, or *flagged* not identifiable from
   the log, with the base file's value kept in the written file and the truth inside the
   estimate's 95 % interval. Both pass; they are counted apart (a flagged figure is not
   recovered).
2. **Replay.** ``HELD_OUT`` other seeds (not calibrated on) are replayed with the default
   rules (``configs/rules/robocup.yaml``) twice: with the hand-written
   ``configs/robots/paper-f2000.yaml`` and with the calibrated file. Position and heading
   RMSE against the ground truth, per seed and pooled. Target: the calibrated file at
   least as accurate (pooled position and heading RMSE not above the hand-written one's).

``BENCH_CALIBRATE_DURATION`` (seconds, default 240) sets the logs' length. Run:
``.venv/bin/python -m bench calibrate``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from bench.paths import F2000, SCENARIOS
from fusion.calibrate.pipeline import CalibrationOptions, calibrate
from fusion.calibrate.robotfile import write_robot
from fusion.calibrate.roundtrip import round_trip
from fusion.compare.metrics import metrics_from_files
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.robot import default_robot_path, load_robot
from fusion.sim.figures import calibration_truth
from fusion.sim.scenario import load_scenario
from fusion.sim.simulate import simulate_to_file

SCENARIO = SCENARIOS / "calibration-robocup.yaml"
DURATION_S = float(os.environ.get("BENCH_CALIBRATE_DURATION", "240"))
CALIBRATION_SEED = 11
HELD_OUT = (101, 102, 103)


def _file_value(robot_file: Path, key: tuple[str, ...]) -> float | None:
    node: object = yaml.safe_load(robot_file.read_text(encoding="utf-8"))
    for part in key:
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return float(node) if isinstance(node, int | float) else None


def _simulate(folder: Path, seed: int) -> Path:
    loaded = load_scenario(SCENARIO)
    sc = loaded.scenario.model_copy(update={"duration_s": DURATION_S})
    out = folder / f"sim-{seed}.jsonl"
    simulate_to_file(dataclasses.replace(loaded, scenario=sc), out, seed=seed)
    return out


def _rmse(robot_path: Path, log: Path, folder: Path) -> tuple[float, float, int]:
    field_map = load_map(F2000)
    policy = make_policy(None, field_map, load_robot(robot_path))
    est = folder / f"est-{robot_path.stem}-{log.stem}.jsonl"
    replay(log, est, policy)
    m = metrics_from_files(est, log)
    pos, head = m.stats.pos_rmse_m, m.stats.head_rmse_deg
    if pos is None or head is None:
        raise RuntimeError(f"no estimate of {log} matched its ground truth")
    return pos, head, m.cycles


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        log = _simulate(folder, CALIBRATION_SEED)
        print(f"calibration log: {DURATION_S:g} s, seed {CALIBRATION_SEED} "
              f"({time.perf_counter() - t0:.0f} s to simulate)")
        t0 = time.perf_counter()
        result = calibrate(F2000, log, None, CalibrationOptions())
        spent = time.perf_counter() - t0
        calibrated = folder / "calibrated.yaml"
        write_robot(calibrated, result.robot_text)
        print(f"calibrated in {spent:.0f} s ({len(result.data.cycle_t)} cycles)\n")

        checks = round_trip(result.figures, calibration_truth(load_scenario(SCENARIO).scenario))
        print(f"{'figure':36s} {'simulated':>10s} {'estimate':>22s} {'verdict':>10s}")
        counts = dict.fromkeys(("recovered", "flagged", "missed"), 0)
        for chk in checks:
            f = chk.figure
            outcome = chk.outcome
            if outcome == "flagged" and f is not None and f.key:
                # flagged counts only with the base's value in the written file
                written = _file_value(calibrated, f.key)
                if written is None or f.base is None \
                        or abs(written - f.base) > 1e-5 * max(abs(f.base), 1e-12):
                    outcome = "missed"
            counts[outcome] += 1
            est = f.text() if f is not None else "(none)"
            print(f"{chk.name:36s} {chk.truth:10.4g} {est:>22s} {outcome:>10s}")
            if f is not None and not f.identified:
                print(f"{'':38s}not identifiable: {f.not_identifiable}")
        passed = counts["recovered"] + counts["flagged"]
        print(f"round trip: {passed} of {len(checks)} figures pass "
              f"(target: all): {counts['recovered']} recovered within 20 % or 1 sigma, "
              f"{counts['flagged']} flagged not identifiable with the base value kept "
              f"(truth within the 95 % interval; not recovered), {counts['missed']} missed\n")
        kept = [f for f in result.figures if f.key and not f.identified]
        print(f"robot-file figures kept at the base's value: "
              f"{', '.join(f.name for f in kept) or 'none'}")
        print("robot-file figures (hand-written -> calibrated):")
        for f in result.figures:
            if f.key:
                to = f.text() if f.identified else f"{f.written:.4g} (base kept)"
                print(f"  {f.name:34s} {result.base_values.get(f.name, ''):>18s} -> {to}")

        print(f"\nreplay on held-out seeds {', '.join(map(str, HELD_OUT))} "
              "(rules configs/rules/robocup.yaml):")
        print(f"{'seed':>6s} {'hand-written pos / head':>26s} {'calibrated pos / head':>26s}")
        sums = np.zeros((2, 2))
        n = 0
        for seed in HELD_OUT:
            held = _simulate(folder, seed)
            hp, hh, c = _rmse(default_robot_path(), held, folder)
            cp, ch, _ = _rmse(calibrated, held, folder)
            sums += np.array([[hp**2, hh**2], [cp**2, ch**2]]) * c
            n += c
            print(f"{seed:6d} {100 * hp:12.2f} cm {hh:6.3f} deg {100 * cp:12.2f} cm "
                  f"{ch:6.3f} deg")
        pooled = np.sqrt(sums / n)
        print(f"{'pooled':>6s} {100 * pooled[0, 0]:12.2f} cm {pooled[0, 1]:6.3f} deg "
              f"{100 * pooled[1, 0]:12.2f} cm {pooled[1, 1]:6.3f} deg")
        better = pooled[1, 0] <= pooled[0, 0] and pooled[1, 1] <= pooled[0, 1]
        print(f"calibrated at least as accurate as hand-written: {'yes' if better else 'NO'}"
              f" (position x{pooled[1, 0] / pooled[0, 0]:.3f}, heading "
              f"x{pooled[1, 1] / pooled[0, 1]:.3f})")
        if not math.isfinite(pooled.sum()):
            raise RuntimeError("a replay gave no error figures")


if __name__ == "__main__":
    main()
