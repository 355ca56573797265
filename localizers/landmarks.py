"""Landmark triangulation on goal posts and field corners.

Each observation (``base`` frame: a bearing, maybe a range, maybe an ``id``, a colour or a
corner shape) is associated with a map landmark (``field`` frame):

1. by ``id`` when the observation has one (its kind must agree);
2. else by kind, colour and corner shape: an observation compatible with exactly one map
   landmark takes it;
3. else, in ``track`` mode, by the nearest prediction under the prior (Mahalanobis
   distance of the bearing, and range, innovation with the prior's covariance),
   gated at ``gate_sigma``; two landmarks inside the gate make the cycle ``ambiguous``;
4. in ``global`` mode, every consistent assignment (no landmark used twice) is tried, at
   most ``max_hypotheses`` of them, solved together in one vectorized Gauss-Newton, and
   ranked by their residual; the report lists the distinct candidates.

The pose comes from >= 2 range-bearing or >= 3 bearing-only observations (or, with a
known heading, >= 1 range-bearing or >= 2 bearing-only) by Gauss-Newton least squares;
its covariance is ``(J^T W J)^-1`` at the solution. One assignment (track mode, and
:func:`solve` / :func:`triangulate`) is solved with scalar arithmetic (3x3 normal
equations by Cholesky, covariance in closed form): a handful of observations is too
few for numpy's overhead per call to pay off; the batched solver of global mode gives the same
pose and covariance (to rounding) and serves solves with more than 32 observations.
Degenerate geometry (landmarks at
one place; collinear landmarks with the robot on their line; the robot on the circle
through three bearing-only landmarks, the *danger circle*) is detected from the
geometric dilution and reported as unobservable (status ``NONE`` and a reason), never
as a NaN pose.

:func:`locate_from_snapshot` is the entry point of ``fusion locate``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from fusion.geometry import angle_diff, compose, wrap_angle, wrap_angle_array
from fusion.types import (
    CompassRecord,
    Constraint,
    Estimate,
    FieldMap,
    FloatArray,
    LandmarkObservation,
    LandmarksRecord,
    Pose,
    QualityValue,
    Record,
    Report,
    ReportStatus,
    finite_array,
)
from localizers.base import Localizer, LocalizerConfig, LocalizerInput, MatchMode

__all__ = [
    "GDOP_SINGULAR",
    "QUALITY",
    "Association",
    "Fix",
    "LandmarksBackend",
    "LandmarksConfig",
    "LandmarksLocalizer",
    "associate",
    "locate_from_snapshot",
    "solve",
    "triangulate",
]

GDOP_SINGULAR = 1e6
"""The ``gdop`` figure reported when the geometry is singular (no finite dilution)."""

QUALITY: Mapping[str, type] = MappingProxyType(
    {
        "count": int,
        "used": int,
        "ranged": int,
        "unmatched": int,
        "gdop": float,
        "residual": float,
        "ambiguous": bool,
        "hypotheses": int,
        "candidates": int,
        "degenerate": str,
        "correction_m": float,
        "correction_deg": float,
    }
)
"""Quality figures of a landmarks report (documented in docs/localizers.md)."""

_THETA_GRID = np.linspace(-math.pi, math.pi, 72, endpoint=False)
_Q_FLOOR = 1e-12
_STEP_TOL = 1e-5  # Gauss-Newton stops when a step is below 10 um and 10 urad


class LandmarksConfig(LocalizerConfig):
    """Configuration of landmark triangulation.

    Attributes
    ----------
    bearing_sigma_deg : float
        Standard deviation of a bearing, degrees.
    range_sigma_rel, range_sigma_min_m : float
        Standard deviation of a range: ``max(range_sigma_min_m, range_sigma_rel * range)``.
    use_ranges : bool
        False: ignore measured ranges (bearing-only triangulation).
    gate_sigma : float
        Association gate in track mode (per observation, in sigmas).
    max_residual : float
        A solution whose normalized residual ``sqrt(chi2 / dof)`` is larger is rejected.
    max_gdop : float
        A solution whose geometric dilution is larger is unobservable.
    max_hypotheses : int
        Global mode: at most this many assignments are solved.
    max_candidates : int
        Global mode: at most this many distinct candidates are reported.
    ambiguity_ratio : float
        Global mode: ambiguous when a second candidate scores at least this fraction of
        the best.
    same_pose_m, same_pose_deg : float
        Candidates closer than both are one candidate.
    field_margin_m : float
        Global mode: a candidate farther than this outside the map's bounds is dropped.
    min_separation_m : float
        Landmarks closer together than this count as one place.
    max_iterations : int
        Gauss-Newton iterations.
    """

    bearing_sigma_deg: float = Field(default=1.5, gt=0.0)
    range_sigma_rel: float = Field(default=0.08, ge=0.0)
    range_sigma_min_m: float = Field(default=0.05, gt=0.0)
    use_ranges: bool = True
    gate_sigma: float = Field(default=3.0, gt=0.0)
    max_residual: float = Field(default=3.0, gt=0.0)
    max_gdop: float = Field(default=20.0, gt=0.0)
    max_hypotheses: int = Field(default=4096, ge=1)
    max_candidates: int = Field(default=10, ge=1)
    ambiguity_ratio: float = Field(default=0.5, gt=0.0, le=1.0)
    same_pose_m: float = Field(default=0.25, gt=0.0)
    same_pose_deg: float = Field(default=10.0, gt=0.0)
    field_margin_m: float = Field(default=1.0, ge=0.0)
    min_separation_m: float = Field(default=0.05, gt=0.0)
    max_iterations: int = Field(default=10, ge=1, le=100)


# --------------------------------------------------------------------------- the solver


@dataclass(frozen=True, slots=True, eq=False)
class _Obs:
    """Observations as arrays: bearings (n,), ranges (n,) (0 where none), mask (n,)."""

    bearing: FloatArray
    range: FloatArray
    has_range: NDArray[np.bool_]

    @property
    def n(self) -> int:
        return int(self.bearing.shape[0])


def _obs_arrays(bearings: FloatArray, ranges: FloatArray | None, use_ranges: bool) -> _Obs:
    b = np.asarray(bearings, dtype=np.float64).reshape(-1)
    if ranges is None or not use_ranges:
        r = np.zeros_like(b)
    else:
        r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    has = np.isfinite(r) & (r > 0.0)
    return _Obs(wrap_angle_array(b), np.where(has, r, 0.0), has)


def _init_ranged(L: FloatArray, obs: _Obs) -> FloatArray:
    """Closed-form initial poses from the ranged observations (2-D rigid alignment).

    ``L`` (H, n, 2) field-frame landmark positions; returns (H, 3) ``field_T_base``. The
    points are complex numbers: the rotation best taking the centred robot-frame points
    onto the centred map points is the argument of ``sum(conj(p_c) * L_c)``.
    """
    m = obs.has_range
    p = obs.range[m] * np.exp(1j * obs.bearing[m])  # (k,) base frame
    Lc = L[:, m, 0] + 1j * L[:, m, 1]  # (H, k) field frame
    pm = p.mean()
    Lm = Lc.mean(axis=1)
    rot = ((p - pm).conj() * (Lc - Lm[:, None])).sum(axis=1)
    th = np.angle(rot)
    pos = Lm - np.exp(1j * th) * pm
    return np.stack([pos.real, pos.imag, th], axis=-1)


def _position_given_theta(
    L: FloatArray, obs: _Obs, th: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Least-squares positions from bearing lines for given headings.

    ``L`` (H, n, 2); ``th`` (H, T). Returns positions (H, T, 2) and the sum of squared
    bearing residuals (H, T) (large where the lines are parallel).
    """
    ang = th[:, :, None] + obs.bearing[None, None, :]  # (H, T, n)
    nx, ny = -np.sin(ang), np.cos(ang)  # normals of the bearing lines
    Lx, Ly = L[:, None, :, 0], L[:, None, :, 1]  # (H, 1, n)
    a11 = (nx * nx).sum(-1)
    a12 = (nx * ny).sum(-1)
    a22 = (ny * ny).sum(-1)
    d = nx * Lx + ny * Ly
    b1 = (nx * d).sum(-1)
    b2 = (ny * d).sum(-1)
    det = a11 * a22 - a12 * a12
    ok = det > 1e-9
    sdet = np.where(ok, det, 1.0)
    px = (a22 * b1 - a12 * b2) / sdet
    py = (a11 * b2 - a12 * b1) / sdet
    pred = np.arctan2(Ly - py[..., None], Lx - px[..., None]) - th[..., None]
    res = wrap_angle_array(obs.bearing - pred)
    cost = np.where(ok, (res * res).sum(-1), np.inf)
    return np.stack([px, py], axis=-1), cost


