"""The compass localizer: offset, heading constraint, and the three disturbance tests."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from unchecked_values import unchecked

from fusion.types import (
    CompassRecord,
    ContextRecord,
    Cycle,
    Estimate,
    OdometryRecord,
    Pose,
    Record,
    Report,
    ReportStatus,
)
from localizers.base import LocalizerInput, MatchMode
from localizers.compass import CompassConfig, CompassLocalizer
from localizers.compass_calib import CompassLearnConfig

FIXED = CompassLearnConfig(offset=False, sigma=False)
"""The robot file's offset and noise as they are: the tests of the disturbance tests' gates
(learning is tests/compass/test_compass_calib.py's)."""


def step(
    loc: CompassLocalizer, t: float, heading: float | None, *, odo_theta: float = 0.0,
    prior_theta: float = 0.0, prior_var: float = 1e-4, mode: MatchMode = "track",
    strength: float | None = None, rec_t: float | None = None, turned_since: float = 0.0,
) -> Report:
    records: tuple[CompassRecord, ...] = ()
    if heading is not None:
        rt = t if rec_t is None else rec_t
        records = (unchecked(CompassRecord, rt, heading, field_strength=strength),)
    odo = OdometryRecord(t, Pose(0.0, 0.0, odo_theta))
    prior = Estimate(t, Pose(1.0, 2.0, prior_theta), np.diag([0.1, 0.1, prior_var]))
    return loc.update(LocalizerInput(Cycle(t, odo, records), prior, mode,
                                     lambda _t: np.array([0.0, 0.0, turned_since])))


def test_no_record() -> None:
    r = step(CompassLocalizer("compass", CompassConfig()), 0.0, None)
    assert r.status is ReportStatus.NONE
    assert r.reason == "no compass record this cycle"


def test_non_finite_heading() -> None:
    r = step(CompassLocalizer("compass", CompassConfig()), 0.0, math.nan)
    assert r.status is ReportStatus.NONE
    assert r.reason == "compass heading not finite"


def test_offset_and_partial_heading_constraint() -> None:
    loc = CompassLocalizer("compass", CompassConfig(offset_deg=10.0, sigma_deg=2.0, learn=FIXED))
    r = step(loc, 0.0, 0.3, prior_theta=0.3 + math.radians(10.0))
    assert r.status is ReportStatus.PARTIAL
    assert r.reason == "heading only"
    assert r.pose is not None
    assert r.pose.theta == pytest.approx(0.3 + math.radians(10.0))
    assert (r.pose.x, r.pose.y) == (1.0, 2.0)
    c = r.constraint
    assert c is not None
    np.testing.assert_array_equal(c.H, [[0.0, 0.0, 1.0]])
    assert c.z[0] == pytest.approx(0.3 + math.radians(10.0))
    assert c.R[0, 0] == pytest.approx(math.radians(2.0) ** 2)
    assert c.angular.tolist() == [True]
    assert r.cov is not None
    assert r.cov[0, 0] == 1e6
    assert r.cov[2, 2] == pytest.approx(c.R[0, 0])
    assert r.quality["disturbed"] is False
    assert r.quality["reason"] == ""


def test_offset_wraps() -> None:
    loc = CompassLocalizer("compass", CompassConfig(offset_deg=90.0))
    r = step(loc, 0.0, 3.0, prior_theta=3.0 + math.pi / 2, mode="global")
    assert r.pose is not None
    assert r.pose.theta == pytest.approx(3.0 + math.pi / 2 - 2 * math.pi)


def test_record_brought_to_the_cycle_with_odometry() -> None:
    loc = CompassLocalizer("compass", CompassConfig())
    r = step(loc, 1.0, 0.2, rec_t=0.95, turned_since=0.05, prior_theta=0.25)
    assert r.constraint is not None
    assert r.constraint.z[0] == pytest.approx(0.25)
    assert r.quality["disturbed"] is False


def test_disagreement_with_prediction() -> None:
    loc = CompassLocalizer("compass", CompassConfig(sigma_deg=3.0, gate_sigma=3.0, learn=FIXED))
    # prior sigma 2 deg: gate = 3 * sqrt(2^2 + 3^2) = 10.8 deg
    r = step(loc, 0.0, math.radians(20.0), prior_var=math.radians(2.0) ** 2)
    assert r.status is ReportStatus.PARTIAL
    assert r.quality["disturbed"] is True
    assert r.quality["reason"] == "disagreement"
    assert r.quality["disagreement_deg"] == pytest.approx(20.0)
    assert r.reason == (
        "heading only; disturbed: heading differs from the prediction by 20.0 deg (gate 10.8 deg)"
    )
    ok = step(CompassLocalizer("c", CompassConfig()), 0.0, math.radians(8.0),
              prior_var=math.radians(2.0) ** 2)
    assert ok.quality["disturbed"] is False


def test_disagreement_skipped_when_prior_unknown() -> None:
    loc = CompassLocalizer("compass", CompassConfig())
    assert step(loc, 0.0, 2.0, mode="global").quality["disturbed"] is False
    loc.reset()
    assert step(loc, 0.0, 2.0, prior_var=1.0).quality["disturbed"] is False  # sigma 57 deg


def test_compass_turns_while_odometry_does_not() -> None:
    loc = CompassLocalizer("compass", CompassConfig())
    assert step(loc, 0.0, 0.0, prior_var=10.0).quality["disturbed"] is False
    r = step(loc, 0.5, math.radians(30.0), prior_var=10.0)
    assert r.quality["disturbed"] is True
    assert r.quality["reason"] == "turn_mismatch"
    assert r.quality["turn_mismatch_deg"] == pytest.approx(30.0)
    assert r.reason == (
        "heading only; disturbed: compass turned 30.0 deg while odometry turned 0.0 deg"
    )


def test_odometry_turns_while_compass_does_not() -> None:
    loc = CompassLocalizer("compass", CompassConfig())
    step(loc, 0.0, 0.0, prior_var=10.0)
    r = step(loc, 0.5, 0.0, odo_theta=math.radians(45.0), prior_var=10.0)
    assert r.quality["reason"] == "turn_mismatch"
    assert r.reason.endswith("compass turned 0.0 deg while odometry turned 45.0 deg")


def test_turning_together_is_clean_and_reference_expires() -> None:
    loc = CompassLocalizer("compass", CompassConfig(turn_window_s=2.0))
    step(loc, 0.0, 0.1, odo_theta=1.0, prior_var=10.0)
    r = step(loc, 1.0, 0.6, odo_theta=1.5, prior_var=10.0)
    assert r.quality["disturbed"] is False
    assert r.quality["turn_mismatch_deg"] == pytest.approx(0.0, abs=1e-9)
    r = step(loc, 4.0, 2.0, odo_theta=1.5, prior_var=10.0)  # reference 3 s old: no test
    assert r.quality["disturbed"] is False
    assert r.quality["turn_mismatch_deg"] is None


def test_disturbed_reading_is_not_a_reference() -> None:
    loc = CompassLocalizer("compass", CompassConfig())
    step(loc, 0.0, 0.0, prior_var=10.0)
    assert step(loc, 0.1, 1.0, prior_var=10.0).quality["disturbed"] is True
    # back to the clean value: agrees with the clean reference again
    assert step(loc, 0.2, 0.0, prior_var=10.0).quality["disturbed"] is False


def test_field_strength_band() -> None:
    loc = CompassLocalizer("compass", CompassConfig(field_strength_range=(40.0, 60.0)))
    r = step(loc, 0.0, 0.0, strength=75.0)
    assert r.quality["reason"] == "field_strength"
    assert r.quality["field_strength"] == 75.0
    assert r.reason == "heading only; disturbed: field strength 75 outside [40, 60]"
    assert step(loc, 0.1, 0.0, strength=50.0).quality["disturbed"] is False
    assert step(loc, 0.2, 0.0).quality["disturbed"] is False  # no strength given: no test


def test_several_reasons_are_joined() -> None:
    loc = CompassLocalizer("compass", CompassConfig(field_strength_range=(40.0, 60.0)))
    step(loc, 0.0, 0.0)
    r = step(loc, 0.1, 1.0, strength=90.0)
    assert r.quality["reason"] == "field_strength+turn_mismatch+disagreement"


def test_last_record_of_the_cycle_is_used() -> None:
    loc = CompassLocalizer("compass", CompassConfig())
    odo = OdometryRecord(1.0, Pose(0.0, 0.0, 0.0))
    recs = (CompassRecord(0.9, 0.1), CompassRecord(1.0, 0.2))
    prior = Estimate(1.0, Pose(0.0, 0.0, 0.2), np.eye(3) * 0.01)
    r = loc.update(LocalizerInput(Cycle(1.0, odo, recs), prior, "track", lambda t: np.zeros(3)))
    assert r.constraint is not None
    assert r.constraint.z[0] == pytest.approx(0.2)
    assert r.quality["count"] == 2


def test_config_band_must_be_ordered() -> None:
    with pytest.raises(ValidationError,
                       match="field_strength_range must be \\[low, high\\] with low < high"):
        CompassConfig(field_strength_range=(5.0, 1.0))


def test_twice_in_a_row_beyond_pair_sigma() -> None:
    loc = CompassLocalizer("compass", CompassConfig(learn=FIXED))  # gate 2.75, pair 2.25
    var = math.radians(1.0) ** 2  # scale sqrt(1 + 9) = 3.16 deg: gate 8.7, pair 7.1 deg
    assert step(loc, 0.0, math.radians(8.0), prior_var=var).quality["disturbed"] is False
    r = step(loc, 0.1, math.radians(8.0), prior_var=var)
    assert r.quality["reason"] == "disagreement"
    assert r.reason == (
        "heading only; disturbed: heading differs from the prediction by 8.0 deg"
        " (twice in a row beyond 2.25 sigma)"
    )
    loc.reset()
    step(loc, 0.0, math.radians(8.0), prior_var=var)
    assert step(loc, 0.1, math.radians(-8.0), prior_var=var).quality["disturbed"] is False


def test_tail_of_a_disturbance_is_flagged() -> None:
    loc = CompassLocalizer("compass", CompassConfig(learn=FIXED))  # release 1.5 sigma: 4.7 deg
    var = math.radians(1.0) ** 2
    assert step(loc, 0.0, math.radians(20.0), prior_var=var).quality["disturbed"] is True
    assert step(loc, 0.1, math.radians(-6.0), prior_var=var).quality["disturbed"] is True
    assert step(loc, 0.2, math.radians(2.0), prior_var=var).quality["disturbed"] is False
    assert step(loc, 0.3, math.radians(-6.0), prior_var=var).quality["disturbed"] is False


def test_after_a_displacement_the_crash_turn_is_not_held_against_the_compass() -> None:
    """A crash turns the robot 40 degrees and odometry does not see it: without
    ``displaced()`` the turn test flags the (right) compass, after it the reading is clean
    and the next reading is tested against it."""
    loc = CompassLocalizer("compass", CompassConfig())
    assert step(loc, 0.0, 0.0, prior_var=10.0).quality["disturbed"] is False
    assert step(loc, 0.5, math.radians(40.0), prior_var=10.0).quality["disturbed"] is True
    loc.displaced()
    r = step(loc, 0.6, math.radians(40.0), prior_var=10.0)
    assert r.quality["disturbed"] is False
    assert r.quality["turn_mismatch_deg"] is None  # no reference: not tested
    # the reading after the displacement is the new reference of the turn test
    later = step(loc, 0.7, math.radians(70.0), prior_var=10.0)
    assert later.quality["reason"] == "turn_mismatch"
    assert later.quality["turn_mismatch_deg"] == pytest.approx(30.0)


def test_constant_arrays_are_built_once_read_only_and_equal_to_fresh_ones() -> None:
    # the reference: what every report built afresh before they were cached
    cfg = CompassConfig(sigma_deg=2.5, learn=FIXED)
    loc = CompassLocalizer("compass", cfg)
    r1 = step(loc, 0.0, 0.3)
    r2 = step(loc, 0.1, 0.31)
    sigma = math.radians(2.5)
    for r in (r1, r2):
        c = r.constraint
        assert c is not None
        assert r.cov is not None
        assert np.array_equal(c.H, np.array([[0.0, 0.0, 1.0]]))
        assert np.array_equal(c.R, np.array([[sigma * sigma]]))
        assert np.array_equal(c.angular, np.array([True]))
        assert np.array_equal(r.cov, np.diag([1e6, 1e6, sigma * sigma]))
        for a in (c.H, c.R, c.angular, r.cov):
            assert not a.flags.writeable
        assert c.z.flags.writeable  # the heading is the report's own
    assert r1.constraint is not None
    assert r2.constraint is not None
    assert r1.constraint.z[0] != r2.constraint.z[0]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", [0, 1, 2])
def test_non_finite_motion_is_no_turn(bad: float, where: int) -> None:
    """A motion to the cycle's time that is not finite turns the record by nothing."""
    motion = np.array([0.01, 0.02, 0.2])
    motion[where] = bad
    loc = CompassLocalizer("compass", CompassConfig())
    odo = OdometryRecord(1.0, Pose(0.0, 0.0, 0.0))
    prior = Estimate(1.0, Pose(1.0, 2.0, 0.0), np.diag([0.1, 0.1, 1e-4]))
    r = loc.update(LocalizerInput(Cycle(1.0, odo, (CompassRecord(0.9, 0.1),)), prior, "track",
                                  lambda _t: motion))
    assert r.pose is not None
    assert r.pose.theta == 0.1


@pytest.mark.parametrize("headings", [(0.1, math.nan), (math.nan, 0.2, 0.3, math.nan),
                                      (math.nan, math.nan), (0.4,), ()])
def test_the_last_finite_compass_record_is_reported_and_all_are_counted(
        headings: tuple[float, ...]) -> None:
    """Among a cycle's records (other kinds mixed in), the compass ones are counted and
    the last finite one reported; none finite, or none at all, give no heading."""
    others: list[Record] = [ContextRecord(1.0, {"task": "play"}),
                            OdometryRecord(1.0, Pose(0.0, 0.0, 0.0))]
    recs: list[Record] = []
    for h in headings:
        recs += [unchecked(CompassRecord, 1.0, h), others[len(recs) % 2]]
    loc = CompassLocalizer("compass", CompassConfig())
    odo = OdometryRecord(1.0, Pose(0.0, 0.0, 0.0))
    prior = Estimate(1.0, Pose(1.0, 2.0, 0.0), np.diag([0.1, 0.1, 1e-4]))
    r = loc.update(LocalizerInput(Cycle(1.0, odo, tuple(recs)), prior, "track",
                                  lambda _t: np.zeros(3)))
    finite = [h for h in headings if math.isfinite(h)]
    assert r.quality["count"] == len(headings)
    if finite:
        assert r.pose is not None
        assert r.pose.theta == finite[-1]
    else:
        assert r.status is ReportStatus.NONE
        assert r.reason == ("compass heading not finite" if headings
                            else "no compass record this cycle")
