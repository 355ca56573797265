"""The per-cycle fast paths give exactly what the general code gives.

Each fast path (the NaN test of rules/schema.py ``namespace_from_reports``, the
interpreter's gate cache, fusion/logio.py's range points and estimates writing) is
compared with a straightforward reference written here: the code the fast path replaced.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from typing import Any, cast

import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from schemas import STANDARD
from unchecked_values import unchecked

import fusion.merge
from fusion.cycles import CycleBuilder
from fusion.ekf import PoseEKF
from fusion.geometry import compose, inverse, wrap_angle, wrap_angle_array
from fusion.logio import EstimatesWriter, read_cycles, read_records
from fusion.merge import _merge_small, merge
from fusion.records import parse_record
from fusion.replay import OdometryTrack
from fusion.types import (
    Constraint,
    Cycle,
    Estimate,
    FieldMap,
    FloatArray,
    Landmark,
    LandmarkKind,
    LandmarkObservation,
    Mode,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Report,
    ReportStatus,
)
from localizers.base import LocalizerInput
from localizers.landmarks import Association, LandmarksConfig, associate
from localizers.landmarks.association import compatible
from localizers.landmarks.triangulation import _Q_FLOOR, _obs_arrays
from localizers.motion import FourAlpha, _noise, decompose, noise_rotations
from localizers.odometry import OdometryConfig, OdometryLocalizer
from rules.decision import Gate
from rules.interpreter import Interpreter
from rules.loader import load_rules_text
from rules.schema import Value, maybe_nan, namespace_from_reports

# --------------------------------------------------------------------------- namespace


def reference_namespace(reports: list[Report], engine: Mapping[str, Value],
                        context: Mapping[str, Value]) -> dict[str, Value]:
    out: dict[str, Value] = dict(context)
    for rep in reports:
        out[f"{rep.source}.valid"] = rep.valid
        for k, v in rep.quality.items():
            out[f"{rep.source}.{k}"] = v
    out.update(engine)
    for k, v in out.items():
        if isinstance(v, float) and math.isnan(v):
            out[k] = None
    return out


values = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 5), st.text(max_size=3),
    st.sampled_from([0.5, -0.0, math.inf, -math.inf, math.nan, np.float64("nan"),
                     np.float64(2.5)]),
)
figure_names = st.sampled_from(["lines", "inliers", "valid", "residual_m", "x", "t"])
reports_st = st.lists(
    st.builds(
        lambda src, ok, q: Report(src, 0.0, ReportStatus.POSE if ok else ReportStatus.NONE,
                                  quality=q),
        st.sampled_from(["hough", "compass", "odometry", "t"]),
        st.booleans(),
        st.dictionaries(figure_names, values, max_size=5),
    ),
    max_size=4,
)
flat_names = st.sampled_from(["t", "dt", "task", "hough.lines", "compass.valid", "crash"])


def same(a: dict[str, Value], b: dict[str, Value]) -> bool:
    """Same keys in the same order, same values of the same types (NaN: none left)."""
    return list(a) == list(b) and all(
        type(x) is type(y) and (x == y or x is y) for x, y in zip(a.values(), b.values(),
                                                                   strict=True))


@settings(max_examples=150, deadline=None)
@given(reports_st, st.dictionaries(flat_names, values, max_size=4),
       st.dictionaries(flat_names, values, max_size=4))
def test_namespace_is_the_reference_one(reports: list[Report], engine: dict[str, Value],
                                        context: dict[str, Value]) -> None:
    got = namespace_from_reports(iter(reports), engine, context)
    assert same(got, reference_namespace(reports, engine, context))


def test_namespace_of_many_sources_and_figures_is_the_reference() -> None:
    """Hundreds of sources and figures, NaN figures among them (one deep in the list, one
    a numpy float, one the very last value): the reference namespace, each NaN ``None``
    in its place."""
    reports = [Report(f"s{i}", 0.0, ReportStatus.NONE,
                      quality={f"f{j}": float(j) for j in range(i % 7)}
                      | ({"f_nan": np.float64("nan")} if i == 150 else {}))
               for i in range(300)]
    big: dict[str, Value] = {f"g{j}": j for j in range(400)}
    big["g200"] = math.nan
    big["g_last"] = math.nan
    many = [*reports, Report("big", 0.0, ReportStatus.POSE, quality=big)]
    engine: dict[str, Value] = {"t": 1.0}
    context: dict[str, Value] = {"task": "x"}
    got = namespace_from_reports(iter(many), engine, context)
    assert same(got, reference_namespace(many, engine, context))
    assert (got["s150.f_nan"], got["big.g200"], got["big.g_last"]) == (None, None, None)
    assert list(got)[-2:] == ["big.g_last", "t"]
    # task, 300 valid, their figures and f_nan, big.valid, 401 big figures, t
    assert len(got) == 1 + 300 + sum(i % 7 for i in range(300)) + 1 + 1 + 401 + 1


def test_maybe_nan() -> None:
    assert not maybe_nan([None, True, 3, 2.5, "x", math.inf])
    assert maybe_nan([1, math.nan])
    assert maybe_nan([np.float64("nan")])
    assert maybe_nan([np.array([1.0, 2.0])])  # type: ignore[list-item]  # undecided: True


# --------------------------------------------------------------------------- gates

GATED = """\
name: g
defaults:
  gates:
    hough: {max_correction_m: 0.5, max_correction_deg: 20, confirmations: 3,
            min_quality: {hough.inliers: 15}}
    landmarks: {min_quality: "landmarks.used >= 2"}
rules:
  - name: wide
    when: odometry.dist_since_fix_m > 3.0
    then:
      gates: {hough: {max_correction_m: "0.5 + 0.1 * odometry.dist_since_fix_m"}}