def _init_bearings(L: FloatArray, obs: _Obs, heading: float | None) -> FloatArray:
    """Initial poses (H, 3) from bearings: a scan over headings (or the known heading)."""
    H = L.shape[0]
    if heading is not None:
        th = np.full((H, 1), heading)
    else:
        th = np.broadcast_to(_THETA_GRID, (H, _THETA_GRID.size))
    pos, cost = _position_given_theta(L, obs, th)
    best = np.argmin(cost, axis=1)
    rows = np.arange(H)
    return np.stack([pos[rows, best, 0], pos[rows, best, 1], th[rows, best]], axis=-1)


def _init_heading_ranged(L: FloatArray, obs: _Obs, heading: float) -> FloatArray:
    """Initial poses (H, 3) from the ranged observations and a known heading."""
    m = obs.has_range
    c, s = math.cos(heading), math.sin(heading)
    px = obs.range[m] * np.cos(obs.bearing[m])
    py = obs.range[m] * np.sin(obs.bearing[m])
    x = (L[:, m, 0] - (c * px - s * py)).mean(axis=1)
    y = (L[:, m, 1] - (s * px + c * py)).mean(axis=1)
    return np.stack([x, y, np.full_like(x, heading)], axis=-1)


def _observable(obs: _Obs, heading: float | None) -> bool:
    k = int(obs.has_range.sum())
    if heading is not None:
        return k >= 1 or obs.n >= 2
    return k >= 2 or obs.n >= 3


@dataclass(frozen=True, slots=True, eq=False)
class _Batch:
    x: FloatArray  # (H, 3) field_T_base
    chi2: FloatArray  # (H,)
    info: FloatArray  # (H, 3, 3)  J^T W J
    m: int  # residual rows that carry weight


def _solve_batch(
    L: FloatArray, obs: _Obs, cfg: LandmarksConfig,
    heading: float | None, heading_sigma: float, x0: FloatArray,
) -> _Batch:
    """Gauss-Newton over H assignments at once.

    ``L`` (H, n, 2) field-frame landmark positions, ``x0`` (H, 3) initial
    ``field_T_base`` poses; residuals are bearings (rad), ranges (m) and the optional
    heading (rad), each weighted by its inverse sigma.
    """
    H, n = L.shape[0], obs.n
    wb = 1.0 / math.radians(cfg.bearing_sigma_deg)
    k = int(obs.has_range.sum())
    ri: slice | NDArray[np.intp] = slice(None) if k == n else np.flatnonzero(obs.has_range)
    z_r = obs.range[ri]
    wr = 1.0 / np.maximum(cfg.range_sigma_min_m, cfg.range_sigma_rel * z_r)  # (k,)
    has_h = heading is not None
    rows = n + k + (1 if has_h else 0)
    x = np.array(x0, dtype=np.float64)
    J = np.zeros((H, rows, 3))
    J[:, :n, 2] = -wb
    if has_h:
        J[:, rows - 1, 2] = 1.0 / heading_sigma
    e = np.empty((H, rows))
    eye = np.eye(3) * 1e-12
    A = np.zeros((H, 3, 3))
    chi2 = np.zeros(H)
    Lx, Ly = L[:, :, 0], L[:, :, 1]
    for _ in range(cfg.max_iterations):
        # linearize at x; A and chi2 of the last linearization are returned (the final
        # step is below the tolerance, so they are those of the solution)
        dx = Lx - x[:, 0:1]
        dy = Ly - x[:, 1:2]
        q = np.maximum(dx * dx + dy * dy, _Q_FLOOR)
        iq = wb / q
        J[:, :n, 0] = dy * iq
        J[:, :n, 1] = -dx * iq
        e[:, :n] = wrap_angle_array(obs.bearing - np.arctan2(dy, dx) + x[:, 2:3]) * wb
        if k:
            rr = np.sqrt(q[:, ri])
            f = wr / rr
            J[:, n:n + k, 0] = -dx[:, ri] * f
            J[:, n:n + k, 1] = -dy[:, ri] * f
            e[:, n:n + k] = (z_r - rr) * wr
        if has_h:
            e[:, rows - 1] = wrap_angle_array(float(heading or 0.0) - x[:, 2]) / heading_sigma
        Jt = J.transpose(0, 2, 1)
        A = Jt @ J
        chi2 = (e * e).sum(axis=1)
        delta = np.linalg.solve(A + eye, Jt @ e[:, :, None])[:, :, 0]
        x += delta
        if float(np.abs(delta).max()) < _STEP_TOL:
            break
    x[:, 2] = wrap_angle_array(x[:, 2])
    return _Batch(x, chi2, A, rows)


