"""The pose from associated landmark observations: Gauss-Newton least squares.

The pose comes from >= 2 range-bearing or >= 3 bearing-only observations (or, with a
known heading, >= 1 range-bearing or >= 2 bearing-only) by Gauss-Newton least squares;
its covariance is ``(J^T W J)^-1`` at the solution. One assignment (track mode, and
:func:`solve` / :func:`triangulate`) is solved with scalar arithmetic (3x3 normal
equations by Cholesky, covariance in closed form): a handful of observations is too
few for numpy's overhead per call to pay off; the batched solver of global mode gives the
same pose and covariance (to rounding) and serves solves with more than 32 observations.
Degenerate geometry (landmarks at one place; collinear landmarks with the robot on their
line; the robot on the circle through three bearing-only landmarks, the *danger circle*)
is detected from the geometric dilution and reported as unobservable (status ``NONE`` and
a reason), never as a NaN pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import wrap_angle, wrap_angle_array
from fusion.types import FloatArray
from localizers.landmarks.config import GDOP_SINGULAR, LandmarksConfig

__all__ = ["Fix", "solve", "triangulate"]

_THETA_GRID = np.linspace(-math.pi, math.pi, 72, endpoint=False)
_Q_FLOOR = 1e-12
_STEP_TOL = 1e-5  # Gauss-Newton stops when a step is below 10 um and 10 urad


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
    :data:`~localizers.landmarks.config.GDOP_SINGULAR` where the information matrix is singular.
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
        Geometric dilution of the position (see :func:`solve`);
        :data:`~localizers.landmarks.config.GDOP_SINGULAR` when singular.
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
    """Initialize and solve H assignments; returns the batch, covs, regular mask, gdops.

    Values no map can produce (ranges near the float limit) overflow to inf or NaN here;
    the callers check every result's finiteness, as the one-assignment path does."""
    k = int(obs.has_range.sum())
    with np.errstate(over="ignore", invalid="ignore"):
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