"""


def test_gates_follow_min_quality_and_expression_limits_every_cycle() -> None:
    it = Interpreter(load_rules_text(GATED, "g.yaml", STANDARD))
    cycles: list[tuple[dict[str, Value], Gate, Gate]] = [
        ({"hough.inliers": 20, "landmarks.used": 1},
         Gate(0.5, 20.0, 3, True), Gate(None, None, 0, False)),
        ({"hough.inliers": 10, "landmarks.used": 3},
         Gate(0.5, 20.0, 3, False), Gate(None, None, 0, True)),
        ({"hough.inliers": 20, "landmarks.used": 1},  # the first cycle's gates again
         Gate(0.5, 20.0, 3, True), Gate(None, None, 0, False)),
        ({"hough.inliers": 20, "odometry.dist_since_fix_m": 5.0},
         Gate(0.5 + 0.1 * 5.0, 20.0, 3, True), Gate(None, None, 0, False)),
        ({"hough.inliers": 20, "odometry.dist_since_fix_m": 6.0},
         Gate(0.5 + 0.1 * 6.0, 20.0, 3, True), Gate(None, None, 0, False)),
        ({}, Gate(0.5, 20.0, 3, False), Gate(None, None, 0, False)),
    ]
    for i, (vals, hough, landmarks) in enumerate(cycles):
        d = it.evaluate(float(i), vals)
        assert d.gates["hough"] == hough, i
        assert d.gates["landmarks"] == landmarks, i
        assert type(d.gates["hough"].quality_ok) is bool
        assert d.gates["odometry"] == Gate()


# --------------------------------------------------------------------------- range points


def reference_points(pts: list[Any]) -> np.ndarray[Any, Any] | None:
    """The points as the general code reads them, or None when the line is bad."""
    if not pts:
        return np.zeros((0, 2))
    for p in pts:
        if type(p) is not list or len(p) != 2:
            return None
        if not all(type(c) in (float, int) for c in p):
            return None
    return np.array(pts, dtype=np.float64).reshape(len(pts), 2)


coord = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.integers(-(2**63), 2**64 - 1),
    st.sampled_from([True, False, None, "1.5", "ab", [1.0], {"a": 1}]),
)
point = st.one_of(st.lists(coord, min_size=2, max_size=2),
                  st.lists(coord, min_size=0, max_size=3), coord)


def read_points(line: bytes, text: bool) -> tuple[RangePointsRecord | None, list[str]]:
    warnings: list[str] = []
    src: io.BytesIO | io.StringIO = (io.StringIO(line.decode()) if text
                                     else io.BytesIO(line))
    recs = list(read_records(src, on_warning=lambda w: warnings.append(w.message)))
    assert len(recs) <= 1
    rec = recs[0] if recs else None
    assert rec is None or isinstance(rec, RangePointsRecord)
    return rec, warnings


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.lists(st.floats(-10, 10), min_size=2, max_size=2), point),
                max_size=6),
       st.sampled_from([{}, {"note": "u"}, {"f": 1}]), st.booleans())
def test_range_points_read_as_the_general_code_does(pts: list[Any], extra: dict[str, Any],
                                                    text: bool) -> None:
    line = orjson.dumps({"t": 1.0, "type": "range_points", "points": pts, **extra})
    rec, warnings = read_points(line, text)
    want = reference_points(pts)
    if want is None:
        assert rec is None
        assert len(warnings) == 1
        assert warnings[0].startswith("<stream>:1: range_points.points")
    else:
        assert rec is not None
        assert not warnings
        got = rec.points
        assert got.dtype == np.float64
        assert got.shape == want.shape
        assert got.flags.c_contiguous
        assert not got.flags.writeable
        assert got.tobytes() == want.tobytes()


@pytest.mark.parametrize(("points", "message"), [
    ("[[1, true]]", "range_points.points[0][1]: expected a number, got true"),
    ("[[1, 2], [false, 2]]", "range_points.points[1][0]: expected a number, got false"),
    ('[[1, "x"]]', "range_points.points[0][1]: expected a number, got a string"),
    ('["ab"]', "range_points.points[0]: expected [x, y], got a string"),
    ('[{"a": 1, "b": 2}]', "range_points.points[0]: expected [x, y], got an object"),
    ("[[1, null]]", "range_points.points[0][1]: expected a number, got null"),
    ("[[1, [2]]]", "range_points.points[0][1]: expected a number, got an array of 1"),
    ("[[1, 2, 3]]", "range_points.points[0]: expected [x, y], got an array of 3"),
])
@pytest.mark.parametrize("text", [False, True])
def test_bad_points_are_reported_as_before(points: str, message: str, text: bool) -> None:
    line = b'{"t": 1.0, "type": "range_points", "points": ' + points.encode() + b"}\n"
    rec, warnings = read_points(line, text)
    assert rec is None
    assert warnings == [f"<stream>:1: {message}"]


# --------------------------------------------------------------------------- estimates


def reference_estimate_line(e: Estimate) -> bytes:
    cov = np.asarray(e.cov, dtype=np.float64)
    assert np.all(np.isfinite(cov))
    d = {"t": e.t, "pose": [e.pose.x, e.pose.y, e.pose.theta], "cov": cov.tolist(),
         "mode": e.mode.value, "applied": list(e.applied), "rules": list(e.rules),
         **e.extra}
    return orjson.dumps(d, option=orjson.OPT_APPEND_NEWLINE | orjson.OPT_SERIALIZE_NUMPY)


def write_one(e: Estimate) -> bytes:
    out = io.BytesIO()
    with EstimatesWriter(out) as w:
        w.write(e)
    return out.getvalue()


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=9, max_size=9),
       st.floats(0, 1e6), st.booleans())
def test_estimates_are_written_as_before(c: list[float], t: float, as_list: bool) -> None:
    cov = np.array(c).reshape(3, 3)
    # The writer also takes a nested list where the type says an array (docs/api.md).
    cov_in = cast(FloatArray, cov.tolist()) if as_list else cov
    e = Estimate(t, Pose(1.0, -2.0, 0.5), cov_in,
                 Mode.PASSIVE, ("hough",), ("r1",), {"request": "look"})
    assert write_one(e) == reference_estimate_line(e)


def test_finite_cov_whose_sum_overflows_is_written() -> None:
    cov = np.full((3, 3), 1.7e308)
    e = Estimate(0.0, Pose(0.0, 0.0, 0.0), cov, Mode.HOLD)
    assert write_one(e) == reference_estimate_line(e)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_cov_is_refused_as_before(bad: float) -> None:
    cov = np.eye(3)
    cov[1, 2] = bad
    e = Estimate(2.5, Pose(0.0, 0.0, 0.0), cov, Mode.PASSIVE)
    out = io.BytesIO()
    w = EstimatesWriter(out)
    with pytest.raises(ValueError, match=r"^estimate at t=2\.5: non-finite cov cannot be "
                                         r"written$"):
        w.write(e)
    assert out.getvalue() == b""


# --------------------------------------------------------------------------- merge


def _spd(rng: np.random.Generator, k: int) -> np.ndarray:
    A = rng.normal(size=(k, k)) * rng.uniform(0.01, 1.0)
    return A @ A.T + rng.uniform(1e-4, 0.1) * np.eye(k)


def _constraint(rng: np.random.Generator, kind: int) -> Constraint:
    if kind == 0:  # a full pose
        H, ang = np.eye(3), np.array([False, False, True])
    elif kind == 1:  # a heading
        H, ang = np.array([[0.0, 0.0, 1.0]]), np.array([True])
    elif kind == 2:  # a line's normal and the heading
        a = rng.uniform(-math.pi, math.pi)
        H = np.array([[math.cos(a), math.sin(a), 0.0], [0.0, 0.0, 1.0]])
        ang = np.array([False, True])
    else:  # anything
        k = int(rng.integers(1, 4))
        H, ang = rng.normal(size=(k, 3)), rng.integers(0, 2, size=k).astype(bool)
    k = len(H)
    z = rng.normal(size=k) * rng.uniform(0.01, 5.0)
    return Constraint(H, z, _spd(rng, k), ang)


def reference_inverse(M: np.ndarray) -> np.ndarray | None:
    """fusion.merge._inverse through ``numpy.linalg.inv``, with its singularity test (the
    determinant at most ``1e-12`` times the ``k``-th power of the mean diagonal): none of
    the closed-form code (``_pad``, ``_inverse_padded``) the fast path shares with it."""
    k = len(M)
    scale = float(np.trace(M)) / k
    if not scale > 0.0:
        return None
    if not float(np.linalg.det(M)) > 1e-12 * scale**k:
        return None
    return np.asarray(np.linalg.inv(M), dtype=np.float64)


@pytest.mark.parametrize("seed", range(6))
def test_merge_fast_path_is_the_array_code(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """:func:`fusion.merge.merge`'s plain-float path against its array code (``merge``
    with the fast path patched out), every method, components and shape. The
    reference's inverse is :func:`reference_inverse` (numpy's), so that a slip in the
    closed-form inverse the fast path uses cannot hide in the reference too."""
    rng = np.random.default_rng(seed)
    comps_choices = [("x", "y", "theta"), ("theta", "x", "y"), ("x", "y"), ("theta",),
                     ("x",), ("y",), ()]
    methods = ["replace", "inverse_covariance", "blend", "ekf"]
    fast_used = 0
    for _ in range(400):
        c = _constraint(rng, int(rng.integers(0, 4)))
        pose = rng.normal(size=3) * [3.0, 2.0, 2.0]
        cov = _spd(rng, 3)
        method = methods[int(rng.integers(0, 4))]
        comps = comps_choices[int(rng.integers(0, len(comps_choices)))]
        factor = float(rng.uniform(0.0, 1.0))
        gate = None if rng.uniform() < 0.7 else float(rng.uniform(0.5, 20.0))
        if np.linalg.cond(c.H @ cov @ c.H.T) > 1e3:
            continue  # ill-conditioned: any two roundings differ by more than 1e-12
        fast = _merge_small(pose, cov, c, method, comps, factor, gate)  # type: ignore[arg-type]
        with monkeypatch.context() as patch:
            patch.setattr(fusion.merge, "_inverse", reference_inverse)
            patch.setattr(fusion.merge, "_merge_small", lambda *args: None)
            want = merge(pose, cov, c, method,  # type: ignore[arg-type]
                         components=comps, factor=factor, gate=gate)
        got = merge(pose, cov, c, method, components=comps,  # type: ignore[arg-type]
                    factor=factor, gate=gate)
        if fast is not None:
            fast_used += 1
            assert fast.applied == want.applied
        assert got.applied == want.applied
        assert got.reason == want.reason
        assert got.mahalanobis2 == pytest.approx(want.mahalanobis2, rel=1e-12, abs=1e-12)
        scale = 1.0 + float(np.max(np.abs(want.cov)))
        np.testing.assert_allclose(got.pose, want.pose, rtol=0, atol=1e-12 * (1 + 10 * scale))
        np.testing.assert_allclose(got.cov, want.cov, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(got.correction, want.correction, rtol=0,
                                   atol=1e-12 * (1 + 10 * scale))
        assert got.cov.tobytes() == got.cov.T.tobytes()  # exactly symmetric, as before
        assert got.pose.dtype == got.cov.dtype == got.correction.dtype == np.float64
        assert got.pose.shape == (3,)
        assert got.cov.shape == (3, 3)
    assert fast_used > 250  # the fast path did the work


def test_merge_leaves_odd_inputs_to_the_array_code() -> None:
    """Lists, other dtypes, a singular innovation, an out-of-range blend factor: the fast
    path declines, and the array code answers (or raises) as before."""
    c = Constraint(np.eye(3), np.array([1.0, 2.0, 0.1]), np.eye(3) * 0.01,
                   np.array([False, False, True]))
    pose, cov = np.array([1.1, 2.1, 0.2]), np.eye(3) * 0.04
    assert _merge_small(pose, cov, c, "blend", ("x", "y", "theta"), 1.5, None) is None
    with pytest.raises(ValueError, match=r"blend factor must be in \[0, 1\], got 1.5"):
        merge(pose, cov, c, "blend", factor=1.5)
    with pytest.raises(ValueError, match="unknown merge method 'nope'"):
        merge(pose, cov, c, "nope")  # type: ignore[arg-type]
    as_list = merge([1.1, 2.1, 0.2], cov, c, "replace")  # type: ignore[arg-type]
    assert as_list.pose == pytest.approx([1.0, 2.0, 0.1])
    singular = Constraint(np.eye(3), c.z, np.zeros((3, 3)), c.angular)
    zero = np.zeros((3, 3))
    assert _merge_small(pose, zero, singular, "replace", ("x", "y", "theta"), 1.0,
                        None) is None
    r = merge(pose, zero, singular, "replace")
    # pinned, not compared with the array code (merge has just run it): a singular
    # H P H^T goes to the pseudo-inverse branch, whose zero gain "applies" an unchanged
    # pose with an infinite Mahalanobis distance (behaviour from before the fast path,
    # not changed here)
    assert (r.applied, r.reason, r.pose.tolist()) == (True, "", [1.1, 2.1, 0.2])
    assert r.mahalanobis2 == math.inf
    assert r.cov.tolist() == zero.tolist()
    assert r.correction.tolist() == [0.0, 0.0, 0.0]


# --------------------------------------------------------------------------- prediction


def reference_noise(c: float, s: float, rot1: float, trans: float, rot2: float,
                    alpha: FourAlpha) -> np.ndarray:
    """localizers.motion._noise as it was: ``V M V^T`` as a matrix product."""
    var_r1 = alpha.a1 * rot1 * rot1 + alpha.a2 * trans * trans
    var_tr = alpha.a3 * trans * trans + alpha.a4 * (rot1 * rot1 + rot2 * rot2)
    var_r2 = alpha.a1 * rot2 * rot2 + alpha.a2 * trans * trans
    V = np.array([[-trans * s, c, 0.0], [trans * c, s, 0.0], [1.0, 0.0, 1.0]])
    Q = (V * np.array([var_r1, var_tr, var_r2])) @ V.T
    return np.asarray(0.5 * (Q + Q.T), dtype=np.float64)


def test_noise_terms_are_the_matrix_product() -> None:
    rng = np.random.default_rng(3)
    for _ in range(2000):
        alpha = FourAlpha(*rng.uniform(0.0, 0.05, size=4).tolist())
        rot1, trans, rot2 = rng.normal(size=3) * [1.0, 0.3, 1.0]
        h = float(rng.uniform(-4.0, 4.0))
        c, s = math.cos(h), math.sin(h)
        want = reference_noise(c, s, rot1, trans, rot2, alpha)
        got = _noise(c, s, rot1, trans, rot2, alpha)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
        assert got.tobytes() == got.T.tobytes()
    zero = _noise(1.0, 0.0, 0.0, 0.0, 0.0, FourAlpha())
    assert not np.signbit(zero).any()  # no negative zero (as the symmetrized product)


def reference_predict(ekf: PoseEKF, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The EKF prediction as matrix products: ``x (+) u`` written out in floats
    (``field`` frame, metres and radians: ``x + R(theta) [dx, dy]``, heading
    ``wrap_angle(theta + dtheta)``; not through :func:`fusion.geometry.compose`, the call
    the filter makes) and ``G P G^T + Q`` with the Jacobian ``G`` and the noise
    ``Q = V M V^T`` built as matrices (reference_noise), symmetrized."""
    x, P = ekf.mean, ekf.cov
    px, py, pt = x.tolist()
    dx, dy, dt = u.tolist()
    ct, st_ = math.cos(pt), math.sin(pt)
    mean = np.array([px + ct * dx - st_ * dy, py + st_ * dx + ct * dy, wrap_angle(pt + dt)])
    rot1, trans, rot2 = decompose(u)
    heading = float(x[2]) + rot1
    c, s = math.cos(heading), math.sin(heading)
    G = np.array([[1.0, 0.0, -trans * s], [0.0, 1.0, trans * c], [0.0, 0.0, 1.0]])
    # the noise from the rotations noise_rotations gives (half the turn each for a short
    # step)
    n1, n2 = noise_rotations(rot1, trans, rot2)
    cn, sn = math.cos(float(x[2]) + n1), math.sin(float(x[2]) + n1)
    new = G @ P @ G.T + reference_noise(cn, sn, n1, trans, n2, ekf.alpha)
    return mean, 0.5 * (new + new.T)


