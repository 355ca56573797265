"""Compass disturbance detection on simulated passes of another robot.

Target (issue 4): on a simulated pass of another robot that biases the compass by 40-80
deg, >= 95 % of the disturbed readings are flagged and <= 2 % of the clean ones.

Simulation: 15 logs of 10 Hz cycles for 300 s each; the robot turns smoothly (up to ~45
deg/s); odometry integrates the rotation with the four-alpha rotation noise (sigma 10 % of
each step); the compass reads the true heading plus 3-deg noise plus the bias of the
passing robots. Every 10-20 s another robot drives past at 0.5-1.5 m/s, 0.4-0.8 m away at
its closest; its bias follows the dipole law ``B * (d_min / d(t))**3`` with a peak ``|B|``
uniform in 40-80 deg (random sign), so it ramps up and down as the robot passes. A heading
filter stands in for the engine: it predicts with odometry and applies the compass only
when it is not flagged, so the prior the compass is checked against is the one a real run
would have.

A reading is *disturbed* when its bias is >= 10 deg (3.3 compass sigmas; below that a
bias cannot be told from noise) and *clean* when its bias is < 1 deg; the readings in
between (the tails of a pass) are reported separately, with no target.

The target is judged on the tests at the compass's stated noise (the robot file's
``sigma_deg`` and ``offset_deg`` as they are: ``learn: {offset: false, sigma: false}``).
The same logs with both learnt (the default; a heading fix of 0.3 deg at every reading
stands for the Hough fixes the engine gives the compass to learn from) are printed after,
with no target: a fifth of the readings here are tails of a pass (1-10 deg), which the
learnt noise partly takes in (it is the noise of this compass as it reads).

Run: ``.venv/bin/python -m bench compass``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from fusion.geometry import wrap_angle
from fusion.types import CompassRecord, Cycle, Estimate, OdometryRecord, Pose
from localizers.base import LocalizerInput
from localizers.compass import CompassConfig, CompassLocalizer
from localizers.compass_calib import CompassLearnConfig, CompassLearnState

DT = 0.1
DURATION_S = 300.0
SIGMA_DEG = 3.0
DISTURBED_DEG = 10.0
CLEAN_DEG = 1.0
TARGET_FLAGGED = 0.95
TARGET_FALSE = 0.02
LOGS = 15
FIXED = CompassLearnConfig(offset=False, sigma=False)
REF_VAR = math.radians(0.3) ** 2


def _bias(rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    """Compass bias (radians) of robots passing by, at times ``t``."""
    bias = np.zeros_like(t)
    tc = rng.uniform(5.0, 10.0)
    while tc < t[-1]:
        peak = math.radians(rng.uniform(40.0, 80.0)) * rng.choice([-1.0, 1.0])
        d_min = rng.uniform(0.4, 0.8)
        v = rng.uniform(0.5, 1.5)
        d = np.sqrt(d_min**2 + (v * (t - tc)) ** 2)
        bias += peak * (d_min / d) ** 3
        tc += rng.uniform(10.0, 20.0)
    return bias


def run(seed: int, learn: CompassLearnConfig = FIXED
        ) -> tuple[np.ndarray, np.ndarray, float, CompassLearnState]:
    """Simulate one log; returns |bias| (deg) and flags per reading, us per update, and
    what the compass learnt by the end."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, DURATION_S, DT)
    omega = 0.5 * np.sin(0.21 * t) + 0.3 * np.sin(0.047 * t + 1.0)  # rad/s
    true = np.cumsum(omega * DT)
    steps = np.diff(true, prepend=0.0)
    odo = np.cumsum(steps + rng.normal(0.0, 1.0, t.size) * 0.1 * np.abs(steps))
    bias = _bias(rng, t)
    compass = true + bias + rng.normal(0.0, math.radians(SIGMA_DEG), t.size)
    ref_noise = rng.normal(0.0, math.sqrt(REF_VAR), t.size)

    loc = CompassLocalizer("compass", CompassConfig(sigma_deg=SIGMA_DEG, learn=learn))
    theta, var = float(compass[0]), math.radians(SIGMA_DEG) ** 2
    flags = np.zeros(t.size, dtype=bool)
    spent = 0.0
    for k in range(t.size):
        if k:
            rot = float(odo[k] - odo[k - 1])
            theta = wrap_angle(theta + rot)
            var += (0.1 * rot) ** 2 + 1e-6
        cycle = Cycle(float(t[k]), OdometryRecord(float(t[k]), Pose(0.0, 0.0, float(odo[k]))),
                      (CompassRecord(float(t[k]), wrap_angle(float(compass[k]))),))
        prior = Estimate(float(t[k]), Pose(0.0, 0.0, theta), np.diag([1.0, 1.0, var]))
        inp = LocalizerInput(cycle, prior, "track", lambda _t: np.zeros(3))
        t0 = time.perf_counter()
        report = loc.update(inp)
        spent += time.perf_counter() - t0
        # a full fix of another localizer at every reading (a Hough fix's 0.3 deg): what
        # the engine gives the compass to learn from
        loc.heading_reference(float(t[k]), wrap_angle(float(true[k]) + float(ref_noise[k])),
                              REF_VAR)
        flags[k] = bool(report.quality["disturbed"])
        if not flags[k] and report.constraint is not None:
            r_var = float(report.constraint.R[0, 0])  # the report's noise, learnt or stated
            gain = var / (var + r_var)
            theta = wrap_angle(theta + gain * wrap_angle(float(report.constraint.z[0]) - theta))
            var *= 1.0 - gain
    return np.degrees(np.abs(bias)), flags, spent / t.size * 1e6, loc.calibration.state()


