"""Odometry: the four alphas, and the systematic scale and drift, from the increments.

Each cycle's measured increment ``m = base(k-1)_T_base(k)`` (from the two cumulative
odometry poses) is compared with the true one ``u`` (from the two true poses). The
systematic part is the model of the simulator and of the odometry self-calibration
(docs/calibration.md):

- ``m_xy = trans_scale * u_xy`` (weighted least squares, the variance growing with the
  distance ``d = |u_xy|``);
- ``m_theta = rot_scale * u_theta + drift_per_m * u_x`` (weighted least squares with the
  variance ``rot_sigma^2 |u_theta| + rot_sigma_per_m^2 d``, both fitted by maximum
  likelihood and iterated).

What is left are the random errors, which two models describe: the simulator's diffusion
(``trans_sigma``, ``lateral_sigma`` in m per sqrt(m), ``rot_sigma`` in rad per sqrt(rad),
``rot_sigma_per_m`` in rad per sqrt(m); closed-form or 2-parameter maximum likelihood), and
the engine's four-alpha model (:mod:`localizers.motion`). The engine applies that model
cycle by cycle and lets the covariance grow between fixes, so the alphas are fitted to the
error of odometry over *windows* of :data:`WINDOW_S` (non-overlapping, every cycle of it
usable): the window's covariance is ``sum_k a_k sum_i J_i B_k(m_i) J_i^T``, still linear
in the alphas (``J_i`` carries cycle ``i``'s error to the window's end, in the window's
start frame), fitted by maximum likelihood (a bounded Newton method on the log alphas
with the analytic gradient; the uncertainty from the Fisher information). Fitted cycle by
cycle instead, a variance that grows with the motion (as the simulator's and a real
robot's) would give alphas tens of times too large for turns: each cycle's tiny rotation
has a variance far above ``a1 rot^2``. Cycles
where the robot was pushed (an ``event``, a ``crash`` flag) and residuals beyond
:data:`TRIM_SIGMA` of the model (an unflagged crash) are left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from fusion.calibrate.figures import Figure, Histogram, block_bootstrap
from fusion.calibrate.logdata import LogData, relative_many
from fusion.geometry import wrap_angle_array
from fusion.systematic import MIN_MOTION, TRIM_SIGMA, fit_systematic
from fusion.types import FloatArray
from localizers.motion import ARC_TRANS_M

__all__ = ["TRIM_SIGMA", "WINDOW_S", "OdometryFit", "alpha_basis", "fit_alphas", "fit_odometry",
           "window_basis"]

WINDOW_S = 0.5
"""Length of the windows the alphas are fitted on, seconds (about the time between fixes
that matters: a few cycles to a second)."""

_FLOOR = 1e-10
"""Added to each increment covariance's diagonal (m^2, rad^2): the four-alpha model gives no
lateral variance to a turn in place, and the log's rounding is not zero."""


@dataclass(frozen=True, slots=True, eq=False)
class OdometryFit:
    """The odometry figures: ``alphas`` (a1..a4, covering the systematic error as the
    odometry localizer does not correct it), ``random_alphas`` (a1..a4 of the residuals
    once the systematic part is taken out: for ``systematic`` once it is wired),
    ``systematic`` (trans_scale, rot_scale, drift_per_m) and ``diffusion`` (the
    simulator's trans_sigma, lateral_sigma, rot_sigma, rot_sigma_per_m)."""

    alphas: tuple[Figure, ...]
    random_alphas: tuple[Figure, ...]
    systematic: tuple[Figure, ...]
    diffusion: tuple[Figure, ...]
    samples: int
    outliers: int

    def figures(self) -> tuple[Figure, ...]:
        return (*self.alphas, *self.random_alphas, *self.systematic, *self.diffusion)