def test_ekf_predict_is_the_matrix_products() -> None:
    rng = np.random.default_rng(5)
    ekf = PoseEKF(FourAlpha(0.02, 0.001, 0.03, 0.0005))
    for _ in range(1000):
        ekf.reset(rng.normal(size=3) * [3.0, 2.0, 3.0], _spd(rng, 3))
        u = rng.normal(size=3) * [0.1, 0.02, 0.2]
        if rng.uniform() < 0.1:
            u = np.zeros(3)
        want_x, want_P = reference_predict(ekf, u)
        ekf.predict(u)
        assert ekf.mean.tolist() == want_x.tolist()
        tol = 1e-12 * float(np.max(np.abs(want_P)))
        np.testing.assert_allclose(ekf.cov, want_P, rtol=0, atol=tol)
        assert ekf.cov.tobytes() == ekf.cov.T.tobytes()


def test_odometry_increment_extra_cov_is_read_only() -> None:
    """A plausible increment's ``extra_cov`` (what the calibration adds; a zero shared by
    every increment when it is not estimated) cannot be changed by a caller."""
    on = OdometryConfig()
    off = on.model_copy(update={"self_calibrate": on.self_calibrate.model_copy(
        update={"enabled": False})})
    for cfg in (on, off):
        loc = OdometryLocalizer("odometry", cfg)
        for i, pose in enumerate(([0.0, 0.0, 0.0], [0.01, 0.0, 0.01], [0.02, 0.001, 0.02])):
            cyc = Cycle(0.1 * i, OdometryRecord(0.1 * i, Pose(*pose)))
            prior = Estimate(0.1 * i, Pose(0.0, 0.0, 0.0), np.eye(3), Mode.PASSIVE)
            loc.update(LocalizerInput(cyc, prior, "track", lambda _t: np.zeros(3)))
        inc = loc.increment()
        assert inc is not None
        assert not inc.jump
        assert bool(inc.extra_cov.any()) is cfg.self_calibrate.enabled
        with pytest.raises(ValueError, match="read-only"):
            inc.extra_cov[0, 0] = 1.0