def measure(learn: CompassLearnConfig) -> bool:
    """Run the logs with ``learn`` and print the figures; returns whether the targets are
    met."""
    biases, flags, times, learnt = [], [], [], []
    worst_hit, worst_false = 1.0, 0.0
    for group in range(LOGS // 5):  # also the worst group of 5 logs, to show the spread
        gb, gf = [], []
        for seed in range(5 * group, 5 * group + 5):
            b, f, us, state = run(seed, learn)
            gb.append(b)
            gf.append(f)
            times.append(us)
            learnt.append(state)
        b, f = np.concatenate(gb), np.concatenate(gf)
        worst_hit = min(worst_hit, float(f[b >= DISTURBED_DEG].mean()))
        worst_false = max(worst_false, float(f[b < CLEAN_DEG].mean()))
        biases += gb
        flags += gf
    bias = np.concatenate(biases)
    flag = np.concatenate(flags)
    disturbed = bias >= DISTURBED_DEG
    clean = bias < CLEAN_DEG
    grey = ~disturbed & ~clean
    hit = float(flag[disturbed].mean())
    false = float(flag[clean].mean())
    print(f"  disturbed readings (bias >= {DISTURBED_DEG:g} deg): {disturbed.sum():5d},"
          f" flagged {100 * hit:6.2f} %  (target >= 95 %)"
          f"  {'PASS' if hit >= TARGET_FLAGGED else 'FAIL'}")
    print(f"  clean readings (bias < {CLEAN_DEG:g} deg):      {clean.sum():5d},"
          f" flagged {100 * false:6.2f} %  (target <= 2 %)"
          f"   {'PASS' if false <= TARGET_FALSE else 'FAIL'}")
    for lo, hi in ((10, 20), (20, 40), (40, 90)):
        band = (bias >= lo) & (bias < hi)
        print(f"    bias {lo:2d}-{hi:2d} deg: {band.sum():5d} readings, flagged"
              f" {100 * float(flag[band].mean()):6.2f} %")
    print(f"  (no target) bias {CLEAN_DEG:g}-{DISTURBED_DEG:g} deg: {grey.sum()} readings,"
          f" flagged {100 * float(flag[grey].mean()):.1f} %")
    print(f"  worst group of 5 logs: flagged {100 * worst_hit:.2f} % of disturbed,"
          f" {100 * worst_false:.2f} % of clean")
    if learn.offset or learn.sigma:
        offs = [s.offset_deg for s in learnt]
        sigs = [s.sigma_deg for s in learnt]
        print(f"  learnt by the end of each log: offset {min(offs):+.2f} to {max(offs):+.2f} deg"
              f" (none simulated), noise {min(sigs):.2f} to {max(sigs):.2f} deg"
              f" ({SIGMA_DEG:g} simulated, besides the passes)")
    print(f"  one compass update: {float(np.median(times)):.1f} us")
    return hit >= TARGET_FLAGGED and false <= TARGET_FALSE


def main() -> None:
    print(f"{LOGS} logs x {DURATION_S:.0f} s at 10 Hz, passes biasing the compass by 40-80 deg"
          f" (compass sigma {SIGMA_DEG:g} deg); the tests at the stated noise and offset:")
    ok = measure(FIXED)
    print("the same logs, the offset and the noise learnt (the default; no target):")
    measure(CompassLearnConfig())
    print(f"compass: {'PASS' if ok else 'FAIL'}")


if __name__ == "__main__":
    main()