def alpha_basis(m: FloatArray) -> FloatArray:
    """``B (N, 4, 3, 3)``: the four-alpha covariance of each increment ``m (N, 3)`` is
    ``sum_k a_k B[:, k]`` (:func:`localizers.motion.increment_cov`, vectorized)."""
    dx, dy, dth = m[:, 0], m[:, 1], m[:, 2]
    trans = np.hypot(dx, dy)
    rot1 = np.arctan2(dy, dx)
    back = dx < 0.0
    rot1 = np.where(back, wrap_angle_array(rot1 + np.pi), rot1)
    trans = np.where(back, -trans, trans)
    still = np.abs(trans) < 1e-9
    rot1 = np.where(still, 0.0, rot1)
    trans = np.where(still, 0.0, trans)
    rot2 = wrap_angle_array(dth - rot1)
    # the noise's rotations (localizers.motion.noise_rotations): half the turn each below
    # ARC_TRANS_M
    short = np.abs(trans) < ARC_TRANS_M
    half = 0.5 * wrap_angle_array(rot1 + rot2)
    rot1, rot2 = np.where(short, half, rot1), np.where(short, half, rot2)
    c, s = np.cos(rot1), np.sin(rot1)
    n = len(m)
    v = np.zeros((n, 3, 3))  # columns: d/drot1, d/dtrans, d/drot2
    v[:, 0, 0], v[:, 1, 0], v[:, 2, 0] = -trans * s, trans * c, 1.0
    v[:, 0, 1], v[:, 1, 1] = c, s
    v[:, 2, 2] = 1.0
    tt = trans * trans
    r1, r2 = rot1 * rot1, rot2 * rot2
    zero = np.zeros(n)
    diag = np.stack([
        np.column_stack([r1, zero, r2]),       # a1
        np.column_stack([tt, zero, tt]),       # a2
        np.column_stack([zero, tt, zero]),     # a3
        np.column_stack([zero, r1 + r2, zero]),  # a4
    ], axis=1)  # (N, 4, 3)
    vd = v[:, None, :, :] * diag[:, :, None, :]  # (N, 4, 3, 3): V diag(M_k)
    return np.asarray(vd @ np.swapaxes(v, 1, 2)[:, None, :, :])


def window_basis(m: FloatArray) -> FloatArray:
    """``B (W, 4, 3, 3)`` for ``W`` windows of ``L`` cycles, ``m (W, L, 3)`` the cycles'
    measured increments: the end pose's covariance in the window's start frame is
    ``sum_k a_k B[:, k]`` (first-order propagation of each cycle's four-alpha noise)."""
    nw, nl, _ = m.shape
    poses = np.zeros((nw, nl + 1, 3))
    for i in range(nl):
        p = poses[:, i]
        c, s_ = np.cos(p[:, 2]), np.sin(p[:, 2])
        poses[:, i + 1, 0] = p[:, 0] + c * m[:, i, 0] - s_ * m[:, i, 1]
        poses[:, i + 1, 1] = p[:, 1] + s_ * m[:, i, 0] + c * m[:, i, 1]
        poses[:, i + 1, 2] = p[:, 2] + m[:, i, 2]
    end = poses[:, nl]
    total = np.zeros((nw, 4, 3, 3))
    for i in range(nl):
        before, after = poses[:, i], poses[:, i + 1]
        c, s_ = np.cos(before[:, 2]), np.sin(before[:, 2])
        J = np.zeros((nw, 3, 3))
        J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1] = c, -s_, s_, c
        J[:, 0, 2] = -(end[:, 1] - after[:, 1])
        J[:, 1, 2] = end[:, 0] - after[:, 0]
        J[:, 2, 2] = 1.0
        Bi = alpha_basis(m[:, i])
        total += J[:, None] @ Bi @ np.swapaxes(J, 1, 2)[:, None]
    return total


def _nll(log_a: FloatArray, B: FloatArray, e: FloatArray) -> tuple[float, FloatArray]:
    a = np.exp(log_a)
    n = len(B)
    Bf = B.reshape(n, 4, 9)
    S = np.tensordot(Bf, a, axes=([1], [0])).reshape(n, 3, 3) + _FLOOR * np.eye(3)
    Si = np.linalg.inv(S)
    _, logdet = np.linalg.slogdet(S)
    w = (Si @ e[:, :, None])[:, :, 0]
    nll = 0.5 * float(np.sum(logdet + np.sum(e * w, axis=1)))
    # d nll / d a_k = 0.5 (sum tr(Si B_k) - w^T B_k w), B_k symmetric
    ww = (w[:, :, None] * w[:, None, :]).reshape(n, 9)
    g = np.sum(Bf * (Si.reshape(n, 1, 9) - ww[:, None, :]), axis=(0, 2))
    return nll, 0.5 * g * a


