"""Merging a localizer's result into the estimate: replace, inverse-covariance, blend, EKF.

Every merge is one linear update of the estimate ``(x, P)`` (the robot's pose
``field_T_base`` and its covariance) with a measurement ``z = H x + v, v ~ N(0, R)``
(a :class:`~fusion.types.Constraint`), written in Joseph form so that any gain keeps the
covariance consistent::

    x' = x + K (z - H x)            (angular rows of the residual wrapped)
    P' = (I - K H) P (I - K H)^T + K R K^T

The methods differ only in the gain ``K``:

========================  ===========================================================
``replace``               ``K = P H^T (H P H^T)^-1``: the estimate takes the measured
                          value along the observed directions, and the measurement's
                          variance there.
``blend`` (factor f)      ``f`` times the ``replace`` gain: move a fraction ``f`` of the
                          way (``f = 1`` is ``replace``, ``f = 0`` changes nothing).
``inverse_covariance``    ``K = P H^T (H P H^T + R)^-1``: the optimal (Kalman) gain,
                          i.e. information-weighted averaging.
``ekf``                   the optimal gain with a Mahalanobis gate (the update is
                          refused when the innovation is improbable).
========================  ===========================================================

``components`` limits which of ``x``, ``y``, ``theta`` an update may change: the rows of
``K`` for the others are zeroed (still a valid covariance thanks to the Joseph form). A
partial measurement (a heading, the normal of a line) only ever changes what it observes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from fusion.geometry import wrap_angle
from fusion.mat3 import EYE, ZERO_ROW, Mat, inverse, mul, pad, plus, quad, scale, transposed
from fusion.types import Constraint, FloatArray, Report, ReportStatus

__all__ = [
    "COMPONENTS",
    "MAX_SIGMAS",
    "Innovation",
    "MergeMethod",
    "MergeResult",
    "chi2_as_improbable",
    "constraint_of",
    "innovation",
    "merge",
]

MergeMethod = Literal["replace", "inverse_covariance", "blend", "ekf"]
COMPONENTS: tuple[str, str, str] = ("x", "y", "theta")
_CHI2_99 = {1: 6.635, 2: 9.210, 3: 11.345}

MAX_SIGMAS = 30.0
"""The most standard deviations :func:`chi2_as_improbable` takes: the Gaussian tail beyond
38 underflows double precision."""


@lru_cache(maxsize=16)
def chi2_as_improbable(sigmas: float, dof: int) -> float:
    """The squared Mahalanobis distance in ``dof`` dimensions (1 to 3) that is as improbable
    as ``sigmas`` standard deviations of one Gaussian variable (both tails): the quantile
    of the chi-square distribution with ``dof`` degrees of freedom at the tail
    probability ``p = erfc(sigmas / sqrt(2))``. One dimension gives ``sigmas^2``; two
    ``-2 ln p``; three solve ``erfc(sqrt(d / 2)) + sqrt(2 d / pi) exp(-d / 2) = p``
    (the closed-form survival function) by bisection. ``scipy.special.chdtri(dof, p)``
    gives the same (tests/engine/test_merge.py checks it), but importing scipy.special
    costs 0.4 s on a run path that imports no scipy otherwise."""
    if dof not in (1, 2, 3):
        raise ValueError(f"dof must be 1, 2 or 3, got {dof}")
    if not (math.isfinite(sigmas) and 0.0 < sigmas <= MAX_SIGMAS):
        raise ValueError(f"sigmas must be in (0, {MAX_SIGMAS:g}], got {sigmas!r}")
    if dof == 1:
        return sigmas * sigmas
    p = math.erfc(sigmas / math.sqrt(2.0))
    if dof == 2:
        return -2.0 * math.log(p)

    def tail3(d: float) -> float:
        return math.erfc(math.sqrt(d / 2.0)) + math.sqrt(2.0 * d / math.pi) * math.exp(-d / 2.0)

    lo, hi = sigmas * sigmas, sigmas * sigmas + 20.0
    for _ in range(80):  # the tail falls monotonically: bisection to double precision
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if tail3(mid) > p else (lo, mid)
    return 0.5 * (lo + hi)


@dataclass(frozen=True, slots=True)
class MergeResult:
    """The estimate after a merge.

    Attributes
    ----------
    pose : ndarray, shape (3,)
        ``field_T_base`` after the update, metres and radians.
    cov : ndarray, shape (3, 3)
        Its covariance.
    applied : bool
        False when nothing changed (the gate refused it, or no component was allowed).
    correction : ndarray, shape (3,)
        ``pose - prior`` (heading difference wrapped).
    mahalanobis2 : float
        Squared Mahalanobis distance of the innovation under ``H P H^T + R``.
    reason : str
        Why it was not applied; empty otherwise.
    """

    pose: FloatArray
    cov: FloatArray
    applied: bool
    correction: FloatArray
    mahalanobis2: float
    reason: str = ""


@dataclass(frozen=True, slots=True)
class Innovation:
    """A constraint ``c`` against a pose estimate ``(x, P)`` (:func:`innovation`).

    Attributes
    ----------
    H : ndarray, shape (k, 3)
        The constraint's measurement matrix.
    y : ndarray, shape (k,)
        ``z - H x``, its angle rows wrapped to ``(-pi, pi]``.
    PHt : ndarray, shape (3, k)
        ``P H^T``.
    S : ndarray, shape (k, k)
        ``H P H^T + R``.
    S_inv : ndarray, shape (k, k), or None
        Its inverse; None when ``S`` is singular.
    mahalanobis2 : float
        ``y^T S^-1 y`` (infinite when ``S`` is singular).
    """

    H: FloatArray
    y: FloatArray
    PHt: FloatArray
    S: FloatArray
    S_inv: FloatArray | None
    mahalanobis2: float


def innovation(pose: FloatArray, cov: FloatArray, c: Constraint) -> Innovation:
    """The innovation of the constraint ``c`` against ``pose`` (3,) with covariance ``cov``
    (3, 3): what the merge gates and updates with, and what the engine learns the
    odometry's noise from."""
    x = np.asarray(pose, dtype=np.float64)
    P = np.asarray(cov, dtype=np.float64)
    H = np.asarray(c.H, dtype=np.float64).reshape(-1, 3)
    k = len(H)
    R = np.asarray(c.R, dtype=np.float64).reshape(k, k)
    y = np.asarray(c.z, dtype=np.float64) - H @ x
    for i, is_angle in enumerate(np.asarray(c.angular, dtype=bool).tolist()):
        if is_angle:
            y[i] = wrap_angle(float(y[i]))
    PHt = P @ H.T
    S = H @ PHt + R
    S_inv = _inverse(S)
    d2 = math.inf if S_inv is None else float(y @ S_inv @ y)
    return Innovation(H, y, PHt, S, S_inv, d2)


