"""The odometry localizer: increments, error model, jumps, distance/time since a fix."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from unchecked_values import unchecked

from fusion.geometry import compose
from fusion.types import Cycle, Estimate, OdometryRecord, Pose, Report, ReportStatus
from localizers.base import LocalizerInput
from localizers.motion import FourAlpha, predict
from localizers.odometry import OdometryConfig, OdometryLocalizer


def feed(loc: OdometryLocalizer, t: float, pose: tuple[float, float, float]) -> Report:
    rec = OdometryRecord(t, unchecked(Pose, *pose))
    prior = Estimate(t, Pose(0.0, 0.0, 0.0), np.eye(3))
    return loc.update(LocalizerInput(Cycle(t, rec), prior, "track", lambda _t: np.zeros(3)))


def test_first_record_has_no_increment() -> None:
    loc = OdometryLocalizer("odometry", OdometryConfig())
    r = feed(loc, 0.0, (1.0, 2.0, 0.3))
    assert r.status is ReportStatus.NONE
    assert r.reason == "first odometry record: no increment yet"
    assert loc.increment() is None
    assert r.quality["jump"] is False
    assert r.quality["has_fix"] is False


def test_increment_is_relative_motion_with_four_alpha_cov() -> None:
    cfg = OdometryConfig(a1=0.02, a2=0.001, a3=0.03, a4=0.002)
    loc = OdometryLocalizer("odo", cfg)
    feed(loc, 0.0, (1.0, 1.0, math.pi / 2))
    r = feed(loc, 0.1, (1.0, 1.1, math.pi / 2 + 0.05))  # 10 cm forward, turning left
    inc = loc.increment()
    assert inc is not None
    assert not inc.jump
    np.testing.assert_allclose(inc.u, [0.1, 0.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(inc.measured, inc.u)
    _, cov = predict(np.zeros(3), np.zeros((3, 3)), inc.u, FourAlpha(0.02, 0.001, 0.03, 0.002))
    np.testing.assert_allclose(inc.cov, cov)
    # what the calibration's prior (5 %, 5 %, 0.03 rad/m) adds along this increment, the
    # estimate at heading 0: B diag(sigma^2) B^T with B = d pose / d (kt, kr, kd)
    B = np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.05, 0.1]])
    np.testing.assert_allclose(inc.extra_cov, B @ np.diag([0.05**2, 0.05**2, 0.03**2]) @ B.T,
                               atol=1e-15)
    off = OdometryLocalizer("odo", cfg.model_copy(
        update={"self_calibrate": cfg.self_calibrate.model_copy(update={"enabled": False})}))
    feed(off, 0.0, (1.0, 1.0, math.pi / 2))
    feed(off, 0.1, (1.0, 1.1, math.pi / 2 + 0.05))
    inc = off.increment()
    assert inc is not None
    assert np.all(inc.extra_cov == 0.0)
    assert inc.dt == pytest.approx(0.1)
    assert r.reason == "odometry is relative motion only: see increment()"
    assert r.quality["speed_mps"] == pytest.approx(1.0)
    assert r.quality["turn_rate_dps"] == pytest.approx(math.degrees(0.5))
    assert r.quality["step_m"] == pytest.approx(0.1)
    assert r.quality["dt_s"] == pytest.approx(0.1)


def test_backwards_is_plausible() -> None:
    loc = OdometryLocalizer("odo", OdometryConfig())
    feed(loc, 0.0, (0.0, 0.0, 0.0))
    feed(loc, 0.1, (-0.1, 0.0, 0.0))
    inc = loc.increment()
    assert inc is not None
    assert not inc.jump
    np.testing.assert_allclose(inc.u, [-0.1, 0.0, 0.0], atol=1e-12)


def test_linear_jump_is_not_integrated() -> None:
    cfg = OdometryConfig(max_linear_speed_mps=2.0, max_angular_speed_dps=180.0)
    loc = OdometryLocalizer("odo", cfg)
    feed(loc, 0.0, (0.0, 0.0, 0.0))
    r = feed(loc, 0.1, (1.5, 0.0, 0.0))
    inc = loc.increment()
    assert inc is not None
    assert inc.jump
    np.testing.assert_allclose(inc.u, np.zeros(3))
    np.testing.assert_allclose(inc.measured, [1.5, 0.0, 0.0])
    d = 2.0 * 0.1
    a = math.radians(180.0) * 0.1
    np.testing.assert_allclose(inc.extra_cov, np.diag([d * d, d * d, a * a]))
    assert r.status is ReportStatus.NONE
    assert r.quality["jump"] is True
    assert r.quality["speed_mps"] == pytest.approx(15.0)
    assert r.quality["jumps_since_fix"] == 1
    assert r.quality["dist_since_fix_m"] == 0.0
    assert r.reason == (
        "odometry jump: 1.500 m in 0.100 s (max 2 m/s); hold the pose and grow the"
        " covariance instead of integrating it"
    )


def test_angular_jump() -> None:
    loc = OdometryLocalizer("odo", OdometryConfig(max_angular_speed_dps=90.0))
    feed(loc, 0.0, (0.0, 0.0, 0.0))
    r = feed(loc, 0.1, (0.0, 0.0, math.radians(60.0)))
    assert r.quality["jump"] is True
    assert r.reason == (
        "odometry jump: 60.0 deg in 0.100 s (max 90 deg/s); hold the pose and grow the"
        " covariance instead of integrating it"
    )


def test_margin_tolerates_jitter() -> None:
    loc = OdometryLocalizer("odo", OdometryConfig(max_linear_speed_mps=1.0, jump_margin_m=0.05))
    feed(loc, 0.0, (0.0, 0.0, 0.0))
    assert feed(loc, 0.1, (0.14, 0.0, 0.0)).quality["jump"] is False
    assert feed(loc, 0.2, (0.30, 0.0, 0.0)).quality["jump"] is True


def test_motion_at_zero_dt_is_a_jump_with_finite_figures() -> None:
    loc = OdometryLocalizer("odo", OdometryConfig())
    feed(loc, 1.0, (0.0, 0.0, 0.0))
    r = feed(loc, 1.0, (0.5, 0.0, 0.0))
    assert r.quality["jump"] is True
    assert all(isinstance(v, int | float) and math.isfinite(float(v))
               for k, v in r.quality.items() if k != "has_fix")


def test_distance_and_time_since_fix() -> None:
    loc = OdometryLocalizer("odo", OdometryConfig())
    feed(loc, 10.0, (0.0, 0.0, 0.0))
    feed(loc, 10.1, (0.1, 0.0, 0.0))
    r = feed(loc, 10.2, (0.2, 0.0, 0.0))
    assert r.quality["dist_since_fix_m"] == pytest.approx(0.2)
    assert r.quality["time_since_fix_s"] == pytest.approx(0.2)
    assert r.quality["has_fix"] is False
    loc.fix_accepted(10.2)
    r = feed(loc, 10.3, (0.2, 0.1, 0.0))
    assert r.quality["dist_since_fix_m"] == pytest.approx(0.1)
    assert r.quality["time_since_fix_s"] == pytest.approx(0.1)
    assert r.quality["has_fix"] is True
    loc.reset()
    r = feed(loc, 20.0, (5.0, 5.0, 0.0))
    assert r.quality["has_fix"] is False
    assert r.quality["dist_since_fix_m"] == 0.0


def test_non_finite_pose() -> None:
    loc = OdometryLocalizer("odo", OdometryConfig())
    r = feed(loc, 0.0, (math.nan, 0.0, 0.0))
    assert r.status is ReportStatus.NONE
    assert r.reason == "odometry pose is not finite"


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-3.1, 3.1)),
    st.floats(-0.1, 0.1), st.floats(-0.05, 0.05), st.floats(-0.3, 0.3),
)
def test_increment_composes_back(start: tuple[float, float, float], dx: float, dy: float,
                                 dth: float) -> None:
    loc = OdometryLocalizer("odo", OdometryConfig())
    end = compose(np.array(start), np.array([dx, dy, dth]))
    feed(loc, 0.0, start)
    feed(loc, 0.1, (float(end[0]), float(end[1]), float(end[2])))
    inc = loc.increment()
    assert inc is not None
    assert not inc.jump
    back = compose(np.array(start), inc.u)
    np.testing.assert_allclose(back[:2], end[:2], atol=1e-9)
    assert abs(math.remainder(back[2] - end[2], 2 * math.pi)) < 1e-9


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValidationError, match="greater than or equal to 0"):
        OdometryConfig(a1=-0.1)
    with pytest.raises(ValidationError, match="greater than 0"):
        OdometryConfig(max_linear_speed_mps=0.0)
    assert OdometryConfig(a3=0.5).motion_model() == FourAlpha(0.01, 0.0005, 0.5, 0.0001)


def _reference_figures(cfg: OdometryConfig, prev: np.ndarray, pose: np.ndarray, t0: float,
                       t: float, usual: float, credit: list[float]) -> dict[str, object]:
    """The jump test's figures as docs/localizers.md states them (numpy indexing, the
    radians converted every cycle), the motion judged over at least ``usual`` seconds
    plus the time a late record left unused (``credit``, linear and angular, updated in
    place)."""
    from fusion.geometry import relative

    measured = relative(prev, pose)
    dt = max(0.0, t - t0)
    step = math.hypot(float(measured[0]), float(measured[1]))
    turn = abs(float(measured[2]))
    base = max(dt, usual)
    max_step = cfg.max_linear_speed_mps * (base + credit[0])
    rate = math.radians(cfg.max_angular_speed_dps)
    max_turn = rate * (base + credit[1])
    jump = (step > max_step + cfg.jump_margin_m
            or turn > max_turn + math.radians(cfg.jump_margin_deg))
    for i, used in enumerate((step / cfg.max_linear_speed_mps, turn / rate)):
        left = max(0.0, credit[i] - max(0.0, used - base)) + max(0.0, min(dt - usual,
                                                                           base - used))
        credit[i] = 0.0 if jump else min(usual, left)
    speed = step / dt if dt > 0.0 else (0.0 if step == 0.0 else math.inf)
    rate = math.degrees(turn) / dt if dt > 0.0 else (0.0 if turn == 0.0 else math.inf)
    return {"jump": jump, "speed_mps": min(speed, 1e9), "turn_rate_dps": min(rate, 1e9),
            "step_m": step, "step_deg": math.degrees(turn), "dt_s": dt}


def test_bunched_stamps_are_no_jump_but_a_jump_still_is() -> None:
    """Records at 10 Hz, then one a millisecond after the previous: its 5 cm (and 10
    deg) are plausible over the log's usual 0.1 s, not over its own interval; at the
    log's start, with no usual interval yet, the same step is a jump, as is 3 m in the
    usual interval."""
    cfg = OdometryConfig(max_linear_speed_mps=1.5, max_angular_speed_dps=200.0)
    loc = OdometryLocalizer("odometry", cfg)
    for i in range(30):
        feed(loc, 0.1 * i, (0.04 * i, 0.0, 0.0))
    r = feed(loc, 2.901, (1.21, 0.0, math.radians(10.0)))
    assert r.quality["jump"] is False
    r = feed(loc, 3.0, (4.21, 0.0, math.radians(10.0)))
    assert r.quality["jump"] is True
    assert r.reason.startswith("odometry jump: 3.000 m in 0.099 s (max 1.5 m/s)")
    r = feed(loc, 3.001, (7.21, 0.0, math.radians(10.0)))
    assert r.reason.startswith("odometry jump: 3.000 m in 0.001 s (judged over 0.096 s: at "
                               "least the usual interval, and the time a late record left) "
                               "(max 1.5 m/s)")
    fresh = OdometryLocalizer("odometry", cfg)
    feed(fresh, 0.0, (0.0, 0.0, 0.0))
    r = feed(fresh, 0.001, (0.05, 0.0, math.radians(10.0)))
    assert r.quality["jump"] is True
    assert r.reason.startswith("odometry jump: 10.0 deg in 0.001 s (max 200 deg/s)")


def test_a_late_record_and_the_bunched_ones_after_it_share_their_time() -> None:
    """A CARMEN pattern (edmonton, 468.3-468.75 s): records every 0.1 s at 0.5 m/s, then in
    pairs a millisecond apart (the usual interval about 0.06 s), one 0.3 s late with only its
    0.15 m, then three a few hundredths of a second apart that catch up at 2.5 m/s (over
    the 1.5 m/s limit on their own intervals, and over the usual one): no jump, the late
    record (and each 0.1 s one after a millisecond pair: longer than the usual interval)
    left them its unused time, up to one usual interval. Kept up (three times over), that
    speed is a jump: the time left is used up."""
    cfg = OdometryConfig(max_linear_speed_mps=1.5, max_angular_speed_dps=300.0)

    def run(late: bool, bursts: int = 1) -> list[bool]:
        loc = OdometryLocalizer("odometry", cfg)
        t, x = 0.0, 0.0
        for i in range(60):
            feed(loc, t, (x, 0.0, 0.0))
            if i >= 10:  # the first ten on time
                feed(loc, t + 0.001, (x + 0.0005, 0.0, 0.0))
            t, x = t + 0.1, x + 0.05
        if late:
            t, x = t + 0.2, x + 0.10  # 0.3 s after the previous record, 0.15 m from it
            feed(loc, t, (x, 0.0, 0.0))
        jumps = []
        for dt, step in ((0.034, 0.085), (0.028, 0.069), (0.073, 0.18)) * bursts:
            t, x = t + dt, x + step
            jumps.append(feed(loc, t, (x, 0.0, 0.0)).quality["jump"] is True)
        return jumps

    assert run(late=True) == [False, False, False]
    kept_up = run(late=True, bursts=3)
    assert kept_up[:3] == [False, False, False]
    assert True in kept_up[3:]


def test_a_jump_leaves_the_next_record_its_usual_interval() -> None:
    """A real jump, then a record 5 ms later with the turn of a usual 0.1 s: the jump
    used up what was left, but the next record is still judged over the usual interval,
    not only its own 5 ms."""
    cfg = OdometryConfig(max_linear_speed_mps=1.5, max_angular_speed_dps=90.0,
                         jump_margin_deg=2.0)
    loc = OdometryLocalizer("odometry", cfg)
    for i in range(30):
        feed(loc, 0.1 * i, (0.0, 0.0, math.radians(6.0 * i)))
    assert feed(loc, 3.0, (1.0, 0.0, math.radians(180.0))).quality["jump"] is True
    assert feed(loc, 3.005, (1.0, 0.0, math.radians(186.0))).quality["jump"] is False


def test_figures_equal_the_reference_bit_for_bit() -> None:
    cfg = OdometryConfig(max_linear_speed_mps=1.5, max_angular_speed_dps=200.0,
                         jump_margin_deg=3.0)
    loc = OdometryLocalizer("odometry", cfg)
    rng = np.random.default_rng(7)
    t, pose = 0.0, np.zeros(3)
    r = feed(loc, t, (0.0, 0.0, 0.0))
    keys = list(r.quality)
    jumps = 0
    usual = 0.0  # the mean interval, weighted 0.05 a record, each within 1/4-4 usual ones
    credit = [0.0, 0.0]
    for _ in range(300):
        dt = float(rng.choice([0.0, 0.01, 0.033, 0.1]))
        scale = float(rng.choice([0.001, 0.05, 1.0]))
        new = compose(pose, rng.normal(size=3) * scale)
        r = feed(loc, t + dt, (float(new[0]), float(new[1]), float(new[2])))
        # Pose wraps its heading: the localizer sees the record's pose
        seen = Pose(float(new[0]), float(new[1]), float(new[2])).to_array()
        ref = _reference_figures(cfg, pose, seen, t, t + dt, usual, credit)
        if dt > 0.0:
            usual = (dt if usual == 0.0
                     else usual + 0.05 * (min(max(dt, 0.25 * usual), 4.0 * usual) - usual))
        assert list(r.quality) == keys  # same keys, same order
        assert {k: r.quality[k] for k in ref} == ref
        jumps += bool(ref["jump"])
        t, pose = t + dt, seen
    assert 0 < jumps < 300  # both paths were exercised
