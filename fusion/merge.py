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
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import wrap_angle
from fusion.types import Constraint, FloatArray, Report, ReportStatus

__all__ = [
    "COMPONENTS",
    "MergeMethod",
    "MergeResult",
    "constraint_of",
    "merge",
]

MergeMethod = Literal["replace", "inverse_covariance", "blend", "ekf"]
COMPONENTS: tuple[str, str, str] = ("x", "y", "theta")
_CHI2_99 = {1: 6.635, 2: 9.210, 3: 11.345}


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
    HPHt = H @ PHt
    S = HPHt + R
    S_inv = _inverse(S)
    d2 = math.inf if S_inv is None else float(y @ S_inv @ y)
    comps = frozenset(components)
    masked = _MASKS.get(comps)
    if masked is None:
        mask = np.array([name in comps for name in COMPONENTS])
        masked = (mask, bool(mask.any()), bool(mask.all()))
    mask, some, every = masked
    if not some:
        return _unchanged(x, P, d2, "no component may change")
    if method == "ekf":
        limit = gate if gate is not None else _CHI2_99.get(k, _CHI2_99[3])
        if not math.isfinite(d2) or d2 > limit:
            return _unchanged(x, P, d2, f"gated: Mahalanobis^2 {d2:.1f} > {limit:.1f}")
    if method in ("inverse_covariance", "ekf"):
        inner, inner_inv = S, S_inv
    elif method in ("replace", "blend"):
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
        K[~mask, :] = 0.0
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


def _unchanged(x: FloatArray, P: FloatArray, d2: float, reason: str) -> MergeResult:
    """The estimate as it was: a refused merge."""
    return MergeResult(x.copy(), P.copy(), False, np.zeros(3), d2, reason)


_EYE3 = np.eye(3)
_MASKS: dict[frozenset[str], tuple[NDArray[np.bool_], bool, bool]] = {
    frozenset(names): (np.array([n in names for n in COMPONENTS]), bool(names),
                       len(names) == 3)
    for names in (COMPONENTS, ("x", "y"), ("theta",), ("x",), ("y",), ())
}
"""Component masks of the usual ``components``, with whether any and all are set (built
once: merges run every cycle)."""


def _inverse(M: FloatArray) -> FloatArray | None:
    """Inverse of a symmetric (k, k) matrix, or None when it is (numerically) singular:
    its determinant at most ``1e-12`` times the ``k``-th power of its mean diagonal.

    Up to 3 x 3 (every merge of a pose, a line or a heading) in closed form, the
    adjugate over the determinant: ``numpy.linalg.inv``'s checks cost more than the
    arithmetic at this size. The two agree to rounding (tests/test_merge.py)."""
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
    m = M.tolist()
    if k == 1:
        v = m[0][0]
        return np.array([[1.0 / v]]) if v > 0.0 else None
    if k == 2:
        (a, b), (c, d) = m
        scale = 0.5 * (a + d)
        det = a * d - b * c
        if not (scale > 0.0 and det > 1e-12 * scale**2):
            return None
        return np.array([[d / det, -b / det], [-c / det, a / det]])
    (a, b, c), (d, e, f), (g, h, i) = m
    scale = (a + e + i) / 3.0
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if not (scale > 0.0 and det > 1e-12 * scale**3):
        return None
    return np.array([
        [A / det, (c * h - b * i) / det, (b * f - c * e) / det],
        [B / det, (a * i - c * g) / det, (c * d - a * f) / det],
        [C / det, (b * g - a * h) / det, (a * e - b * d) / det],
    ])
