"""The noise figures a scenario sets, by the names ``fusion calibrate`` gives its estimates.

The calibration round trip (tests/calibrate/test_calibrate.py, bench/bench_calibrate.py) simulates a
scenario and compares each estimate with the figure the simulator used; this is the one
table of which scenario key is which calibrated figure.
"""

from __future__ import annotations

from fusion.sim.scenario import Scenario

__all__ = ["calibration_truth"]


def calibration_truth(scenario: Scenario) -> dict[str, float]:
    """``figure name -> value`` of every figure the calibration estimates and the scenario
    sets: the odometry's systematic error and diffusion always, the compass's noise and bias
    (and its disturbance radius) when it has a compass (with interference), the landmarks'
    bearing and range noise (and a false-detection rate of 0: the simulator makes none)
    when it has landmarks."""
    o = scenario.odometry
    out = {
        "odometry.systematic.trans_scale": 1.0 + o.scale_trans,
        "odometry.systematic.rot_scale": 1.0 + o.scale_rot,
        "odometry.systematic.drift_per_m": o.drift_rad_per_m,
        "odometry.diffusion.trans_sigma": o.trans_sigma,
        "odometry.diffusion.lateral_sigma": o.lateral_sigma,
        "odometry.diffusion.rot_sigma": o.rot_sigma,
        "odometry.diffusion.rot_sigma_per_m": o.rot_sigma_per_m,
    }
    c = scenario.sensors.compass
    if c is not None:
        out["compass.sigma_deg"] = c.sigma_deg
        out["compass.bias_deg"] = c.bias_deg
        if c.interference is not None:
            out["compass.disturbance_radius_m"] = c.interference.radius_m
    lm = scenario.sensors.landmarks
    if lm is not None:
        out["landmarks.bearing_sigma_deg"] = lm.bearing_sigma_deg
        if lm.range:
            out["landmarks.range_sigma_m"] = lm.range_sigma_m
            out["landmarks.range_sigma_frac"] = lm.range_sigma_frac
        out["landmarks.false_rate"] = 0.0
    return out
