"""Compass and landmark figures: each reading against the true pose at its time.

Compass (``e = heading - true heading``): the disturbance near other robots is fitted first
when the log has ``nearest_robot_m``, by moments: ``E[(e - bias)^2] = sigma^2 + D^2
ramp(d)^2`` with ``ramp(d) = clip((R - d) / (R - d0), 0, 1)`` (``d`` the nearest robot's
distance, ``d0`` the nearest seen), ``D`` and ``R`` by least squares over a grid of ``R``.
``sigma`` and ``bias`` are then the trimmed moments of the readings beyond ``R`` (all of
them without ``nearest_robot_m``), iterated with a :data:`TRIM_SIGMA` gate; what the gate
drops is the disturbed share.

Landmarks: each observation is paired with the compatible map landmark (kind, and id,
colour and shape when both give one) whose predicted bearing and range from the true pose
fit best; the bearing and range errors then give ``bearing_sigma`` (ML), the range noise
in the localizer's form ``max(range_sigma_min_m, range_sigma_rel * r)`` and in the
simulator's ``range_sigma_m + range_sigma_frac * r`` (ML), and the false-detection rate
(observations with no compatible landmark within :data:`TRIM_SIGMA` of the fitted noise).
Uncertainties: block bootstrap over the readings in time order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from fusion.calibrate.figures import Curve, Figure, Histogram, Regime, block_bootstrap
from fusion.calibrate.logdata import LogData
from fusion.geometry import wrap_angle_array
from fusion.types import FieldMap, FloatArray
from localizers.robust import MAD_TO_SIGMA

__all__ = ["TRIM_SIGMA", "CompassFit", "LandmarksFit", "fit_compass", "fit_landmarks"]

TRIM_SIGMA = 4.0
"""Readings farther than this many sigmas from the model are disturbed or false."""

_MIN_READINGS = 20


@dataclass(frozen=True, slots=True, eq=False)
class CompassFit:
    """``sigma_deg``, ``bias_deg`` (``offset_deg = -bias_deg``), ``disturbed_share``, and,
    with ``nearest_robot_m``, ``disturbance_radius_m`` and ``disturbance_rms_deg``."""

    figures: tuple[Figure, ...]
    readings: int


@dataclass(frozen=True, slots=True, eq=False)
class LandmarksFit:
    """``bearing_sigma_deg``, ``range_sigma_rel``, ``range_sigma_min_m`` (the localizer's
    model), ``range_sigma_m``, ``range_sigma_frac`` (the simulator's) and
    ``false_rate``."""

    figures: tuple[Figure, ...]
    observations: int


def _trimmed(e: FloatArray) -> tuple[float, float, np.ndarray]:
    """Mean, standard deviation and inlier mask of ``e`` under iterated
    :data:`TRIM_SIGMA` gating, starting from the median and the MAD."""
    mu = float(np.median(e))
    sd = max(MAD_TO_SIGMA * float(np.median(np.abs(e - mu))), 1e-9)
    keep = np.ones(len(e), dtype=bool)
    for _ in range(10):
        new = np.abs(e - mu) <= TRIM_SIGMA * sd
        if new.sum() < 3:
            break
        mu = float(np.mean(e[new]))
        # the gate cuts the Gaussian's tails: its variance is corrected for them
        sd = max(float(np.std(e[new])) / _TRUNC, 1e-9)
        if np.array_equal(new, keep):
            break
        keep = new
    return mu, sd, keep


_TRUNC = math.sqrt(1.0 - 2.0 * TRIM_SIGMA * math.exp(-TRIM_SIGMA**2 / 2.0)
                   / math.sqrt(2.0 * math.pi) / math.erf(TRIM_SIGMA / math.sqrt(2.0)))
"""Standard deviation of a unit Gaussian truncated at +-TRIM_SIGMA."""


def _ramp(d: FloatArray, R: float, d0: float) -> FloatArray:
    return np.asarray(np.clip((R - d) / max(R - d0, 1e-6), 0.0, 1.0))


def _signature(e: FloatArray, d: FloatArray) -> tuple[float, float, float, float, float]:
    """``(bias, sigma, R, D, d0)`` of the disturbance model (module doc), radians, metres."""
    far = d >= np.median(d)
    b0, s0, _ = _trimmed(e[far])
    d0 = float(np.min(d))
    y = (e - b0) ** 2 - s0 * s0
    best = (math.inf, float(np.max(d)), 0.0)
    for R in np.arange(d0 + 0.1, float(np.max(d)) + 1e-9, 0.05):
        x = _ramp(d, float(R), d0) ** 2
        sxx = float(np.sum(x * x))
        if sxx <= 0.0:
            continue
        D2 = max(0.0, float(np.sum(x * y)) / sxx)
        cost = float(np.sum((y - D2 * x) ** 2))
        if cost < best[0]:
            best = (cost, float(R), math.sqrt(D2))
    _, R, D = best
    clean = d > R
    if clean.sum() < _MIN_READINGS:
        clean = far
    b, s, _ = _trimmed(e[clean])
    return b, s, R, D, d0


def fit_compass(data: LogData, *, reps: int = 100, seed: int = 0) -> CompassFit | None:
    """The compass figures of a log; None with fewer than 20 readings."""
    ok = np.isfinite(data.compass_truth)
    e = wrap_angle_array(data.compass_heading[ok] - data.compass_truth[ok])
    near = data.compass_nearest[ok]
    n = len(e)
    if n < _MIN_READINGS:
        return None
    deg = math.degrees
    has_near = np.isfinite(near)
    figures: list[Figure] = []
    if has_near.sum() >= _MIN_READINGS:
        d = np.where(has_near, near, np.inf)
        dn = np.where(np.isfinite(d), d, np.nanmax(near) + 1.0)

        def fit(i: np.ndarray) -> FloatArray:
            return np.array(_signature(e[i], dn[i])[:4])

        b, s, R, D, d0 = _signature(e, dn)
        sig = block_bootstrap(n, fit, reps=reps, seed=seed)
        clean = dn > R
        disturbed = float(np.mean(~clean))
        xs = np.linspace(d0, float(np.max(dn)), 100)
        curve = Curve(dn, np.degrees(np.abs(e - b)), xs,
                      np.degrees(np.sqrt(s * s + (D * _ramp(xs, R, d0)) ** 2)),
                      "nearest robot, m", "|heading error - bias|, deg (model: RMS)")
        within = "compass readings within {t} m of another robot"
        figures += [
            Figure("compass.disturbance_radius_m", R, float(sig[2]),
                   "moments of the squared error against a ramp, block bootstrap", n, (),
                   curve, bound=0.0, regime=Regime(dn, 1.0, False, within)),
            Figure("compass.disturbance_rms_deg", deg(D), deg(float(sig[3])),
                   "moments of the squared error against a ramp, block bootstrap", n, (),
                   curve, bound=0.0, regime=Regime(dn, 1.0, False, within, at=R)),
        ]
        sel = clean
        share_sigma = math.sqrt(max(disturbed * (1 - disturbed), 1e-12) / n)
    else:
        b, s, keep = _trimmed(e)

        def fit(i: np.ndarray) -> FloatArray:
            return np.array(_trimmed(e[i])[:2])

        sig = block_bootstrap(n, fit, reps=reps, seed=seed)
        disturbed = float(np.mean(~keep))
        share_sigma = math.sqrt(max(disturbed * (1 - disturbed), 1e-12) / n)
        sel = keep
    hist = Histogram(np.degrees(e[sel]), deg(s), deg(b), "deg")
    figures = [
        Figure("compass.sigma_deg", deg(s), deg(float(sig[1])),
               "trimmed moments, block bootstrap", int(sel.sum()),
               ("localizers", "", "sigma_deg"), hist, bound=0.0),
        # a bias is judged against the noise it sits in: 0 is a value like any other
        Figure("compass.bias_deg", deg(b), deg(float(sig[0])),
               "trimmed moments, block bootstrap", int(sel.sum()), (), hist, scale=deg(s)),
        Figure("compass.offset_deg", -deg(b), deg(float(sig[0])),
               "minus the bias", int(sel.sum()), ("localizers", "", "offset_deg"), hist,
               scale=deg(s)),
        Figure("compass.disturbed_share", disturbed, share_sigma,
               "share beyond the disturbance radius or the gate, binomial", n, (), None,
               bound=0.0, scale=1.0),
        *figures,
    ]
    return CompassFit(tuple(figures), n)


# --------------------------------------------------------------------------- landmarks


def _associate(data: LogData, field_map: FieldMap) -> tuple[FloatArray, FloatArray, FloatArray,
                                                            np.ndarray]:
    """Bearing error, range error, true range of the best compatible landmark of each
    observation (NaN when none is compatible) and whether one is."""
    lm = data.landmarks
    n = len(lm.t)
    marks = field_map.landmarks
    if n == 0 or not marks:
        nan = np.full(n, np.nan)
        return nan, nan, nan, np.zeros(n, dtype=bool)
    pos = np.asarray([m.position for m in marks], dtype=np.float64)
    compat = np.ones((n, len(marks)), dtype=bool)
    for attr in ("kind", "id", "color", "shape"):
        obs = np.asarray(getattr(lm, attr), dtype=object)
        ref = np.asarray([getattr(m, attr) or "" for m in marks], dtype=object)
        given = (obs != "")[:, None] & (ref != "")[None, :]
        compat &= ~given | (obs[:, None] == ref[None, :])
        if attr == "kind":
            compat &= obs[:, None] == ref[None, :]
    P = data.landmark_truth
    dx = pos[None, :, 0] - P[:, 0, None]
    dy = pos[None, :, 1] - P[:, 1, None]
    r_pred = np.hypot(dx, dy)
    eb = wrap_angle_array(lm.bearing[:, None] - (np.arctan2(dy, dx) - P[:, 2, None]))
    er = lm.range[:, None] - r_pred
    # a first pairing by a generous model: 5 deg, 20 % of the range
    cost = (eb / math.radians(5.0)) ** 2 + np.where(
        np.isfinite(er), (er / (0.2 * r_pred + 0.05)) ** 2, 0.0)
    cost = np.where(compat & np.isfinite(cost), cost, np.inf)
    j = np.argmin(cost, axis=1)
    rows = np.arange(n)
    has = np.isfinite(cost[rows, j])
    return (np.where(has, eb[rows, j], np.nan), np.where(has, er[rows, j], np.nan),
            np.where(has, r_pred[rows, j], np.nan), has)


def _range_ml(er: FloatArray, r: FloatArray, form: str) -> FloatArray:
    """ML of the range noise: ``form`` "max" -> ``(min_m, rel)``, "sum" -> ``(a, b)``."""
    def nll(x: FloatArray) -> float:
        p, q = np.exp(x)
        s = np.maximum(p, q * r) if form == "max" else p + q * r
        return float(np.sum(np.log(s) + 0.5 * (er / s) ** 2))
    s0 = float(np.sqrt(np.mean(er**2)))
    rm = float(np.mean(r))
    start = np.log([max(s0 / 2, 1e-4), max(s0 / rm / 2, 1e-4)])
    res = minimize(nll, start, method="Nelder-Mead",
                   options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 800})
    return np.asarray(np.exp(res.x), dtype=np.float64)


def _sum_nll(er: FloatArray, r: FloatArray, a: float, b: float) -> float:
    sd = a + b * r
    return float(np.sum(np.log(sd) + 0.5 * (er / sd) ** 2))


def _profile_sigma(er: FloatArray, r: FloatArray, a: float, b: float) -> tuple[float, float]:
    """Half-widths of the profile-likelihood intervals (``-log L`` within 0.5 of its least)
    of ``a`` and ``b`` of the form ``a + b r``: a bootstrap understates the uncertainty of
    an estimate on its bound (``a`` = 0 when few readings are near)."""
    best = _sum_nll(er, r, a, b)
    out = []
    for which, value in (("a", a), ("b", b)):
        scale = max(value, 0.02 if which == "a" else 0.02 * b + 1e-3)
        widest = 0.0
        for x in value + scale * np.linspace(-3.0, 3.0, 61):
            if x <= 1e-9:
                continue
            if which == "a":
                res = minimize_scalar(lambda q, x=x: _sum_nll(er, r, x, q),
                                      bounds=(1e-6, 10 * b + 1.0), method="bounded")
            else:
                res = minimize_scalar(lambda q, x=x: _sum_nll(er, r, q, x),
                                      bounds=(1e-9, 10 * a + 1.0), method="bounded")
            if float(res.fun) - best <= 0.5:
                widest = max(widest, abs(x - value))
        out.append(widest)
    return out[0], out[1]


def _landmark_figures(eb: FloatArray, er: FloatArray, r: FloatArray, has: np.ndarray
                      ) -> tuple[FloatArray, np.ndarray, np.ndarray]:
    """``[bearing_sigma, min_m, rel, a, b, false_rate]`` and the bearing and range inlier
    masks."""
    out = np.full(6, np.nan)
    ok_b = has & np.isfinite(eb)
    if ok_b.sum() < 5:
        return out, ok_b, ok_b
    sb = max(MAD_TO_SIGMA * float(np.median(np.abs(eb[ok_b]))), 1e-6)
    for _ in range(10):
        inl = ok_b & (np.abs(np.nan_to_num(eb, nan=np.inf)) <= TRIM_SIGMA * sb)
        sb = max(math.sqrt(float(np.mean(eb[inl] ** 2))) / _TRUNC, 1e-6)
    out[0] = sb
    ok_r = inl & np.isfinite(er)
    rin = ok_r
    if ok_r.sum() >= 5:
        sr = (MAD_TO_SIGMA * float(np.median(np.abs(er[ok_r])))
              / max(float(np.median(r[ok_r])), 1e-3))
        sig_r = np.maximum(sr * r, 1e-3)
        for _ in range(5):
            rin = ok_r & (np.abs(np.nan_to_num(er, nan=np.inf)) <= TRIM_SIGMA * sig_r)
            mn, rel = _range_ml(er[rin], r[rin], "max")
            sig_r = np.maximum(mn, rel * np.nan_to_num(r)) * _TRUNC
        a, b = _range_ml(er[rin], r[rin], "sum")
        out[1:5] = (mn / _TRUNC, rel / _TRUNC, a / _TRUNC, b / _TRUNC)
        inl = inl & (rin | ~np.isfinite(er))
    out[5] = 1.0 - float(np.mean(inl))
    return out, inl, rin


def fit_landmarks(data: LogData, field_map: FieldMap, *, reps: int = 50, seed: int = 0
                  ) -> LandmarksFit | None:
    """The landmark figures of a log; None with fewer than 20 observations."""
    ok = np.all(np.isfinite(data.landmark_truth), axis=1) if len(data.landmark_truth) \
        else np.zeros(0, dtype=bool)
    if ok.sum() < _MIN_READINGS:
        return None
    eb, er, r, has = _associate(data, field_map)
    eb, er, r, has = eb[ok], er[ok], r[ok], has[ok]
    n = len(eb)
    est, inl, rin = _landmark_figures(eb, er, r, has)
    if not np.isfinite(est[0]):
        return None
    sig = block_bootstrap(n, lambda i: _landmark_figures(eb[i], er[i], r[i], has[i])[0],
                          reps=reps, seed=seed)
    if np.isfinite(est[3]):
        pa, pb = _profile_sigma(er[rin], r[rin], max(float(est[3]), 1e-9), float(est[4]))
        sig[3], sig[4] = max(float(sig[3]), pa), max(float(sig[4]), pb)
    deg = math.degrees
    hb = Histogram(np.degrees(eb[inl]), deg(est[0]), 0.0, "deg")
    method = "ML after a 4-sigma gate, block bootstrap"
    sum_method = "ML after a 4-sigma gate, block bootstrap or profile likelihood"
    figs = [Figure("landmarks.bearing_sigma_deg", deg(est[0]), deg(float(sig[0])), method,
                   int(inl.sum()), ("localizers", "", "bearing_sigma_deg"), hb, bound=0.0)]
    if np.isfinite(est[1]):
        z = er[rin] / np.maximum(est[1], est[2] * r[rin])
        hr = Histogram(z, 1.0)
        zs = er[rin] / (est[3] + est[4] * r[rin])
        hs = Histogram(zs, 1.0)
        nr = int(rin.sum())
        rr = r[rin]
        # each term of a range model rests on the observations where it is the larger one
        near, far = "landmark observations nearer than {t} m", \
            "landmark observations farther than {t} m"
        figs += [
            Figure("landmarks.range_sigma_rel", float(est[2]), float(sig[2]), method, nr,
                   ("localizers", "", "range_sigma_rel"), hr, bound=0.0,
                   regime=Regime(rr, float(est[1]), True, far)),
            Figure("landmarks.range_sigma_min_m", float(est[1]), float(sig[1]), method, nr,
                   ("localizers", "", "range_sigma_min_m"), hr, bound=0.0,
                   regime=Regime(rr, float(est[2]), False, near)),
            Figure("landmarks.range_sigma_m", float(est[3]), float(sig[3]), sum_method, nr, (),
                   hs, bound=0.0, regime=Regime(rr, float(est[4]), False, near)),
            Figure("landmarks.range_sigma_frac", float(est[4]), float(sig[4]), sum_method, nr,
                   (), hs, bound=0.0, regime=Regime(rr, float(est[3]), True, far)),
        ]
    figs.append(Figure("landmarks.false_rate", float(est[5]), float(sig[5]),
                       "share outside the 4-sigma gate or with no compatible landmark, "
                       "block bootstrap", n, (), None, bound=0.0, scale=1.0))
    return LandmarksFit(tuple(figs), n)