def _covariances(info: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Inverses of (H, 3, 3) information matrices and a mask of the regular ones.

    A matrix is regular when ``det / prod(diag) > 1e-9`` (a measure of conditioning that
    does not depend on the units of x, y and theta: 1 for a diagonal matrix, 0 when
    singular). Singular ones get ``1e6 * I``.
    """
    diag = info[:, 0, 0] * info[:, 1, 1] * info[:, 2, 2]
    det = np.linalg.det(info)
    regular = (diag > 0.0) & (det > 1e-9 * diag)
    cov = np.linalg.inv(np.where(regular[:, None, None], info, np.eye(3)))
    cov = np.where(regular[:, None, None], 0.5 * (cov + cov.transpose(0, 2, 1)),
                   np.eye(3) * 1e6)
    return cov, regular


def _gdop(cov: FloatArray, regular: NDArray[np.bool_], ranges_pred: FloatArray,
          cfg: LandmarksConfig) -> FloatArray:
    """Position dilution: position sigma over the lateral sigma of one bearing.

    ``sqrt(var_x + var_y) / (sigma_bearing * mean predicted range)``, dimensionless;
    :data:`GDOP_SINGULAR` where the information matrix is singular.
    """
    mean_range = ranges_pred.sum(axis=1) / max(ranges_pred.shape[1], 1)
    scale = math.radians(cfg.bearing_sigma_deg) * np.maximum(mean_range, 1e-3)
    g = np.sqrt(np.maximum(cov[:, 0, 0] + cov[:, 1, 1], 0.0)) / scale
    return np.where(regular, np.minimum(g, GDOP_SINGULAR), GDOP_SINGULAR)


def _classify(P: FloatArray, pose: FloatArray, obs: _Obs, heading: float | None,
              cfg: LandmarksConfig) -> tuple[str, str]:
    """Name the degenerate geometry of one solution: ``(code, explanation)``.

    ``P`` (n, 2) landmark positions (field frame), ``pose`` (3,) the solution.
    """
    spread = float(np.max(np.linalg.norm(P - P[0], axis=1))) if len(P) else 0.0
    if spread < cfg.min_separation_m:
        return "coincident", "the observed landmarks are all at one place"
    bearing_only = not bool(obs.has_range.any()) and heading is None
    if bearing_only:
        centred = P - P.mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[-1] <= 0.01 * sv[0]:
            return ("collinear",
                    "bearing-only landmarks are collinear and the robot is on (or near) their"
                    " line")
        if len(P) == 3:
            circle = _circumcircle(P)
            if circle is not None:
                cx, cy, radius = circle
                off = abs(math.hypot(pose[0] - cx, pose[1] - cy) - radius) / radius
                if off < 0.15:
                    return ("danger_circle",
                            "the robot is on (or near) the circle through the three"
                            " bearing-only landmarks (danger circle)")
    return "singular", "the landmark geometry does not determine the pose"


def _circumcircle(P: FloatArray) -> tuple[float, float, float] | None:
    (ax, ay), (bx, by), (cx, cy) = P[0], P[1], P[2]
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if abs(d) < 1e-12:
        return None
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    return ux, uy, math.hypot(ax - ux, ay - uy)


@dataclass(frozen=True, slots=True, eq=False)
class Fix:
    """The result of one triangulation.

    Attributes
    ----------
    ok : bool
        True when ``pose`` is observable and its residual acceptable.
    pose : ndarray, shape (3,)
        ``field_T_base`` at the observations' time (metres, radians); the last
        iterate, finite, also when not ``ok``.
    cov : ndarray, shape (3, 3)
        Covariance of ``pose`` over (x, y, theta), ``(J^T W J)^-1``; the identity
        times 1e6 when singular.
    chi2 : float
        Weighted sum of squared residuals.
    residual : float
        ``sqrt(chi2 / dof)`` with ``dof`` = residual rows - 3 (0 when ``dof == 0``).
    gdop : float
        Geometric dilution of the position (see :func:`solve`); :data:`GDOP_SINGULAR`
        when singular.
    degenerate : str
        ``""``, ``"coincident"``, ``"collinear"``, ``"danger_circle"``, ``"singular"``, or
        ``"too_few"`` (not enough observations).
    reason : str
        Why not ``ok``; empty otherwise.
    used : int
        Observations used.
    """

    ok: bool
    pose: FloatArray
    cov: FloatArray
    chi2: float
    residual: float
    gdop: float
    degenerate: str
    reason: str
    used: int


def _residual(chi2: FloatArray, m: int) -> FloatArray:
    dof = m - 3
    if dof <= 0:
        return np.zeros_like(chi2)
    return np.asarray(np.sqrt(np.maximum(chi2, 0.0) / dof), dtype=np.float64)


def _solve_assignments(
    L: FloatArray, obs: _Obs, cfg: LandmarksConfig,
    heading: float | None, heading_sigma: float,
) -> tuple[_Batch, FloatArray, NDArray[np.bool_], FloatArray]:
    """Initialize and solve H assignments; returns the batch, covs, regular mask, gdops."""
    k = int(obs.has_range.sum())
    if k >= 2:
        x0 = _init_ranged(L, obs)
    elif heading is not None and k >= 1:
        x0 = _init_heading_ranged(L, obs, heading)
    else:
        x0 = _init_bearings(L, obs, heading)
    batch = _solve_batch(L, obs, cfg, heading, heading_sigma, x0)
    cov, regular = _covariances(batch.info)
    rng = np.hypot(L[:, :, 0] - batch.x[:, 0:1], L[:, :, 1] - batch.x[:, 1:2])
    return batch, cov, regular, _gdop(cov, regular, rng, cfg)


# --------------------------------------------------------------------------- one hypothesis

_SINGLE_MAX_OBS = 32
""":func:`solve` uses the scalar path up to this many observations, the batch beyond."""


@dataclass(frozen=True, slots=True, eq=False)
class _Single:
    """The solution of one assignment (what :func:`_solve_assignments` gives for H = 1)."""

    x: FloatArray  # (3,) field_T_base
    chi2: float
    cov: FloatArray  # (3, 3); 1e6 * I when singular
    regular: bool
    gdop: float
    m: int  # residual rows that carry weight


def _spd_solve3(a00: float, a01: float, a02: float, a11: float, a12: float, a22: float,
                g0: float, g1: float, g2: float) -> tuple[float, float, float] | None:
    """Solve the symmetric 3x3 system ``A d = g`` by Cholesky; None unless positive definite."""
    if not a00 > 0.0:
        return None
    l00 = math.sqrt(a00)
    l10, l20 = a01 / l00, a02 / l00
    d1 = a11 - l10 * l10
    if not d1 > 0.0:
        return None
    l11 = math.sqrt(d1)
    l21 = (a12 - l20 * l10) / l11
    d2 = a22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return None
    l22 = math.sqrt(d2)
    y0 = g0 / l00
    y1 = (g1 - l10 * y0) / l11
    y2 = (g2 - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    return (y0 - l10 * x1 - l20 * x2) / l00, x1, x2


def _cov3(a00: float, a01: float, a02: float, a11: float, a12: float, a22: float
          ) -> tuple[FloatArray, bool]:
    """Inverse of one symmetric 3x3 information matrix, as :func:`_covariances` does.

    The matrix is scaled to a unit diagonal, ``S = D^-1/2 A D^-1/2``; it is regular when
    ``det S = det A / prod(diag) > 1e-9`` (the same test), and then the covariance is
    ``D^-1/2 adj(S) D^-1/2 / det S``. Singular ones get ``1e6 * I``.
    """
    if not a00 * a11 * a22 > 0.0:
        return np.eye(3) * 1e6, False
    s0, s1, s2 = 1.0 / math.sqrt(a00), 1.0 / math.sqrt(a11), 1.0 / math.sqrt(a22)
    b01, b02, b12 = a01 * s0 * s1, a02 * s0 * s2, a12 * s1 * s2
    c00, c11, c22 = 1.0 - b12 * b12, 1.0 - b02 * b02, 1.0 - b01 * b01
    c01, c02, c12 = b02 * b12 - b01, b01 * b12 - b02, b01 * b02 - b12
    det = c00 + b01 * c01 + b02 * c02
    if not det > 1e-9:
        return np.eye(3) * 1e6, False
    t0, t1, t2 = s0 / det, s1 / det, s2 / det
    v01, v02, v12 = c01 * t0 * s1, c02 * t0 * s2, c12 * t1 * s2
    return np.array([[c00 * t0 * s0, v01, v02], [v01, c11 * t1 * s1, v12],
                     [v02, v12, c22 * t2 * s2]]), True


def _solve_single(
    P: FloatArray, obs: _Obs, cfg: LandmarksConfig,
    heading: float | None, heading_sigma: float,
) -> _Single:
    """Initialize and solve one assignment with scalar arithmetic.

    The same Gauss-Newton as :func:`_solve_batch` (same initial pose, residuals,
    weights, damping, stopping rule; covariance and dilution from the last
    linearization) without the numpy call overhead that dominates for a handful of
    observations; a step that is not finite is not taken. ``P`` (n, 2) field-frame
    landmark positions, ``obs`` their n observations (n <= :data:`_SINGLE_MAX_OBS`).
    """
    n = obs.n
    bl = obs.bearing.tolist()
    rl = obs.range.tolist()
    hl = obs.has_range.tolist()
    lx_l = P[:, 0].tolist()
    ly_l = P[:, 1].tolist()
    k = sum(hl)
    # the initial pose, as _solve_assignments chooses it
    if k >= 2:  # 2-D rigid alignment of the ranged points (see _init_ranged)
        pts = [(complex(rr * math.cos(bb), rr * math.sin(bb)), complex(lx, ly))
               for bb, rr, hh, lx, ly in zip(bl, rl, hl, lx_l, ly_l, strict=True) if hh]
        pm = sum(p for p, _ in pts) / k
        lm = sum(q for _, q in pts) / k
        rot = sum((p - pm).conjugate() * (q - lm) for p, q in pts)
        th = math.atan2(rot.imag, rot.real)
        pos = lm - complex(math.cos(th), math.sin(th)) * pm
        x, y = pos.real, pos.imag
    elif heading is not None and k >= 1:  # see _init_heading_ranged
        th = heading
        c, s = math.cos(th), math.sin(th)
        sx = sy = 0.0
        for bb, rr, hh, lx, ly in zip(bl, rl, hl, lx_l, ly_l, strict=True):
            if hh:
                px, py = rr * math.cos(bb), rr * math.sin(bb)
                sx += lx - (c * px - s * py)
                sy += ly - (s * px + c * py)
        x, y = sx / k, sy / k
    else:  # the heading scan is a vectorized search: one batch of one
        x, y, th = _init_bearings(P[None], obs, heading)[0].tolist()
    wb = 1.0 / math.radians(cfg.bearing_sigma_deg)
    wb2 = wb * wb
    rmin, rrel = cfg.range_sigma_min_m, cfg.range_sigma_rel
    rows = [(lx, ly, bb, rr, 1.0 / max(rmin, rrel * rr) if hh else 0.0)
            for lx, ly, bb, rr, hh in zip(lx_l, ly_l, bl, rl, hl, strict=True)]
    hw = 1.0 / heading_sigma if heading is not None else 0.0
    a00 = a01 = a02 = a11 = a12 = a22 = chi2 = 0.0
    for _ in range(cfg.max_iterations):
        a00 = a01 = a02 = a11 = a12 = g0 = g1 = g2 = chi2 = 0.0
        a22 = n * wb2
        for lx, ly, bb, rr, wr in rows:
            dx, dy = lx - x, ly - y
            q = dx * dx + dy * dy
            if q < _Q_FLOOR:
                q = _Q_FLOOR
            iq = wb / q
            j0, j1 = dy * iq, -dx * iq  # and -wb for theta
            e = wrap_angle(bb - math.atan2(dy, dx) + th) * wb
            a00 += j0 * j0
            a01 += j0 * j1
            a02 -= j0 * wb
            a11 += j1 * j1
            a12 -= j1 * wb
            g0 += j0 * e
            g1 += j1 * e
            g2 -= wb * e
            chi2 += e * e
            if wr:
                rq = math.sqrt(q)
                f = wr / rq
                k0, k1 = -dx * f, -dy * f
                e = (rr - rq) * wr
                a00 += k0 * k0
                a01 += k0 * k1
                a11 += k1 * k1
                g0 += k0 * e
                g1 += k1 * e
                chi2 += e * e
        if heading is not None:
            e = wrap_angle(heading - th) / heading_sigma
            a22 += hw * hw
            g2 += hw * e
            chi2 += e * e
        step = _spd_solve3(a00 + 1e-12, a01, a02, a11 + 1e-12, a12, a22 + 1e-12, g0, g1, g2)
        if step is None:  # not positive definite in floating point: as the batch does
            A = np.array([[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]) + np.eye(3) * 1e-12
            try:
                step = tuple(np.linalg.solve(A, np.array([g0, g1, g2])).tolist())
            except np.linalg.LinAlgError:
                break
        d0, d1, d2 = step
        if not (math.isfinite(d0) and math.isfinite(d1) and math.isfinite(d2)):
            break
        x += d0
        y += d1
        th += d2
        if abs(d0) < _STEP_TOL and abs(d1) < _STEP_TOL and abs(d2) < _STEP_TOL:
            break
    cov, regular = _cov3(a00, a01, a02, a11, a12, a22)
    m = n + k + (1 if heading is not None else 0)
    if regular:
        mean_range = sum(math.hypot(lx - x, ly - y) for lx, ly in zip(lx_l, ly_l, strict=True)
                         ) / n
        scale = math.radians(cfg.bearing_sigma_deg) * max(mean_range, 1e-3)
        gdop = min(math.sqrt(max(float(cov[0, 0] + cov[1, 1]), 0.0)) / scale, GDOP_SINGULAR)
    else:
        gdop = GDOP_SINGULAR
    return _Single(np.array([x, y, wrap_angle(th)]), chi2, cov, regular, gdop, m)


def _single_batched(
    P: FloatArray, obs: _Obs, cfg: LandmarksConfig,
    heading: float | None, heading_sigma: float,
) -> _Single:
    """One assignment solved by the batched path (H = 1): the reference of the scalar one."""
    batch, cov, regular, gdop = _solve_assignments(P[None], obs, cfg, heading, heading_sigma)
    return _Single(batch.x[0], float(batch.chi2[0]), cov[0], bool(regular[0]),
                   float(gdop[0]), batch.m)


def solve(
    positions: FloatArray,
    bearings: FloatArray,
    ranges: FloatArray | None = None,
    *,
    config: LandmarksConfig | None = None,
    heading: float | None = None,
    heading_sigma: float = math.radians(3.0),
) -> Fix:
    """Triangulate the robot's pose from associated landmark observations.

    Parameters
    ----------
    positions : ndarray, shape (n, 2)
        The observed landmarks' positions, ``field`` frame, metres.
    bearings : ndarray, shape (n,)
        Their bearings, ``base`` frame, radians.
    ranges : ndarray, shape (n,), optional
        Their ranges, metres; NaN (or <= 0) where not measured.
    config : LandmarksConfig, optional
        Noise and thresholds (defaults when omitted).
    heading : float, optional
        A known heading of the robot, ``field`` frame, radians (e.g. a compass), used as
        one more residual with ``heading_sigma`` (radians).

    Returns
    -------
    Fix
        The pose ``field_T_base`` at the observations' time, its covariance and figures.
        Never NaN: too few observations or degenerate geometry give ``ok=False`` with
        ``degenerate`` and ``reason`` set.
    """
    cfg = config if config is not None else LandmarksConfig()
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    obs = _obs_arrays(bearings, ranges, cfg.use_ranges)
    if not _observable(obs, heading):
        k = int(obs.has_range.sum())
        need = ("need >= 1 range-bearing or >= 2 bearing-only observations with a heading"
                if heading is not None else
                "need >= 2 range-bearing or >= 3 bearing-only observations")
        return Fix(False, np.zeros(3), np.eye(3) * 1e6, 0.0, 0.0, GDOP_SINGULAR, "too_few",
                   f"{need} (got {k} range-bearing, {obs.n - k} bearing-only)", obs.n)
    one = (_solve_single if obs.n <= _SINGLE_MAX_OBS else _single_batched)(
        P, obs, cfg, heading, heading_sigma)
    x, g = one.x, one.gdop
    dof = one.m - 3
    residual = math.sqrt(max(one.chi2, 0.0) / dof) if dof > 0 else 0.0
    if not (one.regular and g <= cfg.max_gdop and all(map(math.isfinite, x.tolist()))):
        code, why = _classify(P, x, obs, heading, cfg)
        x = np.where(np.isfinite(x), x, 0.0)
        detail = (f"geometric dilution {g:.3g} > max_gdop {cfg.max_gdop:g}" if one.regular
                  else "singular geometry")
        return Fix(False, x, np.eye(3) * 1e6, one.chi2, residual, g, code,
                   f"unobservable: {why} ({detail})", obs.n)
    if residual > cfg.max_residual:
        return Fix(False, x, one.cov, one.chi2, residual, g, "",
                   f"residual {residual:.2f} > max_residual {cfg.max_residual:g}"
                   " (observations disagree)", obs.n)
    return Fix(True, x, one.cov, one.chi2, residual, g, "", "", obs.n)


def triangulate(
    positions: FloatArray, bearings: FloatArray, ranges: FloatArray | None = None,
    *, config: LandmarksConfig | None = None,
) -> Fix:
    """:func:`solve` without a heading: the benchmarked "one triangulation"."""
    return solve(positions, bearings, ranges, config=config)


# --------------------------------------------------------------------------- association


def _code(v: str | None) -> str:
    """An attribute as a comparable code: ``""`` for None; trailing NUL characters
    dropped (as a numpy string array of the codes, the earlier form, drops them)."""
    return "" if v is None else v.rstrip("\x00")


_MAP_CODES: dict[int, tuple[object, tuple[tuple[str, str, str, str], ...]]] = {}
"""The map landmarks' attribute codes, per landmarks tuple (a map's are built once)."""


def _map_codes(field_map: FieldMap) -> tuple[tuple[str, str, str, str], ...]:
    """``(id, kind, color, shape)`` codes of each of the map's landmarks (L of them)."""
    lms = field_map.landmarks
    hit = _MAP_CODES.get(id(lms))
    if hit is not None and hit[0] is lms:
        return hit[1]
    codes = tuple((_code(lm.id), _code(lm.kind), _code(lm.color), _code(lm.shape))
                  for lm in lms)
    if len(_MAP_CODES) > 32:  # a process that loads many maps: keep the cache small
        _MAP_CODES.clear()
    _MAP_CODES[id(lms)] = (lms, codes)
    return codes