def constraint_of(report: Report) -> Constraint | None:
    """The report as a measurement: its own constraint, or its full pose with ``H = I``."""
    if report.constraint is not None:
        return report.constraint
    if report.status is ReportStatus.POSE and report.pose is not None and report.cov is not None:
        return Constraint(
            H=np.eye(3),
            z=report.pose.to_array(),
            R=np.asarray(report.cov, dtype=np.float64),
            angular=np.array([False, False, True]),
        )
    return None


def merge(
    pose: FloatArray,
    cov: FloatArray,
    c: Constraint,
    method: MergeMethod,
    *,
    components: Iterable[str] = COMPONENTS,
    factor: float = 1.0,
    gate: float | None = None,
) -> MergeResult:
    """Merge the measurement ``c`` into the estimate ``(pose, cov)``.

    Parameters
    ----------
    pose : ndarray, shape (3,)
        Prior ``field_T_base``, metres and radians.
    cov : ndarray, shape (3, 3)
        Prior covariance.
    c : Constraint
        The measurement, ``field`` frame.
    method : {"replace", "inverse_covariance", "blend", "ekf"}
        How to merge (see the module docstring).
    components : iterable of {"x", "y", "theta"}
        The components the update may change.
    factor : float
        The blend factor in [0, 1] (``blend`` only).
    gate : float, optional
        Squared Mahalanobis distance above which ``ekf`` refuses the update; default the
        99 % chi-square quantile of the measurement's dimension.

    Returns
    -------
    MergeResult
    """
    fast = _merge_small(pose, cov, c, method, components, factor, gate)
    if fast is not None:
        return fast
    # on numpy arrays: any input _merge_small leaves to the general code
    x = np.asarray(pose, dtype=np.float64)
    P = np.asarray(cov, dtype=np.float64)
    inn = innovation(x, P, c)
    H, y, PHt, S, S_inv, d2 = inn.H, inn.y, inn.PHt, inn.S, inn.S_inv, inn.mahalanobis2
    k = len(H)
    R = np.asarray(c.R, dtype=np.float64).reshape(k, k)
    comps = frozenset(components)
    known = _MASKS.get(comps)
    if known is not None:
        flags, some, every = known
    else:
        flags = (COMPONENTS[0] in comps, COMPONENTS[1] in comps, COMPONENTS[2] in comps)
        some, every = any(flags), all(flags)
    if not some:
        return _unchanged(x, P, d2, "no component may change")
    if method == "ekf":
        limit = gate if gate is not None else _CHI2_99.get(k, _CHI2_99[3])
        if not math.isfinite(d2) or d2 > limit:
            return _unchanged(x, P, d2, f"gated: Mahalanobis^2 {d2:.1f} > {limit:.1f}")
    if method in ("inverse_covariance", "ekf"):
        inner, inner_inv = S, S_inv
    elif method in ("replace", "blend"):
        HPHt = H @ PHt
        inner, inner_inv = HPHt, _inverse(HPHt)
    else:
        raise ValueError(f"unknown merge method {method!r}")
    try:
        if inner_inv is not None:
            K = PHt @ inner_inv  # P H^T inner^-1
        else:  # a direction the estimate is certain of: the pseudo-inverse leaves it alone
            K = PHt @ np.linalg.pinv(inner, rcond=1e-12, hermitian=True)
    except np.linalg.LinAlgError:
        return _unchanged(x, P, d2, "singular innovation covariance")
    if method == "blend":
        if not 0.0 <= factor <= 1.0:
            raise ValueError(f"blend factor must be in [0, 1], got {factor}")
        K = factor * K
    if not every:
        K[~np.array(flags), :] = 0.0  # the numpy mask only when a component is held
    new = x + K @ y
    new[2] = wrap_angle(float(new[2]))
    IKH = _EYE3 - K @ H
    new_cov = IKH @ P @ IKH.T + K @ R @ K.T
    new_cov = 0.5 * (new_cov + new_cov.T)
    if not math.isfinite(float(new.sum()) + float(new_cov.sum())):
        return _unchanged(x, P, d2, "non-finite result")
    corr = new - x
    corr[2] = wrap_angle(float(corr[2]))
    return MergeResult(new, new_cov, True, corr, d2)