# --------------------------------------------------------------------------- landmarks


def reference_compatible(observations: list[LandmarkObservation], field_map: FieldMap
                         ) -> np.ndarray:
    """localizers.landmarks.compatible written with numpy string arrays of the codes: the
    reference its loop over the pairs is checked against."""
    def codes(values: list[str | None]) -> np.ndarray:
        return np.array([v if v is not None else "" for v in values],
                        dtype=np.str_).reshape(-1)

    lms = field_map.landmarks
    m_id, m_kind = codes([lm.id for lm in lms]), codes([lm.kind for lm in lms])
    m_col, m_shape = codes([lm.color for lm in lms]), codes([lm.shape for lm in lms])
    o_id, o_kind = codes([o.id for o in observations]), codes([o.kind for o in observations])
    o_col, o_shape = codes([o.color for o in observations]), codes([o.shape for o in observations])

    def agree(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.asarray((a[:, None] == "") | (b[None, :] == "") | (a[:, None] == b[None, :]))

    by_id = np.where(o_id[:, None] != "", o_id[:, None] == m_id[None, :], True)
    kind = o_kind[:, None] == m_kind[None, :]
    return np.asarray(by_id & kind & agree(o_col, m_col) & agree(o_shape, m_shape))


def test_compatible_is_the_string_array_code() -> None:
    rng = np.random.default_rng(9)
    words = [None, "", "a", "b", "a\x00", "blue", "yellow"]
    kinds: list[LandmarkKind] = ["goal_post", "corner"]

    def pick() -> str | None:
        return words[int(rng.integers(0, len(words)))]

    for _ in range(300):
        lms = tuple(Landmark(f"L{i}" if rng.uniform() < 0.8 else (pick() or "L"),
                             kinds[int(rng.integers(0, 2))], (float(i), 0.0), pick(), pick())
                    for i in range(int(rng.integers(1, 7))))
        fm = FieldMap("t", (), lms)
        obs = [LandmarkObservation(kinds[int(rng.integers(0, 2))], 0.1, None,
                                   (lms[int(rng.integers(0, len(lms)))].id
                                    if rng.uniform() < 0.3 else pick()), pick(), pick())
               for _ in range(int(rng.integers(0, 5)))]
        got = compatible(obs, fm)
        want = reference_compatible(obs, fm)
        assert got.dtype == np.bool_
        assert got.shape == want.shape == (len(obs), len(lms))
        assert got.tolist() == want.tolist()


def reference_associate(
    observations: list[LandmarkObservation], field_map: FieldMap, prior: Estimate,
    cfg: LandmarksConfig,
) -> Association:
    """localizers.landmarks.associate as it was: on numpy arrays (numpy's warnings of
    divisions by zero and NaN silenced; the results are unchanged by that)."""
    n, nl = len(observations), len(field_map.landmarks)
    empty = np.zeros(0, dtype=np.intp)
    if n == 0 or nl == 0:
        return Association(empty, empty, n, False)
    with np.errstate(all="ignore"):
        compat = compatible(observations, field_map)
        obs = _obs_arrays(np.array([o.bearing for o in observations]),
                          np.array([o.range if o.range is not None else np.nan
                                    for o in observations]), cfg.use_ranges)
        p = prior.pose.to_array()
        P = np.asarray(prior.cov, dtype=np.float64)
        dx = field_map.lm_position[:, 0] - p[0]
        dy = field_map.lm_position[:, 1] - p[1]
        q = np.maximum(dx * dx + dy * dy, _Q_FLOOR)
        rr = np.sqrt(q)
        Jb = np.stack([dy / q, -dx / q, -np.ones(nl)], axis=-1)  # (L, 3)
        Jr = np.stack([-dx / rr, -dy / rr, np.zeros(nl)], axis=-1)
        var_b = np.einsum("li,ij,lj->l", Jb, P, Jb) + math.radians(cfg.bearing_sigma_deg) ** 2
        var_r_prior = np.einsum("li,ij,lj->l", Jr, P, Jr)
        nu_b = wrap_angle_array(obs.bearing[:, None] - (np.arctan2(dy, dx) - p[2])[None, :])
        sig_r = np.maximum(cfg.range_sigma_min_m, cfg.range_sigma_rel * obs.range)
        nu_r = obs.range[:, None] - rr[None, :]
        d2 = nu_b * nu_b / var_b[None, :] + np.where(
            obs.has_range[:, None], nu_r * nu_r / (var_r_prior[None, :] + sig_r[:, None] ** 2),
            0.0)
        dof = 1.0 + obs.has_range.astype(np.float64)
        inside = d2 <= cfg.gate_sigma ** 2 * dof[:, None]
        unique = compat.sum(axis=1) == 1
        allowed = compat & (inside | unique[:, None])
        cost = np.where(allowed, d2, np.inf)
        ambiguous = bool(np.any((compat & inside).sum(axis=1) >= 2))
        # greedy by cost: each landmark once, unique-attribute matches first
        order = np.lexsort((cost.min(axis=1), ~unique))
        taken = np.zeros(nl, dtype=bool)
        oi: list[int] = []
        li: list[int] = []
        for i in order.tolist():
            row = np.where(taken, np.inf, cost[i])
            j = int(np.argmin(row))
            if math.isfinite(float(row[j])):
                taken[j] = True
                oi.append(i)
                li.append(j)
    order_out = np.argsort(np.array(oi, dtype=np.intp), kind="stable")
    return Association(np.array(oi, dtype=np.intp)[order_out],
                       np.array(li, dtype=np.intp)[order_out], n - len(oi), ambiguous)


def _same_association(a: Association, want: Association) -> None:
    assert a.obs_index.tolist() == want.obs_index.tolist()
    assert a.lm_index.tolist() == want.lm_index.tolist()
    assert a.obs_index.dtype == a.lm_index.dtype == np.intp
    assert (a.unmatched, a.ambiguous) == (want.unmatched, want.ambiguous)


def test_associate_is_the_array_code() -> None:
    """Track-mode association in plain floats against the array code it replaced
    (:func:`reference_associate`): the same matches, counts and ambiguity."""
    rng = np.random.default_rng(21)
    kinds: list[LandmarkKind] = ["goal_post", "corner"]
    colors = [None, "blue", "yellow"]
    matched = 0
    for _ in range(400):
        nl = int(rng.integers(1, 9))
        lms = tuple(Landmark(f"L{i}", kinds[int(rng.integers(0, 2))],
                             (float(rng.uniform(-5, 5)), float(rng.uniform(-3, 3))),
                             colors[int(rng.integers(0, 3))]) for i in range(nl))
        fm = FieldMap("t", (), lms)
        pose = Pose(float(rng.uniform(-4, 4)), float(rng.uniform(-2, 2)),
                    float(rng.uniform(-4, 4)))
        prior = Estimate(0.0, pose, _spd(rng, 3) * rng.uniform(0.001, 1.0), Mode.PASSIVE)
        obs = []
        for _k in range(int(rng.integers(1, 6))):
            lm = lms[int(rng.integers(0, nl))]
            dx, dy = lm.position[0] - pose.x, lm.position[1] - pose.y
            bearing = math.atan2(dy, dx) - pose.theta + float(rng.normal(0, 0.2))
            rng_m = (math.hypot(dx, dy) * float(rng.uniform(0.8, 1.2))
                     if rng.uniform() < 0.6 else None)
            obs.append(LandmarkObservation(
                lm.kind if rng.uniform() < 0.9 else kinds[int(rng.integers(0, 2))], bearing,
                rng_m, lm.id if rng.uniform() < 0.2 else None,
                lm.color if rng.uniform() < 0.7 else colors[int(rng.integers(0, 3))]))
        cfg = LandmarksConfig(use_ranges=bool(rng.uniform() < 0.8),
                              gate_sigma=float(rng.uniform(1.0, 4.0)))
        got = associate(obs, fm, prior, cfg)
        _same_association(got, reference_associate(obs, fm, prior, cfg))
        matched += len(got.obs_index)
    assert matched > 400  # the cases match landmarks, not only leave them out


_ODD = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e200, -1e200, 1e-200)