def _compatible(observations: Sequence[LandmarkObservation], field_map: FieldMap
                ) -> NDArray[np.bool_]:
    """(n, L) mask: observation i may be map landmark j (id, kind, colour, shape).

    A known id must be the landmark's, the kinds equal, and a colour or shape known on
    both sides equal. A loop over the pairs: a cycle sees a few landmarks of a map of a
    few, and string comparisons in Python cost less than numpy's string arrays."""
    rows = _compatible_rows(observations, field_map)
    return np.array(rows, dtype=bool).reshape(len(observations), len(field_map.landmarks))


def _compatible_rows(observations: Sequence[LandmarkObservation], field_map: FieldMap
                     ) -> list[list[bool]]:
    """:func:`_compatible` as lists of bools."""
    lms = _map_codes(field_map)
    rows = []
    for o in observations:
        oi, ok, oc, osh = _code(o.id), _code(o.kind), _code(o.color), _code(o.shape)
        rows.append([(oi == "" or oi == mi) and ok == mk
                     and (oc == "" or mc == "" or oc == mc)
                     and (osh == "" or ms == "" or osh == ms)
                     for mi, mk, mc, ms in lms])
    return rows


@dataclass(frozen=True, slots=True, eq=False)
class Association:
    """Observations matched to map landmarks (track mode).

    Attributes
    ----------
    obs_index, lm_index : ndarray of int, shape (k,)
        Observation ``obs_index[i]`` is map landmark ``lm_index[i]``; sorted by
        observation.
    unmatched : int
        Observations with no landmark (none compatible, outside the gate, or taken).
    ambiguous : bool
        Some observation had two compatible landmarks inside the gate.
    """

    obs_index: NDArray[np.intp]
    lm_index: NDArray[np.intp]
    unmatched: int
    ambiguous: bool