_METHODS = frozenset(("replace", "inverse_covariance", "blend", "ekf"))
_FLOAT = np.dtype(np.float64)


def _merge_small(
    pose: FloatArray,
    cov: FloatArray,
    c: Constraint,
    method: MergeMethod,
    components: Iterable[str],
    factor: float,
    gate: float | None,
) -> MergeResult | None:
    """:func:`merge` in plain Python floats, for float64 arrays of the usual shapes
    (``pose`` (3,), ``cov`` (3, 3), ``c.H`` (k, 3) with ``k <= 3``): the formulas of
    :func:`merge`'s array code in the same order, on 3 x 3 tuples (:func:`fusion.mat3.mul` and its
    siblings; the (k, 3) and (k, k) matrices padded with zeros, which add nothing to a
    sum), without some thirty numpy calls of ~1 us each. numpy's BLAS may round the last
    bit differently: tests/test_speed_paths.py checks they agree to 1e-12. None for
    anything else (other shapes or dtypes, an unknown method, a blend factor out of
    range, a singular matrix, a non-finite or enormous result): :func:`merge`'s array code
    then decides."""
    if method not in _METHODS or (method == "blend" and not 0.0 <= factor <= 1.0):
        return None
    Hc, zc, Rc, ang = c.H, c.z, c.R, c.angular
    nd = np.ndarray
    if not (type(Hc) is nd and type(zc) is nd and type(Rc) is nd and type(ang) is nd
            and type(pose) is nd and type(cov) is nd):
        return None
    k = len(zc)
    f8 = _FLOAT
    if not (1 <= k <= 3 and Hc.shape == (k, 3) and Rc.shape == (k, k) and zc.shape == (k,)
            and ang.shape == (k,) and pose.shape == (3,) and cov.shape == (3, 3)
            and Hc.dtype == f8 and zc.dtype == f8 and Rc.dtype == f8 and pose.dtype == f8
            and cov.dtype == f8):
        return None
    rows = _MASKS.get(frozenset(components))
    if rows is None:
        return None
    mask, some, every = rows
    x, P, h = pose.tolist(), cov.tolist(), Hc.tolist()
    x0, x1, x2 = x
    y = [zi - (a * x0 + b * x1 + c2 * x2) for zi, (a, b, c2) in zip(zc.tolist(), h, strict=True)]
    for i, is_angle in enumerate(ang.tolist()):
        if is_angle:
            y[i] = wrap_angle(y[i])
    y3 = (*y, *_ZEROS[k])
    R = pad(Rc.tolist())
    identity = h == _IDENTITY
    if identity:  # H = I: P H^T = H P H^T = P (to a zero's sign)
        H = EYE
        PHt = HPHt = P
    else:
        H = pad(h)
        PHt = mul(P, transposed(H))
        HPHt = mul(H, PHt)
    S_inv = inverse(plus(HPHt, 1.0, R), k)
    if S_inv is None:
        return None
    d2 = quad(y3, S_inv)
    if not math.isfinite(d2):
        return None
    if not some:
        return _unchanged(pose, cov, d2, "no component may change")
    if method == "ekf":
        limit = gate if gate is not None else _CHI2_99.get(k, _CHI2_99[3])
        if d2 > limit:
            return _unchanged(pose, cov, d2, f"gated: Mahalanobis^2 {d2:.1f} > {limit:.1f}")
    # the optimal gain on S; replace and blend on H P H^T alone
    inner_inv = S_inv if method in ("inverse_covariance", "ekf") else inverse(HPHt, k)
    if inner_inv is None:
        return None
    K = mul(PHt, inner_inv)  # P H^T inner^-1
    if method == "blend":
        K = scale(factor, K)
    if not every:
        K = (K[0] if mask[0] else ZERO_ROW, K[1] if mask[1] else ZERO_ROW,
             K[2] if mask[2] else ZERO_ROW)
    (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = K
    v0, v1, v2 = y3
    n0 = x0 + (k00 * v0 + k01 * v1 + k02 * v2)  # x + K y
    n1 = x1 + (k10 * v0 + k11 * v1 + k12 * v2)
    n2 = wrap_angle(x2 + (k20 * v0 + k21 * v1 + k22 * v2))
    new_cov = _joseph(plus(EYE, -1.0, K if identity else mul(K, H)), P, K, R)
    c00, c01, c02, c11, c12, c22 = new_cov
    size = abs(n0) + abs(n1) + abs(n2) + sum(map(abs, (c00, c01, c02, c01, c11, c12, c02, c12,
                                                       c22)))
    if not size < 1e300:
        return None  # non-finite, or a sum that might overflow: the array code decides
    return MergeResult(np.array((n0, n1, n2)),
                       np.array(((c00, c01, c02), (c01, c11, c12), (c02, c12, c22))), True,
                       np.array((n0 - x0, n1 - x1, wrap_angle(n2 - x2))), d2)


_IDENTITY = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
_ZEROS: dict[int, tuple[float, ...]] = {1: (0.0, 0.0), 2: (0.0,), 3: ()}
"""Zeros that pad a length-k vector to 3."""


def _joseph(IKH: Mat, P: Mat, K: Mat, R: Mat) -> tuple[float, ...]:
    """``0.5 (C + C^T)`` with ``C = (IKH P) IKH^T + (K R) K^T`` (the Joseph form), as its
    six distinct entries ``(C00, C01, C02, C11, C12, C22)``: the symmetric part of
    :func:`fusion.mat3.plus` of :func:`~fusion.mat3.mul` by a
    :func:`~fusion.mat3.transposed` of :func:`~fusion.mat3.mul`, the same float
    operations in the same order, in one call instead of seven."""
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = IKH
    (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = P
    (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = K
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    # A = IKH P
    a00 = i00 * p00 + i01 * p10 + i02 * p20
    a01 = i00 * p01 + i01 * p11 + i02 * p21
    a02 = i00 * p02 + i01 * p12 + i02 * p22
    a10 = i10 * p00 + i11 * p10 + i12 * p20
    a11 = i10 * p01 + i11 * p11 + i12 * p21
    a12 = i10 * p02 + i11 * p12 + i12 * p22
    a20 = i20 * p00 + i21 * p10 + i22 * p20
    a21 = i20 * p01 + i21 * p11 + i22 * p21
    a22 = i20 * p02 + i21 * p12 + i22 * p22
    # B = K R
    b00 = k00 * r00 + k01 * r10 + k02 * r20
    b01 = k00 * r01 + k01 * r11 + k02 * r21
    b02 = k00 * r02 + k01 * r12 + k02 * r22
    b10 = k10 * r00 + k11 * r10 + k12 * r20
    b11 = k10 * r01 + k11 * r11 + k12 * r21
    b12 = k10 * r02 + k11 * r12 + k12 * r22
    b20 = k20 * r00 + k21 * r10 + k22 * r20
    b21 = k20 * r01 + k21 * r11 + k22 * r21
    b22 = k20 * r02 + k21 * r12 + k22 * r22
    # C = A IKH^T + B K^T
    c00 = (a00 * i00 + a01 * i01 + a02 * i02) + (b00 * k00 + b01 * k01 + b02 * k02)
    c01 = (a00 * i10 + a01 * i11 + a02 * i12) + (b00 * k10 + b01 * k11 + b02 * k12)
    c02 = (a00 * i20 + a01 * i21 + a02 * i22) + (b00 * k20 + b01 * k21 + b02 * k22)
    c10 = (a10 * i00 + a11 * i01 + a12 * i02) + (b10 * k00 + b11 * k01 + b12 * k02)
    c11 = (a10 * i10 + a11 * i11 + a12 * i12) + (b10 * k10 + b11 * k11 + b12 * k12)
    c12 = (a10 * i20 + a11 * i21 + a12 * i22) + (b10 * k20 + b11 * k21 + b12 * k22)
    c20 = (a20 * i00 + a21 * i01 + a22 * i02) + (b20 * k00 + b21 * k01 + b22 * k02)
    c21 = (a20 * i10 + a21 * i11 + a22 * i12) + (b20 * k10 + b21 * k11 + b22 * k12)
    c22 = (a20 * i20 + a21 * i21 + a22 * i22) + (b20 * k20 + b21 * k21 + b22 * k22)
    return (0.5 * (c00 + c00), 0.5 * (c01 + c10), 0.5 * (c02 + c20), 0.5 * (c11 + c11),
            0.5 * (c12 + c21), 0.5 * (c22 + c22))


def _unchanged(x: FloatArray, P: FloatArray, d2: float, reason: str) -> MergeResult:
    """The estimate as it was: a refused merge."""
    return MergeResult(x.copy(), P.copy(), False, np.zeros(3), d2, reason)


_EYE3 = np.eye(3)
_MASKS: dict[frozenset[str], tuple[tuple[bool, bool, bool], bool, bool]] = {
    frozenset(names): (("x" in names, "y" in names, "theta" in names), bool(names),
                       len(names) == 3)
    for names in (COMPONENTS, ("x", "y"), ("theta",), ("x",), ("y",), ())
}
"""Component masks of the usual ``components`` (``(x, y, theta)`` flags), with whether
any and all are set (built once: merges run every cycle)."""


def _inverse(M: FloatArray) -> FloatArray | None:
    """Inverse of a symmetric (k, k) matrix, or None when it is (numerically) singular:
    its determinant at most ``1e-12`` times the ``k``-th power of its mean diagonal.

    Up to 3 x 3 (every merge of a pose, a line or a heading) in closed form, the
    adjugate over the determinant: ``numpy.linalg.inv``'s checks cost more than the
    arithmetic at this size. The two agree to rounding (tests/engine/test_merge.py)."""
    k = len(M)
    if k > 3:
        scale = float(np.trace(M)) / k
        if not scale > 0.0:
            return None
        try:
            inv = np.linalg.inv(M)
        except np.linalg.LinAlgError:
            return None
        if not float(np.linalg.det(M)) > 1e-12 * scale**k:
            return None
        return np.asarray(inv, dtype=np.float64)
    rows = inverse(pad(M.tolist()), k)
    if rows is None:
        return None
    return np.array([row[:k] for row in rows[:k]])