def fit_alphas(B: FloatArray, e: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Maximum-likelihood alphas for errors ``e (N, 3)`` whose covariances are
    ``sum_k a_k B[:, k]`` (``B (N, 4, 3, 3)``: :func:`alpha_basis` of single increments,
    :func:`window_basis` of windows).

    Returns
    -------
    alphas, sigmas : ndarray (4,)
        The estimates and their standard uncertainties (inverse Fisher information).
    """
    start = np.log(np.array([0.01, 0.0005, 0.01, 0.0001]))
    res = minimize(_nll, start, args=(B, e), jac=True, method="TNC",
                   bounds=[(-30.0, 3.0)] * 4)
    a = np.exp(res.x)
    n = len(B)
    S = np.tensordot(B.reshape(n, 4, 9), a, axes=([1], [0])).reshape(n, 3, 3) + _FLOOR * np.eye(3)
    SiB = np.linalg.inv(S)[:, None, :, :] @ B  # (N, 4, 3, 3)
    X = SiB.reshape(n, 4, 9)
    XT = np.swapaxes(SiB, 2, 3).reshape(n, 4, 9)
    fisher = 0.5 * np.tensordot(X, XT, axes=([0, 2], [0, 2]))
    cov = np.linalg.pinv(fisher)
    return a, np.sqrt(np.maximum(np.diag(cov), 0.0))


def _window_error(m: FloatArray, u: FloatArray) -> FloatArray:
    """Measured minus true end pose of each window, in its start frame: ``m, u (W, L, 3)``
    increments -> ``(W, 3)``, heading wrapped."""
    def end(inc: FloatArray) -> FloatArray:
        p = np.zeros((inc.shape[0], 3))
        for i in range(inc.shape[1]):
            c, s_ = np.cos(p[:, 2]), np.sin(p[:, 2])
            p = np.column_stack([p[:, 0] + c * inc[:, i, 0] - s_ * inc[:, i, 1],
                                 p[:, 1] + s_ * inc[:, i, 0] + c * inc[:, i, 1],
                                 p[:, 2] + inc[:, i, 2]])
        return p
    e = end(m) - end(u)
    e[:, 2] = wrap_angle_array(e[:, 2])
    return e


def fit_odometry(data: LogData, *, window_s: float = WINDOW_S, reps: int = 50, seed: int = 0
                 ) -> OdometryFit | None:
    """Every odometry figure of a log; None when it has too few usable increments or
    windows (the alphas need 10)."""
    ok_pair = (np.all(np.isfinite(data.truth[:-1]), axis=1)
               & np.all(np.isfinite(data.truth[1:]), axis=1)
               & ~data.displaced[1:] & ~data.displaced[:-1])
    m = relative_many(data.odometry[:-1], data.odometry[1:])[ok_pair]
    u = relative_many(data.truth[:-1], data.truth[1:])[ok_pair]
    moving = (np.hypot(m[:, 0], m[:, 1]) > MIN_MOTION) | (np.abs(m[:, 2]) > MIN_MOTION)
    m, u = m[moving], u[moving]
    if len(m) < 20:
        return None
    sysfit = fit_systematic(m, u)
    if not np.all(np.isfinite(sysfit)):
        return None
    k, rs, drift, st, sl, sr, srm = sysfit.tolist()
    d = np.hypot(u[:, 0], u[:, 1])
    pred = np.column_stack([k * u[:, 0], k * u[:, 1], rs * u[:, 2] + drift * u[:, 0]])
    e_cyc = m - pred
    e_cyc[:, 2] = wrap_angle_array(e_cyc[:, 2])
    z = np.column_stack([e_cyc[:, 0] / np.sqrt(st * st * d + 1e-12),
                         e_cyc[:, 1] / np.sqrt(sl * sl * d + 1e-12),
                         e_cyc[:, 2] / np.sqrt(sr * sr * np.abs(u[:, 2]) + srm * srm * d
                                                + 1e-12)])
    inl = np.all(np.abs(z) < TRIM_SIGMA, axis=1)
    n_in = int(inl.sum())
    # windows of consecutive usable cycles, none of them an outlier
    dt = float(np.median(np.diff(data.cycle_t))) if len(data.cycle_t) > 1 else 1.0
    length = max(1, round(window_s / dt)) if dt > 0 else 1
    good = np.zeros(len(ok_pair), dtype=bool)
    pos = np.flatnonzero(ok_pair)[moving]
    good[pos[inl]] = True
    still = ok_pair & ~good
    still[pos] = False  # a usable cycle that does not move: no error, fine in a window
    usable = good | still
    nw = len(usable) // length
    win_ok = usable[: nw * length].reshape(nw, length).all(axis=1) \
        & good[: nw * length].reshape(nw, length).any(axis=1)
    starts = np.flatnonzero(win_ok) * length
    cyc = starts[:, None] + np.arange(length)[None, :]
    m_all = relative_many(data.odometry[:-1], data.odometry[1:])
    u_all = relative_many(data.truth[:-1], data.truth[1:])
    mw = m_all[cyc]
    Bw = window_basis(mw)
    uw = u_all[cyc]
    pw = np.stack([k * uw[..., 0], k * uw[..., 1], rs * uw[..., 2] + drift * uw[..., 0]],
                  axis=-1)
    e_raw = _window_error(mw, uw)
    e_rand = _window_error(mw, pw)
    if len(starts) < 10:
        return None
    a_raw, s_raw = fit_alphas(Bw, e_raw)
    a_rnd, s_rnd = fit_alphas(Bw, e_rand)
    n_win = len(starts)
    idx_in = np.flatnonzero(inl)
    sys_sig = block_bootstrap(len(idx_in), lambda i: fit_systematic(m[idx_in[i]], u[idx_in[i]]),
                              reps=reps, seed=seed)
    names = ("a1", "a2", "a3", "a4")

    def alpha_plot(a: FloatArray, e: FloatArray) -> Histogram:
        S = np.tensordot(Bw.reshape(len(Bw), 4, 9), a, axes=([1], [0])).reshape(-1, 3, 3) \
            + _FLOOR * np.eye(3)
        # whitened window errors: all three rows against N(0, 1)
        L = np.linalg.cholesky(S)
        return Histogram(np.linalg.solve(L, e[:, :, None])[:, :, 0].ravel(), 1.0)

    how = f"ML on {length}-cycle windows, Fisher"
    p_raw = alpha_plot(a_raw, e_raw)
    p_rnd = alpha_plot(a_rnd, e_rand)
    alphas = tuple(Figure(f"odometry.{nm}", float(a_raw[i]), float(s_raw[i]),
                          how, n_win, ("odometry", nm), p_raw, bound=0.0)
                   for i, nm in enumerate(names))
    random_alphas = tuple(Figure(f"odometry.random.{nm}", float(a_rnd[i]), float(s_rnd[i]),
                                 how, n_win, (), p_rnd, bound=0.0)
                          for i, nm in enumerate(names))
    zi = z[inl]
    sys_plots = (Histogram(zi[:, 0], 1.0), Histogram(zi[:, 2], 1.0), Histogram(zi[:, 2], 1.0))
    # the scales are ratios (judged against 1, their value); a drift of 0 is a value like
    # any other, judged against the random heading error over a metre
    systematic = tuple(
        Figure(f"odometry.systematic.{nm}", float(v), float(sys_sig[i]),
               "weighted least squares, block bootstrap", n_in,
               ("odometry", "systematic", nm), sys_plots[i], scale=scale)
        for i, (nm, v, scale) in enumerate((("trans_scale", k, None), ("rot_scale", rs, None),
                                            ("drift_per_m", drift, srm))))
    diff_plots = (Histogram(zi[:, 0], 1.0), Histogram(zi[:, 1], 1.0),
                  Histogram(zi[:, 2], 1.0), Histogram(zi[:, 2], 1.0))
    diffusion = tuple(
        Figure(f"odometry.diffusion.{nm}", float(v), float(sys_sig[3 + i]),
               "ML, block bootstrap", n_in, (), diff_plots[i], bound=0.0)
        for i, (nm, v) in enumerate((("trans_sigma", st), ("lateral_sigma", sl),
                                     ("rot_sigma", sr), ("rot_sigma_per_m", srm))))
    return OdometryFit(alphas, random_alphas, systematic, diffusion, n_in, len(m) - n_in)