def test_associate_on_non_finite_and_degenerate_inputs_is_the_array_code() -> None:
    """NaN and infinite priors, covariances, bearings, ranges and landmark positions,
    zero and indefinite covariances, variances that underflow to zero (tiny sigmas) or
    overflow (huge ranges): the array code's results every time, no exception."""
    rng = np.random.default_rng(5)
    kinds: list[LandmarkKind] = ["goal_post", "corner"]

    def odd(v: float, p: float) -> float:
        return float(_ODD[int(rng.integers(0, len(_ODD)))]) if rng.uniform() < p else v

    seen = {"nonfinite_input": 0, "zero_var_input": 0, "matched": 0}
    for _ in range(1500):
        nl = int(rng.integers(1, 6))
        lms = tuple(Landmark(f"L{i}", kinds[int(rng.integers(0, 2))],
                             (odd(float(rng.uniform(-5, 5)), 0.1),
                              odd(float(rng.uniform(-3, 3)), 0.1))) for i in range(nl))
        fm = FieldMap("t", (), lms)
        theta = float(rng.uniform(-4, 4)) if rng.uniform() < 0.95 else math.nan
        pose = unchecked(Pose, odd(float(rng.uniform(-4, 4)), 0.05),
                         odd(float(rng.uniform(-2, 2)), 0.05), theta)
        kind = int(rng.integers(0, 5))
        if kind == 0:
            cov = np.zeros((3, 3))
        elif kind == 1:  # indefinite: negative variances possible
            cov = rng.normal(size=(3, 3)) * rng.uniform(1e-3, 2.0)
            cov = cov + cov.T
        else:
            cov = _spd(rng, 3) * rng.uniform(0.001, 1.0)
        if rng.uniform() < 0.3:
            cov[int(rng.integers(0, 3)), int(rng.integers(0, 3))] = odd(0.0, 1.0)
        prior = Estimate(0.0, pose, cov, Mode.PASSIVE)
        obs = []
        for _k in range(int(rng.integers(1, 6))):
            lm = lms[int(rng.integers(0, nl))]
            bearing = odd(float(rng.uniform(-4, 4)), 0.15)
            rng_m = odd(float(rng.uniform(0.2, 8.0)), 0.3) if rng.uniform() < 0.6 else None
            obs.append(unchecked(LandmarkObservation,
                                 lm.kind if rng.uniform() < 0.8 else "corner", bearing, rng_m))
        tiny = rng.uniform() < 0.3
        cfg = LandmarksConfig(
            use_ranges=bool(rng.uniform() < 0.9), gate_sigma=float(rng.uniform(0.5, 4.0)),
            bearing_sigma_deg=1e-170 if tiny and rng.uniform() < 0.5 else 1.5,
            range_sigma_min_m=1e-170 if tiny and rng.uniform() < 0.5 else 0.05,
            range_sigma_rel=0.0 if tiny else 0.08)
        with np.errstate(invalid="ignore"):  # infinite bearings wrap to NaN
            got = associate(obs, fm, prior, cfg)
        want = reference_associate(obs, fm, prior, cfg)
        _same_association(got, want)
        seen["matched"] += len(got.obs_index)
        with np.errstate(all="ignore"):
            seen["nonfinite_input"] += not np.all(np.isfinite(cov)) or not all(
                math.isfinite(o.bearing) for o in obs)
            seen["zero_var_input"] += tiny and not cov.any()
    assert min(seen.values()) > 20, seen  # every kind of case occurred