def associate(
    observations: Sequence[LandmarkObservation], field_map: FieldMap, prior: Estimate,
    config: LandmarksConfig | None = None,
) -> Association:
    """Match observations to map landmarks around the prior (track mode).

    Parameters
    ----------
    observations : sequence of LandmarkObservation
        ``base`` frame at the prior's time.
    field_map : FieldMap
        The landmarks, ``field`` frame.
    prior : Estimate
        Predicted pose ``field_T_base`` (metres, radians) and its covariance, shape
        (3, 3) (a (1, 1), (1, 3) or (3, 1) one is broadcast).

    Returns
    -------
    Association
        Observations identified by ``id`` or by unique attributes are matched whatever
        the prior says; the others to the nearest prediction inside the gate.

    Notes
    -----
    Plain floats over the (observation, landmark) pairs: a cycle sees a few landmarks of
    a map of a few, and some forty numpy calls on (n, L) arrays cost more than the
    arithmetic. The results are those of the numpy code this replaced (kept as the
    reference in tests/test_speed_paths.py), non-finite inputs and zero variances
    included: a division by zero gives a signed infinity or NaN (as numpy divides), an
    infinite bearing wraps to NaN, an infinity times a zero Jacobian entry is NaN, and a
    NaN distance is never inside the gate. A NaN cost is possible only for the one
    compatible landmark of an observation; numpy's ``argmin`` picked the NaN and left the
    observation unmatched, so here the cost is infinite instead (the same outcome, and
    the sort by cost stays a total order). Such inputs cannot come from a log (the reader and
    :func:`_observations` keep finite numbers only, maps are validated); they can from a
    direct call, a non-finite or indefinite prior, or an extreme configuration.
    """
    cfg = config if config is not None else LandmarksConfig()
    n, nl = len(observations), len(field_map.landmarks)
    if n == 0 or nl == 0:
        empty = np.zeros(0, dtype=np.intp)
        return Association(empty, empty, n, False)
    pose = prior.pose
    px, py, pth = pose.x, pose.y, pose.theta
    cov = np.asarray(prior.cov, dtype=np.float64)
    if cov.shape != (3, 3):
        if cov.ndim != 2:
            raise ValueError(f"the prior covariance must be 3x3, got shape {cov.shape}")
        cov = np.broadcast_to(cov, (3, 3))  # what the einsum of the numpy code did
    rows3 = cov.tolist()
    (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = rows3
    isfinite = math.isfinite
    # the sum of the nine is finite when all are (the cheap common case); when it is not,
    # a NaN or infinity is there or finite entries overflowed: the exact test decides
    finite_cov = (isfinite(p00 + p01 + p02 + p10 + p11 + p12 + p20 + p21 + p22)
                  or finite_array(cov))
    compat = _compatible_rows(observations, field_map)
    # a landmark no observation may be needs no prediction, an incompatible pair no cost
    needed = [any(col) for col in zip(*compat, strict=True)]
    nan = math.nan
    obs = _obs_arrays(np.array([o.bearing for o in observations], dtype=np.float64),
                      np.array([nan if o.range is None else o.range for o in observations],
                               dtype=np.float64), cfg.use_ranges)
    bearings, ranges, has = obs.bearing.tolist(), obs.range.tolist(), obs.has_range.tolist()
    var_b0 = math.radians(cfg.bearing_sigma_deg) ** 2
    # per landmark: predicted range, bearing (before the heading), and their variances
    lm: list[tuple[float, float, float, float]] = []
    for (lx, ly), need in zip(field_map.lm_position.tolist(), needed, strict=True):
        if not need:
            lm.append((nan, nan, nan, nan))
            continue
        dx, dy = lx - px, ly - py
        q = max(dx * dx + dy * dy, _Q_FLOOR)  # NaN stays NaN (as np.maximum)
        rr = math.sqrt(q)
        a, b, c, d = dy / q, -dx / q, -dx / rr, -dy / rr
        if finite_cov and isfinite(q):  # everything finite: J P J^T multiplied out
            var_b = (a * (p00 * a + p01 * b - p02) + b * (p10 * a + p11 * b - p12)
                     - (p20 * a + p21 * b - p22)) + var_b0
            var_r = c * (p00 * c + p01 * d) + d * (p10 * c + p11 * d)
        else:  # every term, zero Jacobian entries too (0 * inf is NaN), as the einsum
            var_b = _quad((a, b, -1.0), rows3) + var_b0
            var_r = _quad((c, d, 0.0), rows3)
        lm.append((rr, math.atan2(dy, dx) - pth, var_b, var_r))
    g2 = cfg.gate_sigma ** 2
    inf = math.inf
    costs: list[list[float]] = []
    unique: list[bool] = []
    ambiguous = False
    for bi, ri, hi, ci in zip(bearings, ranges, has, compat, strict=True):
        sig = max(cfg.range_sigma_min_m, cfg.range_sigma_rel * ri)
        sig2 = sig * sig
        limit = g2 * (2.0 if hi else 1.0)
        uniq = sum(ci) == 1
        row: list[float] = []
        inside_compat = 0
        for (rr, pred, var_b, var_r), ok in zip(lm, ci, strict=True):
            if not ok:
                row.append(inf)
                continue
            nu_b = wrap_angle(bi - pred)
            e = nu_b * nu_b
            d2 = e / var_b if var_b else _div(e, var_b)
            if hi:
                nu_r = ri - rr
                den = var_r + sig2
                e = nu_r * nu_r
                d2 = d2 + (e / den if den else _div(e, den))
            # allowed: inside the gate, or the only compatible landmark at a distance
            # that is not NaN (numpy's argmin took the NaN: no match)
            if d2 <= limit:
                inside_compat += 1
                row.append(d2)
            else:
                row.append(d2 if uniq and d2 == d2 else inf)
        ambiguous = ambiguous or inside_compat >= 2
        unique.append(uniq)
        costs.append(row)
    order = sorted(range(n), key=lambda i: (not unique[i], min(costs[i])))
    taken = [False] * nl
    pairs: list[tuple[int, int]] = []
    rng_l = range(nl)
    for i in order:
        cost_i = costs[i]
        row = [inf if taken[j] else cost_i[j] for j in rng_l]
        j = min(rng_l, key=row.__getitem__)
        if isfinite(row[j]):
            taken[j] = True
            pairs.append((i, j))
    pairs.sort()
    return Association(np.array([i for i, _ in pairs], dtype=np.intp),
                       np.array([j for _, j in pairs], dtype=np.intp), n - len(pairs),
                       ambiguous)


def _div(a: float, b: float) -> float:
    """``a / b`` for a zero ``b`` as numpy divides: a signed infinity, NaN for 0/0 or NaN/0."""
    if b:
        return a / b
    if a == 0.0 or a != a:
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _quad(j: tuple[float, float, float], p: list[list[float]]) -> float:
    """``j P j^T`` term by term, ``(j_i P_ij) j_j`` (as ``einsum("i,ij,j")``), so that an
    infinity times a zero entry of ``j`` is NaN there too."""
    t = 0.0
    for ji, (r0, r1, r2) in zip(j, p, strict=True):
        t += ji * r0 * j[0] + ji * r1 * j[1] + ji * r2 * j[2]
    return t


def _assignments(compat: NDArray[np.bool_], max_hypotheses: int
                 ) -> tuple[NDArray[np.intp], NDArray[np.intp], int]:
    """Every consistent assignment of observations to landmarks (global mode).

    Returns the used observation indices (k,), the assignments (H, k) of landmark
    indices with no landmark used twice, and the number of observations left out
    (none compatible, or dropped, most ambiguous first, to stay under the bound).
    """
    counts = compat.sum(axis=1)
    usable = [int(i) for i in np.argsort(counts, kind="stable") if counts[i] > 0]
    dropped = compat.shape[0] - len(usable)
    total = 1
    keep: list[int] = []
    for i in usable:
        if total * int(counts[i]) > max_hypotheses and len(keep) >= 2:
            dropped += 1
            continue
        total *= int(counts[i])
        keep.append(i)
    keep.sort()
    if not keep:
        return np.zeros(0, dtype=np.intp), np.zeros((0, 0), dtype=np.intp), dropped
    grids = np.meshgrid(*[np.flatnonzero(compat[i]) for i in keep], indexing="ij")
    A = np.stack([g.reshape(-1) for g in grids], axis=-1).astype(np.intp)  # (H, k)
    s = np.sort(A, axis=1)
    distinct = np.all(s[:, 1:] != s[:, :-1], axis=1) if A.shape[1] > 1 else np.ones(
        A.shape[0], dtype=bool)
    return np.array(keep, dtype=np.intp), A[distinct][:max_hypotheses], dropped


@dataclass(frozen=True, slots=True, eq=False)
class _Global:
    fix: Fix | None
    candidates: tuple[tuple[Pose, float], ...]
    hypotheses: int
    unmatched: int
    ambiguous: bool


def _global(observations: Sequence[LandmarkObservation], field_map: FieldMap,
            cfg: LandmarksConfig, heading: float | None, heading_sigma: float) -> _Global:
    """Try every consistent assignment; rank the distinct solutions."""
    n = len(observations)
    if n == 0 or not field_map.landmarks:
        return _Global(None, (), 0, n, False)
    compat = _compatible(observations, field_map)
    keep, A, unmatched = _assignments(compat, cfg.max_hypotheses)
    b = np.array([observations[i].bearing for i in keep.tolist()], dtype=np.float64)
    r = np.array([observations[i].range if observations[i].range is not None else np.nan
                  for i in keep.tolist()], dtype=np.float64)
    obs = _obs_arrays(b, r, cfg.use_ranges)
    if len(A) == 0 or not _observable(obs, heading):
        fix = solve(np.zeros((obs.n, 2)), b, r, config=cfg, heading=heading,
                    heading_sigma=heading_sigma) if not _observable(obs, heading) else None
        return _Global(fix, (), len(A), unmatched, False)
    L = field_map.lm_position[A]  # (H, k, 2)
    batch, cov, regular, gdop = _solve_assignments(L, obs, cfg, heading, heading_sigma)
    res = _residual(batch.chi2, batch.m)
    xmin, ymin, xmax, ymax = field_map.bounds()
    mg = cfg.field_margin_m
    inside = ((batch.x[:, 0] >= xmin - mg) & (batch.x[:, 0] <= xmax + mg)
              & (batch.x[:, 1] >= ymin - mg) & (batch.x[:, 1] <= ymax + mg))
    good = regular & (gdop <= cfg.max_gdop) & (res <= cfg.max_residual) & inside & np.all(
        np.isfinite(batch.x), axis=1)
    if not np.any(good):
        # explain with the best-fitting hypothesis
        h = int(np.argmin(np.where(np.isfinite(batch.chi2), batch.chi2, np.inf)))
        fix = solve(L[h], b, r, config=cfg, heading=heading, heading_sigma=heading_sigma)
        if fix.ok:  # it fits but lies outside the map
            fix = Fix(False, fix.pose, fix.cov, fix.chi2, fix.residual, fix.gdop, "",
                      "no assignment gives a pose inside the map", fix.used)
        return _Global(fix, (), len(A), unmatched, False)
    idx = np.flatnonzero(good)
    idx = idx[np.argsort(batch.chi2[idx], kind="stable")]
    # likelihood ratio to the best hypothesis, times the best one's own goodness of fit
    score = np.exp(-0.5 * (batch.chi2[idx] - batch.chi2[idx[0]])) * math.exp(
        -0.5 * float(res[idx[0]]) ** 2)
    chosen: list[int] = []
    scores: list[float] = []
    for h, sc in zip(idx.tolist(), score.tolist(), strict=True):  # distinct poses only
        xh = batch.x[h]
        if any(math.hypot(*(xh[:2] - batch.x[c][:2])) < cfg.same_pose_m
               and abs(angle_diff(float(xh[2]), float(batch.x[c][2])))
               < math.radians(cfg.same_pose_deg) for c in chosen):
            continue
        chosen.append(h)
        scores.append(float(sc))
        if len(chosen) >= cfg.max_candidates:
            break
    best = chosen[0]
    fix = Fix(True, batch.x[best].copy(), cov[best], float(batch.chi2[best]),
              float(res[best]), float(gdop[best]), "", "", obs.n)
    cands = tuple((Pose.from_array(batch.x[h]), s) for h, s in zip(chosen, scores, strict=True))
    ambiguous = len(scores) > 1 and scores[1] >= cfg.ambiguity_ratio * scores[0]
    return _Global(fix, cands, len(A), unmatched, ambiguous)


# --------------------------------------------------------------------------- the localizer


def _observations(records: Sequence[Record]) -> tuple[float | None, list[LandmarkObservation]]:
    """The observations of the latest landmarks records (all those with the latest ``t``)."""
    recs = [r for r in records if isinstance(r, LandmarksRecord)]
    if not recs:
        return None, []
    t = max(r.t for r in recs)
    obs = [o for r in recs if r.t == t for o in r.observations
           if math.isfinite(o.bearing) and (o.range is None or math.isfinite(o.range))]
    return t, obs


def _move(fix_pose: FloatArray, cov: FloatArray, motion: FloatArray
          ) -> tuple[FloatArray, FloatArray]:
    """Bring ``field_T_base(t_rec)`` to the cycle: ``pose (+) motion``, cov ``G C G^T``."""
    pose = compose(fix_pose, motion)
    c, s = math.cos(float(fix_pose[2])), math.sin(float(fix_pose[2]))
    ux, uy = float(motion[0]), float(motion[1])
    G = np.array([[1.0, 0.0, -s * ux - c * uy], [0.0, 1.0, c * ux - s * uy], [0.0, 0.0, 1.0]])
    new = G @ cov @ G.T
    return pose, 0.5 * (new + new.T)


def _report(
    source: str, t: float, fix: Fix | None, quality: dict[str, QualityValue],
    prior: Pose | None, candidates: tuple[tuple[Pose, float], ...] = (),
    motion: FloatArray | None = None, reason_if_none: str = "",
) -> Report:
    if fix is None or not fix.ok:
        if fix is not None:
            quality.update(gdop=fix.gdop, residual=fix.residual, degenerate=fix.degenerate)
        return Report(source, t, ReportStatus.NONE, quality=quality,
                      reason=fix.reason if fix is not None else reason_if_none)
    pose_a, cov = fix.pose, fix.cov
    if motion is not None and np.all(np.isfinite(motion)):
        pose_a, cov = _move(pose_a, cov, motion)
        candidates = tuple((Pose.from_array(compose(c.to_array(), motion)), s)
                           for c, s in candidates)
    pose = Pose.from_array(pose_a)
    quality.update(gdop=fix.gdop, residual=fix.residual, degenerate="", used=fix.used)
    if prior is not None:
        quality["correction_m"] = math.hypot(pose.x - prior.x, pose.y - prior.y)
        quality["correction_deg"] = math.degrees(abs(angle_diff(pose.theta, prior.theta)))
    constraint = Constraint(H=np.eye(3), z=pose.to_array(), R=cov,
                            angular=np.array([False, False, True]))
    return Report(source, t, ReportStatus.POSE, pose=pose, cov=cov, constraint=constraint,
                  quality=quality, candidates=candidates)


def _base_quality(count: int) -> dict[str, QualityValue]:
    return {"count": count, "used": 0, "ranged": 0, "unmatched": 0, "gdop": GDOP_SINGULAR,
            "residual": 0.0, "ambiguous": False, "hypotheses": 0, "candidates": 0,
            "degenerate": "", "correction_m": None, "correction_deg": None}


class LandmarksLocalizer:
    """Landmark triangulation for one map (stateless between cycles)."""

    def __init__(self, name: str, config: LandmarksConfig, field_map: FieldMap) -> None:
        self.name = name
        self.config = config
        self.field_map = field_map

    def reset(self) -> None:
        """Nothing to forget: each cycle is triangulated on its own."""

    def estimate(
        self, observations: Sequence[LandmarkObservation], t: float, mode: MatchMode,
        prior: Estimate | None = None, heading: float | None = None,
        heading_sigma: float = math.radians(3.0),
        motion: FloatArray | None = None,
    ) -> Report:
        """Triangulate from observations taken at one time.

        Parameters
        ----------
        observations : sequence of LandmarkObservation
            ``base`` frame at the observations' time.
        t : float
            The report's time, seconds.
        mode : {"track", "global"}
            ``track`` needs ``prior``; ``global`` tries every consistent assignment.
        prior : Estimate, optional
            Predicted ``field_T_base`` (metres, radians) for association and the
            ``correction_*`` figures.
        heading, heading_sigma : float, optional
            A known heading, ``field`` frame, and its sigma, radians.
        motion : ndarray, shape (3,), optional
            ``base(t_obs)_T_base(t)`` to bring the result to ``t``.

        Returns
        -------
        Report
            ``POSE`` with the pose ``field_T_base(t)``, or ``NONE`` with a reason.
        """
        cfg = self.config
        quality = _base_quality(len(observations))
        ranged = sum(1 for o in observations if o.range is not None and o.range > 0)
        quality["ranged"] = ranged if cfg.use_ranges else 0
        prior_pose = prior.pose if prior is not None else None
        if not observations:
            return _report(self.name, t, None, quality, prior_pose,
                           reason_if_none="no landmark observation this cycle")
        if not self.field_map.landmarks:
            return _report(self.name, t, None, quality, prior_pose,
                           reason_if_none="the map has no landmarks")
        if mode == "global" or prior is None:
            g = _global(observations, self.field_map, cfg, heading, heading_sigma)
            quality.update(hypotheses=g.hypotheses, unmatched=g.unmatched,
                           ambiguous=g.ambiguous, candidates=len(g.candidates))
            return _report(self.name, t, g.fix, quality, prior_pose, g.candidates, motion,
                           reason_if_none="no landmark matches the map")
        assoc = associate(observations, self.field_map, prior, cfg)
        quality.update(unmatched=assoc.unmatched, ambiguous=assoc.ambiguous, hypotheses=1)
        if len(assoc.obs_index) == 0:
            return _report(self.name, t, None, quality, prior_pose,
                           reason_if_none="no observation matches a map landmark")
        sel = [observations[i] for i in assoc.obs_index.tolist()]
        P = self.field_map.lm_position[assoc.lm_index]
        b = np.array([o.bearing for o in sel], dtype=np.float64)
        r = np.array([o.range if o.range is not None else np.nan for o in sel])
        fix = solve(P, b, r, config=cfg, heading=heading, heading_sigma=heading_sigma)
        # an outlier among the matches: drop the worst-fitting observation and retry
        while not fix.ok and fix.degenerate == "" and len(sel) > 2:
            worst = _worst(P, b, r, fix.pose, cfg)
            keep = np.arange(len(sel)) != worst
            P, b, r = P[keep], b[keep], r[keep]
            sel = [o for o, k in zip(sel, keep.tolist(), strict=True) if k]
            quality["unmatched"] = int(quality["unmatched"] or 0) + 1
            fix = solve(P, b, r, config=cfg, heading=heading, heading_sigma=heading_sigma)
        return _report(self.name, t, fix, quality, prior_pose, (), motion)

    def update(self, inp: LocalizerInput) -> Report:
        """Triangulate from the cycle's latest landmarks record(s).

        The observations of the landmarks records with the latest ``t`` are used
        (``base`` frame at that ``t``); the pose is brought to the cycle's time with
        ``inp.motion_to_cycle``. Returns ``POSE`` (``field`` frame) or ``NONE``.
        """
        t_obs, obs = _observations(inp.cycle.records)
        if t_obs is None:
            return Report(self.name, inp.cycle.t, ReportStatus.NONE,
                          quality=_base_quality(0), reason="no landmarks record this cycle")
        motion = inp.motion_to_cycle(t_obs) if t_obs < inp.cycle.t else None
        return self.estimate(obs, inp.cycle.t, inp.mode, inp.prior, motion=motion)


def _worst(P: FloatArray, b: FloatArray, r: FloatArray, pose: FloatArray,
           cfg: LandmarksConfig) -> int:
    """Index of the observation with the largest normalized residual at ``pose``."""
    dx, dy = P[:, 0] - pose[0], P[:, 1] - pose[1]
    eb = wrap_angle_array(b - (np.arctan2(dy, dx) - pose[2])) / math.radians(
        cfg.bearing_sigma_deg)
    rr = np.hypot(dx, dy)
    has = np.isfinite(r) & (r > 0) & cfg.use_ranges
    sig = np.maximum(cfg.range_sigma_min_m, cfg.range_sigma_rel * np.where(has, r, 0.0))
    er = np.where(has, (np.where(has, r, 0.0) - rr) / sig, 0.0)
    return int(np.argmax(eb * eb + er * er))


class LandmarksBackend:
    """Registry entry of landmark triangulation (kind ``landmarks``)."""

    kind: ClassVar[str] = "landmarks"
    Config: ClassVar[type[LocalizerConfig]] = LandmarksConfig
    QUALITY: ClassVar[Mapping[str, type]] = QUALITY

    @classmethod
    def create(cls, name: str, config: LocalizerConfig, field_map: FieldMap) -> Localizer:
        """Build a :class:`LandmarksLocalizer` for ``field_map``'s landmarks."""
        if not isinstance(config, LandmarksConfig):
            raise TypeError(f"landmarks needs a LandmarksConfig, got {type(config).__name__}")
        return LandmarksLocalizer(name, config, field_map)


# --------------------------------------------------------------------------- fusion locate


def locate_from_snapshot(
    field_map: FieldMap,
    records: Sequence[Record],
    *,
    guess: Estimate | None = None,
    config: LandmarksConfig | None = None,
    compass_offset_deg: float = 0.0,
    compass_sigma_deg: float = 3.0,
    use_compass: bool = True,
) -> Report:
    """One-shot localization from a snapshot's landmark (and compass) records.

    Parameters
    ----------
    field_map : FieldMap
        The map with its landmarks, ``field`` frame.
    records : sequence of Record
        The snapshot (all its records are taken as simultaneous): the observations of
        every ``landmarks`` record, and the heading of the last ``compass`` record.
    guess : Estimate, optional
        ``--guess``: the pose ``field_T_base`` (metres, radians) with a covariance;
        associates around it (track mode). Without it the search is global.
    config : LandmarksConfig, optional
        Noise and thresholds (defaults when omitted).
    compass_offset_deg, compass_sigma_deg : float
        The compass heading plus the offset is the robot's ``field`` heading; its sigma.
    use_compass : bool
        False: ignore compass records.

    Returns
    -------
    Report
        ``source="landmarks"``, ``t`` of the snapshot's last record. ``POSE`` with the
        best pose, its covariance, ``candidates`` best first (global mode) and the
        ``ambiguous`` quality figure; or ``NONE`` with a reason.
    """
    cfg = config if config is not None else LandmarksConfig()
    obs = [o for r in records if isinstance(r, LandmarksRecord) for o in r.observations
           if math.isfinite(o.bearing) and (o.range is None or math.isfinite(o.range))]
    heading: float | None = None
    if use_compass:
        compass = [r for r in records if isinstance(r, CompassRecord)
                   and math.isfinite(r.heading)]
        if compass:
            heading = wrap_angle(compass[-1].heading + math.radians(compass_offset_deg))
    t = max((r.t for r in records), default=0.0)
    loc = LandmarksLocalizer("landmarks", cfg, field_map)
    report = loc.estimate(obs, t, "track" if guess is not None else "global", guess,
                          heading=heading, heading_sigma=math.radians(compass_sigma_deg))
    if report.status is ReportStatus.POSE and not report.candidates and report.pose:
        report = Report(report.source, report.t, report.status, report.pose, report.cov,
                        report.constraint, report.quality, report.reason,
                        ((report.pose, math.exp(-0.5 * float(
                            report.quality.get("residual") or 0.0) ** 2)),))
    return report