def test_associate_a_nan_distance_does_not_upset_the_order() -> None:
    """An observation whose only compatible landmark is at a NaN distance (its bearing is
    NaN) takes nothing, and the two observations around it, both of one landmark, are
    still served nearest first (a NaN in the sort by cost would leave them unsorted)."""
    fm = FieldMap("t", (), (Landmark("g", "goal_post", (2.0, 0.0), "blue"),
                            Landmark("c", "corner", (0.0, 2.0))))
    prior = Estimate(0.0, Pose(0.0, 0.0, 0.0), np.eye(3) * 0.01, Mode.PASSIVE)
    obs = [LandmarkObservation("goal_post", 0.3, color="blue"),
           unchecked(LandmarkObservation, "corner", math.nan),
           LandmarkObservation("goal_post", 0.05, color="blue")]
    cfg = LandmarksConfig()
    for a in (associate(obs, fm, prior, cfg), reference_associate(obs, fm, prior, cfg)):
        assert (a.obs_index.tolist(), a.lm_index.tolist(), a.unmatched, a.ambiguous) == (
            [2], [0], 2, False)


def test_associate_non_finite_prior_and_zero_variance_pinned() -> None:
    """A NaN covariance leaves the observation unmatched (a NaN distance is never inside
    the gate); the only compatible landmark is still taken when its distance is finite;
    a zero bearing variance (sigma underflowing to 0) with a zero covariance gives an
    infinite distance away from the prediction and NaN (0/0) exactly on it."""
    fm = FieldMap("t", (), (Landmark("a", "goal_post", (1.0, 0.0)),
                            Landmark("b", "goal_post", (0.0, 1.0))))
    cfg = LandmarksConfig()
    bad = Estimate(0.0, Pose(0.0, 0.0, 0.0), np.full((3, 3), np.nan), Mode.PASSIVE)
    obs = [LandmarkObservation("goal_post", 0.0, 1.0)]
    for a in (associate(obs, fm, bad, cfg), reference_associate(obs, fm, bad, cfg)):
        assert (a.obs_index.tolist(), a.lm_index.tolist(), a.unmatched, a.ambiguous) == (
            [], [], 1, False)
    one = FieldMap("t", (), (Landmark("a", "goal_post", (1.0, 0.0)),))
    inf_x = Estimate(0.0, unchecked(Pose, math.inf, 0.0, 0.0), np.eye(3), Mode.PASSIVE)
    for a in (associate(obs, one, inf_x, cfg), reference_associate(obs, one, inf_x, cfg)):
        assert (a.lm_index.tolist(), a.unmatched) == ([], 1)  # NaN bearing variance
    zero = Estimate(0.0, Pose(0.0, 0.0, 0.0), np.zeros((3, 3)), Mode.PASSIVE)
    tiny = LandmarksConfig(bearing_sigma_deg=1e-170, use_ranges=False)
    on = [LandmarkObservation("goal_post", 0.0), LandmarkObservation("goal_post", 1.0)]
    for a in (associate(on, fm, zero, tiny), reference_associate(on, fm, zero, tiny)):
        # obs 0 sits exactly on landmark a: 0/0 = NaN there, outside the gate, and b is
        # off its bearing: an infinite distance; obs 1 is off both: infinite distances
        assert (a.obs_index.tolist(), a.lm_index.tolist(), a.unmatched, a.ambiguous) == (
            [], [], 2, False)
    with pytest.raises(ValueError, match=r"^the prior covariance must be 3x3, got shape \(3,\)$"):
        associate(obs, fm, Estimate(0.0, Pose(0.0, 0.0, 0.0), np.ones(3), Mode.PASSIVE), cfg)
    flat = Estimate(0.0, Pose(0.0, 0.0, 0.0), np.full((1, 1), 0.01), Mode.PASSIVE)
    _same_association(associate(obs, fm, flat, cfg), reference_associate(obs, fm, flat, cfg))


# --------------------------------------------------------------------------- robot files


def reference_validate_at(doc: Any, path: tuple[str, ...], data: Any, model: Any) -> Any:
    """fusion.robot._validate_at as it was: always through the wrapping models."""
    from pydantic import ConfigDict, Field, create_model

    from fusion.yamlio import Located, validate

    wrapped_data: Any = data
    wrapped_model: Any = model
    for depth, key in enumerate(reversed(path)):
        wrapped_data = {key: wrapped_data}
        wrapped_model = create_model(f"_At{depth}", __config__=ConfigDict(extra="forbid"),
                                     value=(wrapped_model, Field(alias=key)))
    result: Any = validate(Located(doc.file, wrapped_data, doc.marks), wrapped_model)
    for _ in path:
        result = result.value
    return result


def _robot_doc_and_model(kind: str) -> tuple[Any, Any]:
    from fusion.yamlio import load_yaml_text
    from localizers.registry import get_backend

    doc = load_yaml_text(f"localizers:\n  loc:\n    kind: {kind}\n", "robot.yaml")
    return doc, get_backend(kind).Config


def _every_field(kind: str) -> dict[str, Any]:
    """Every field of ``kind``'s configuration set, each to its default as a YAML file
    writes it: lists for tuples, whole floats as ints (pydantic makes them floats)."""
    out: dict[str, Any] = {}
    for name, field in _robot_doc_and_model(kind)[1].model_fields.items():
        v = field.default
        if isinstance(v, tuple):
            v = list(v)
        elif isinstance(v, float) and v.is_integer():
            v = int(v)
        out[name] = v
    return out


_LOC_PATH = ("localizers", "loc")


@pytest.mark.parametrize(("kind", "body", "expect"), [
    ("odometry", {}, {"a1": 0.01, "max_linear_speed_mps": 2.0}),
    ("odometry", {"a1": 0.02, "max_linear_speed_mps": 2}, {"a1": 0.02,
                                                           "max_linear_speed_mps": 2.0}),
    ("odometry", {"a1": 0, "a2": 1, "jump_margin_deg": 7}, {"a1": 0.0, "a2": 1.0,
                                                            "jump_margin_deg": 7.0}),
    ("odometry", "every", {"a3": 0.01, "max_angular_speed_dps": 360.0}),
    ("hough", {}, {"min_votes": 10, "range_noise": "learned"}),
    ("hough", {"range_sigma_rel": 0.05}, {"range_sigma_rel": 0.05}),
    ("hough", {"min_votes": 12, "d_rho_m": 1, "refine": True, "range_noise": "fixed",
               "refine_schedule_m": [0.2, 1]},
     {"min_votes": 12, "d_rho_m": 1.0, "refine": True, "range_noise": "fixed",
      "refine_schedule_m": (0.2, 1.0)}),
    ("hough", "every", {"gate_sigmas": 3.0, "refine_schedule_m": (0.3, 0.2, 0.1, 0.1, 0.05,
                                                                  0.05)}),
    ("landmarks", {}, {"bearing_sigma_deg": 1.5, "use_ranges": True}),
    ("landmarks", {"bearing_sigma_deg": 2, "range_sigma_min_m": 0.1},
     {"bearing_sigma_deg": 2.0, "range_sigma_min_m": 0.1}),
    ("landmarks", {"use_ranges": False, "max_hypotheses": 100, "gate_sigma": 4},
     {"use_ranges": False, "max_hypotheses": 100, "gate_sigma": 4.0}),
    ("landmarks", "every", {"gate_sigma": 3.0, "max_iterations": 10}),
    ("compass", {}, {"sigma_deg": 3.0, "field_strength_range": None}),
    ("compass", {"sigma_deg": 3.0, "gate_sigma": 2}, {"sigma_deg": 3.0, "gate_sigma": 2.0}),
    ("compass", {"field_strength_range": [20, 60.5], "offset_deg": -3},
     {"field_strength_range": (20.0, 60.5), "offset_deg": -3.0}),
    ("compass", "every", {"turn_window_s": 5.0, "field_strength_range": None}),
])
def test_robot_localizer_valid_bodies_are_validated_by_the_model_alone(
        kind: str, body: dict[str, Any] | str, expect: dict[str, Any],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Valid bodies (defaults, every field set, ints for floats): the configuration the
    wrapping models give, built without them (``create_model`` may not be called)."""
    import fusion.robot

    data = _every_field(kind) if body == "every" else body
    doc, model = _robot_doc_and_model(kind)
    want = reference_validate_at(doc, _LOC_PATH, data, model)

    def no_wrapping(*_a: object, **_k: object) -> None:
        raise AssertionError("valid data went through the wrapping models")

    monkeypatch.setattr(fusion.robot, "create_model", no_wrapping)
    got = fusion.robot._validate_at(doc, _LOC_PATH, data, model)
    assert type(got) is model
    assert got == want
    if body in ({}, "every"):
        assert got == model()
    for name, value in expect.items():
        assert getattr(got, name) == value, name
        assert type(getattr(got, name)) is type(value), name


@pytest.mark.parametrize(("kind", "body", "messages"), [
    ("odometry", {"bogus": 1}, ["localizers.loc.bogus: unknown key"]),
    ("odometry", {"a1": "x"}, ["localizers.loc.a1: Input should be a valid number, unable "
                               "to parse string as a number"]),
    ("odometry", {"range_sigma_rel": 0.05}, ["localizers.loc.range_sigma_rel: unknown key"]),
    ("hough", {"range_sigma_rel": math.nan},
     ["localizers.loc.range_sigma_rel: Input should be a finite number"]),
    ("hough", {"a1": 0.02, "max_linear_speed_mps": 2},
     ["localizers.loc.a1: unknown key", "localizers.loc.max_linear_speed_mps: unknown key"]),
    ("landmarks", {"range_sigma_rel": [1]},
     ["localizers.loc.range_sigma_rel: Input should be a valid number"]),
    ("landmarks", {"sigma_deg": 3.0, "gate_sigma": 2}, ["localizers.loc.sigma_deg: unknown key"]),
    ("compass", {"turn_window_s": "long", "offset_deg": None},
     ["localizers.loc.offset_deg: Input should be a valid number",
      "localizers.loc.turn_window_s: Input should be a valid number, unable to parse string "
      "as a number"]),
    ("compass", {"bearing_sigma_deg": 2}, ["localizers.loc.bearing_sigma_deg: unknown key"]),
])
def test_robot_localizer_invalid_bodies_report_the_wrapped_messages(
        kind: str, body: dict[str, Any], messages: list[str]) -> None:
    """Invalid bodies: both raise, with the same problems, at the localizer's full key
    path (the position is the localizer's: the body's own keys carry none here)."""
    from fusion.errors import InputError
    from fusion.robot import _validate_at

    doc, model = _robot_doc_and_model(kind)
    with pytest.raises(InputError) as want:
        reference_validate_at(doc, _LOC_PATH, body, model)
    with pytest.raises(InputError) as got:
        _validate_at(doc, _LOC_PATH, body, model)
    assert got.value.problems == want.value.problems
    assert [str(p) for p in got.value.problems] == [f"robot.yaml:2:3: {m}" for m in messages]


# --------------------------------------------------------------------------- checked values


def test_range_points_of_a_dict_are_checked() -> None:
    """A dict built in Python may hold NaN: the cycle builder and the parser refuse it as
    the constructor does."""
    for bad in (math.nan, math.inf):
        builder = CycleBuilder()
        with pytest.raises(ValueError, match=r"RangePointsRecord\.points: not finite"):
            builder.push({"t": 0.5, "type": "range_points", "points": [[bad, 1.0]]})
        with pytest.raises(ValueError, match=r"RangePointsRecord\.points: not finite"):
            parse_record({"t": 0.5, "type": "range_points", "points": [[1.0, bad]]})
    rec = parse_record({"t": 0.5, "type": "range_points", "points": [[2.0, 1.0]]})
    assert isinstance(rec, RangePointsRecord)
    assert (rec.t, rec.points.tolist(), rec.line, rec.type) == (0.5, [[2.0, 1.0]], 0,
                                                                 "range_points")


def test_cycles_of_a_log_are_the_checked_ones() -> None:
    """The builder's cycles from a log's lines: their times and indices, and the records
    in their places (on time or late)."""
    lines = [
        {"t": 0.1, "type": "odometry", "pose": [0.0, 0.0, 0.0]},
        {"t": 0.12, "type": "range_points", "points": [[1.0, 2.0], [3, 4]]},
        {"t": 0.13, "type": "compass", "heading": 0.5},
        {"t": 0.13, "type": "odometry", "pose": [0.1, 0.0, 0.0]},
        {"t": 0.05, "type": "context", "values": {"task": "play"}},  # before 0.1: late
        {"t": 0.16, "type": "odometry", "pose": [0.2, 0.0, 0.0]},
    ]
    text = b"".join(orjson.dumps(d) + b"\n" for d in lines)
    cycles = list(read_cycles(io.BytesIO(text)))
    assert [(c.t, c.index) for c in cycles] == [(0.1, 0), (0.13, 1), (0.16, 2)]
    for c in cycles:
        assert type(c.records) is tuple
        assert type(c.late) is tuple
    assert [r.type for r in cycles[1].records] == ["range_points", "compass"]
    assert [r.type for r in cycles[1].late] == ["context"]
    points = cycles[1].records[0]
    assert isinstance(points, RangePointsRecord)
    assert points.points.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert points.line == 2


def test_namespace_names_of_many_sources_stay_right() -> None:
    """Many sources, each with its own figures, twice over: the reference namespace every
    time (a source's names never leak into another's)."""
    for _ in range(2):
        reports = [Report(f"src{i}", 0.0, ReportStatus.NONE, quality={f"q{i % 3}": i},
                          explained=0.5 if i % 2 else None)
                   for i in range(1500)]
        got = namespace_from_reports(iter(reports), {"t": 1.0}, {})
        want = reference_namespace(reports, {"t": 1.0}, {})
        for rep in reports:
            if rep.explained is not None:
                want[f"{rep.source}.explained"] = rep.explained
        assert got == want
        assert got["src1499.q2"] == 1499
        assert got["src1499.explained"] == 0.5


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 0.05), st.floats(-5, 5), st.floats(-5, 5),
                          st.floats(-10, 10)), min_size=1, max_size=6))
def test_track_increment_is_the_relative_motion(
        steps: list[tuple[float, float, float, float]]) -> None:
    """The engine takes each odometry record and asks for the increment only when its
    odometry localizer gives none: ``base(prev)_T_base(now)`` of the last two records,
    zero after the first, as :meth:`OdometryTrack.advance` returns it."""
    track, advanced = OdometryTrack(), OdometryTrack()
    assert track.increment().tolist() == [0.0, 0.0, 0.0]
    t, prev = 0.0, None
    for dt, x, y, th in steps:
        t += dt
        rec = OdometryRecord(t, Pose(x, y, th))
        track.take(rec)
        got = track.increment()
        now = rec.pose.to_array()
        want = np.zeros(3) if prev is None else compose(inverse(prev), now)
        assert got.tolist() == pytest.approx(want.tolist(), abs=1e-9)
        assert got.tobytes() == advanced.advance(rec).tobytes()
        assert track.t == t
        prev = now
