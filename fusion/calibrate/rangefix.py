"""The range localizers' fixes (kind ``hough``) against the true pose.

Each of up to ``max_frames`` cycles with range points (evenly spread over the log) is given
to the localizer in track mode with the true pose as its prior (covariance
:data:`PRIOR_SIGMAS`), and its fix is compared with the truth: the full error for a pose,
the constraint's residual ``z - H truth`` for a partial fix. The likelihood of those errors
under the covariances the localizer reports is a mixture of the Gaussian and a broad
uniform density (outliers: a wrong match; the outlier rate is its weight, found by EM).

The configuration keys that shape the reported covariance (:data:`KEYS`: the shared range
scale error ``range_sigma_rel``, each matched map line's ``map_sigma_m`` and
``map_sigma_deg``, and the point refinement's ``refine_sigma_m`` where the robot file sets
one) are set by maximum likelihood: coordinate descent over a grid of values per key, the
localizer re-run for each, then a parabola through the best grid point and its neighbours
for the estimate and, from its curvature, the uncertainty (the observed information).

The error is also described as a function of the scene: for the inlier full fixes,
``log var = c0 + c1 log(range) + c2 log(lines)`` for the position (per axis) and the
heading, by maximum likelihood (a gamma GLM with a log link), ``range`` being the mean
distance of the cycle's points and ``lines`` the matched lines.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize

from fusion.calibrate.figures import Curve, Figure, Histogram, block_bootstrap
from fusion.calibrate.logdata import RangeCycle
from fusion.geometry import wrap_angle_array
from fusion.replay import OdometryTrack
from fusion.types import Estimate, FieldMap, FloatArray, Pose, RangePointsRecord, ReportStatus
from localizers.base import LocalizerInput
from localizers.hough import HoughBackend, HoughConfig, HoughLocalizer

__all__ = ["GRIDS", "KEYS", "PRIOR_SIGMAS", "RangeFit", "fit_range_localizer"]

PRIOR_SIGMAS = (0.10, 0.10, math.radians(3.0))
"""Standard deviations of the prior given with the true pose (m, m, rad): what tracking
typically has between fixes."""

GRIDS: Mapping[str, tuple[float, ...]] = {
    "range_sigma_rel": (0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12),
    "map_sigma_m": (0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12),
    "map_sigma_deg": (0.0, 0.25, 0.5, 1.0, 2.0, 4.0),
    "refine_sigma_m": (0.03, 0.06, 0.1, 0.19, 0.3, 0.5, 0.8),
}
"""The values each key is tried at."""

KEYS = ("range_sigma_rel", "map_sigma_m", "map_sigma_deg")
"""The keys fitted for every range localizer; ``refine_sigma_m`` too when the robot file
sets one with ``refine``."""

_EYE = np.eye(3)
_ANGULAR = np.array([False, False, True])
_OUTLIER_DENSITY_M = 1.0 / 4.0
_OUTLIER_DENSITY_RAD = 1.0 / (2.0 * math.pi)


@dataclass(frozen=True, slots=True, eq=False)
class _Run:
    """The fixes of one configuration: per fix its whitened residual rows, log density,
    status, mean range, matched lines, and (full fixes) the error and covariance."""

    loglik: float
    outlier_rate: float
    post_outlier: FloatArray
    whitened: FloatArray
    log_density: FloatArray
    full: np.ndarray
    mean_range: FloatArray
    lines: FloatArray
    error: FloatArray
    frames: int
    fixes: int


@dataclass(frozen=True, slots=True, eq=False)
class RangeFit:
    """The figures of one range localizer (``name``)."""

    name: str
    figures: tuple[Figure, ...]
    frames: int
    fixes: int


class _Runner:
    """Runs one localizer over the chosen frames for any values of :data:`KEYS`."""

    def __init__(self, name: str, config: HoughConfig, field_map: FieldMap,
                 frames: Sequence[RangeCycle]) -> None:
        self.name, self.config, self.field_map, self.frames = name, config, field_map, frames
        self.cache: dict[tuple[tuple[str, float], ...], _Run] = {}
        cov = np.diag(np.square(PRIOR_SIGMAS))
        self.inputs: list[LocalizerInput] = []
        self.ranges: list[float] = []
        for fr in frames:
            track = OdometryTrack()
            if fr.previous is not None:
                track.advance(fr.previous)
            track.advance(fr.cycle.odometry)
            prior = Estimate(fr.cycle.t, Pose.from_array(fr.truth), cov)
            self.inputs.append(LocalizerInput(fr.cycle, prior, "track", track.motion_to_now))
            pts = [r.points for r in fr.cycle.records if isinstance(r, RangePointsRecord)]
            rr = np.hypot(*np.vstack(pts).T) if pts else np.zeros(0)
            rr = rr[rr <= config.max_range_m]
            self.ranges.append(float(np.mean(rr)) if len(rr) else math.nan)

    def refines(self) -> bool:
        """Whether ``refine: auto`` refines after these frames: the localizer run with its
        learned noise, as the robot runs it."""
        loc = HoughLocalizer(self.name, self.config, self.field_map)
        for inp in self.inputs:
            loc.update(inp)
        return loc.refining()

    def run(self, values: Mapping[str, float]) -> _Run:
        key = tuple(sorted(values.items()))
        if key in self.cache:
            return self.cache[key]
        # the figures of the fixed model: with range_noise "learned" (the localizer's
        # default) the written figures are the prior the data then refine
        cfg = self.config.model_copy(update={**values, "range_noise": "fixed"})
        loc = HoughBackend.create(self.name, cfg, self.field_map)
        white: list[FloatArray] = []
        logn: list[float] = []
        logu: list[float] = []
        full: list[bool] = []
        rng: list[float] = []
        lines: list[float] = []
        err: list[FloatArray] = []
        for fr, inp, mr in zip(self.frames, self.inputs, self.ranges, strict=True):
            rep = loc.update(inp)
            if rep.constraint is not None:
                H, z, R, angular = (rep.constraint.H, rep.constraint.z, rep.constraint.R,
                                    rep.constraint.angular)
            elif rep.status is ReportStatus.POSE and rep.pose is not None \
                    and rep.cov is not None:  # a refined fix: the pose and its covariance
                H, z, R, angular = _EYE, rep.pose.to_array(), rep.cov, _ANGULAR
            else:
                continue
            r = z - H @ fr.truth
            r = np.where(angular, wrap_angle_array(r), r)
            S = 0.5 * (R + R.T)
            try:
                L = np.linalg.cholesky(S)
            except np.linalg.LinAlgError:
                continue
            w = np.linalg.solve(L, r)
            k = len(r)
            logn.append(float(-0.5 * w @ w - np.sum(np.log(np.diag(L)))
                              - 0.5 * k * math.log(2 * math.pi)))
            logu.append(float(np.sum(np.where(angular, math.log(_OUTLIER_DENSITY_RAD),
                                              math.log(_OUTLIER_DENSITY_M)))))
            white.append(w)
            is_full = rep.status is ReportStatus.POSE and k == 3
            full.append(is_full)
            rng.append(mr)
            matched = rep.evidence.matched if rep.evidence is not None else 0
            lines.append(float(matched) if matched else math.nan)
            err.append(r if is_full else np.full(3, np.nan))
        ln, lu = np.asarray(logn), np.asarray(logu)
        eps = 0.05
        post = np.zeros(len(ln))
        for _ in range(50):
            a = np.log1p(-eps) + ln
            b = math.log(eps) + lu
            m = np.maximum(a, b)
            post = np.exp(b - m) / (np.exp(a - m) + np.exp(b - m))
            new = float(np.clip(np.mean(post), 1e-4, 0.5)) if len(post) else eps
            if abs(new - eps) < 1e-6:
                eps = new
                break
            eps = new
        a = np.log1p(-eps) + ln
        b = math.log(eps) + lu
        loglik = float(np.sum(np.logaddexp(a, b)))
        out = _Run(loglik, eps, post, np.concatenate(white) if white else np.zeros(0),
                   ln, np.asarray(full, dtype=bool), np.asarray(rng), np.asarray(lines),
                   np.asarray(err).reshape(-1, 3), len(self.frames), len(ln))
        self.cache[key] = out
        return out


def _parabola(xs: Sequence[float], ys: Sequence[float], i: int) -> tuple[float, float, bool]:
    """Vertex and curvature-based sigma of ``-loglik`` around grid point ``i``; the flag
    says the best value is at the grid's edge (sigma is then the step to its neighbour)."""
    if i == 0 or i == len(xs) - 1:
        j = 1 if i == 0 else len(xs) - 2
        return xs[i], abs(xs[j] - xs[i]), True
    x0, x1, x2 = xs[i - 1], xs[i], xs[i + 1]
    y0, y1, y2 = ys[i - 1], ys[i], ys[i + 1]
    d1 = (y1 - y0) / (x1 - x0)
    d2 = (y2 - y1) / (x2 - x1)
    curv = 2.0 * (d2 - d1) / (x2 - x0)
    if curv <= 0.0:
        return x1, max(x2 - x1, x1 - x0), False
    den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    vertex = x1 - 0.5 * ((x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)) / den
    return float(np.clip(vertex, x0, x2)), 1.0 / math.sqrt(curv), False


def _glm(s: FloatArray, X: FloatArray, dof: int) -> FloatArray:
    """ML of ``log var = X c`` for squared errors ``s`` summed over ``dof`` rows each."""
    def f(c: FloatArray) -> tuple[float, FloatArray]:
        eta = X @ c
        q = s * np.exp(-eta)
        return float(np.sum(0.5 * dof * eta + 0.5 * q)), X.T @ (0.5 * dof - 0.5 * q)
    start = np.zeros(X.shape[1])
    start[0] = math.log(max(float(np.mean(s)) / dof, 1e-12))
    return np.asarray(minimize(f, start, jac=True, method="BFGS").x)


def fit_range_localizer(name: str, config: HoughConfig, field_map: FieldMap,
                        cycles: Sequence[RangeCycle], *, max_frames: int = 300,
                        sweeps: int = 2, reps: int = 50, seed: int = 0) -> RangeFit | None:
    """Fit :data:`KEYS` of the range localizer ``name`` on up to ``max_frames`` frames;
    None when fewer than 20 of them give a fix."""
    if len(cycles) < 20:
        return None
    pick = np.unique(np.linspace(0, len(cycles) - 1, min(max_frames, len(cycles))).astype(int))
    runner = _Runner(name, config, field_map, [cycles[i] for i in pick])
    if config.refine == "auto":
        # the fits run the fixed noise model, which learns nothing: the refinement is
        # settled first as the robot would settle it on these frames
        config = config.model_copy(update={"refine": runner.refines()})
        runner.config = config
    # a fixed refine_sigma_m is fitted where the robot file sets one; otherwise the
    # refinement's covariance comes from the learned noise and map_sigma_m, fitted here
    fixed = config.refine is not False and config.refine_sigma_m is not None
    keys = [*KEYS, "refine_sigma_m"] if fixed else list(KEYS)
    values = {k: float(getattr(config, k)) for k in keys}
    base = runner.run(values)
    if base.fixes < 20:
        return None
    for _ in range(sweeps):
        for k in keys:
            lls = [runner.run({**values, k: v}).loglik for v in GRIDS[k]]
            values[k] = GRIDS[k][int(np.argmax(lls))]
    figures: list[Figure] = []
    final: dict[str, float] = dict(values)
    for k in keys:
        xs = list(GRIDS[k])
        nll = [-runner.run({**values, k: v}).loglik for v in xs]
        i = int(np.argmin(nll))
        v, s, edge = _parabola(xs, nll, i)
        final[k] = v
        method = "ML over a grid, parabola" + (" (at the grid's edge)" if edge else "")
        figures.append(Figure(f"{name}.{k}", v, s, method, runner.run(values).fixes,
                              ("localizers", name, k), bound=0.0))
    run = runner.run(final)
    hist = Histogram(run.whitened, 1.0)
    figures = [replace(f, plot=hist) for f in figures]
    figures.append(Figure(f"{name}.outlier_rate", run.outlier_rate,
                          math.sqrt(run.outlier_rate * (1 - run.outlier_rate)
                                    / max(run.fixes, 1)),
                          "mixture weight by EM, binomial", run.fixes, (), bound=0.0,
                          scale=1.0))
    inl = run.full & (run.post_outlier < 0.5) & np.isfinite(run.mean_range) \
        & np.isfinite(run.lines)
    if inl.sum() >= 10:
        e = run.error[inl]
        X = np.column_stack([np.ones(inl.sum()), np.log(run.mean_range[inl]),
                             np.log(run.lines[inl])])
        sp = e[:, 0] ** 2 + e[:, 1] ** 2
        sh = e[:, 2] ** 2

        def both(i: np.ndarray) -> FloatArray:
            return np.concatenate([_glm(sp[i], X[i], 2), _glm(sh[i], X[i], 1)])

        cp, ch = _glm(sp, X, 2), _glm(sh, X, 1)
        sig = block_bootstrap(len(sp), both, reps=reps, seed=seed)
        r0 = float(np.median(run.mean_range[inl]))
        n0 = float(np.median(run.lines[inl]))
        x0 = np.array([1.0, math.log(r0), math.log(n0)])
        at = f"at {r0:.2f} m and {n0:g} lines"
        grid_r = np.linspace(float(np.min(run.mean_range[inl])),
                             float(np.max(run.mean_range[inl])), 60)
        model = np.sqrt(np.exp(cp[0] + cp[1] * np.log(grid_r) + cp[2] * math.log(n0)))
        curve = Curve(run.mean_range[inl], np.sqrt(sp / 2.0), grid_r, model,
                      "mean range of the points, m", "position error per axis, m")
        glm = "gamma GLM (ML), block bootstrap"
        nin = int(inl.sum())
        for label, c, sg, scale in (("position", cp, sig[:3], 1.0),
                                    ("heading", ch, sig[3:], 180.0 / math.pi)):
            unit = "m" if label == "position" else "deg"
            value = math.sqrt(math.exp(float(x0 @ c))) * scale
            # delta method: d sigma / d c = sigma / 2 * x0
            sd = value / 2.0 * math.sqrt(float(np.sum((x0 * sg) ** 2)))
            # an exponent of 0 (no dependence) is a value like any other: judged against 1
            figures += [
                Figure(f"{name}.{label}_sigma_{unit} ({at})", value, sd, glm, nin, (), curve,
                       bound=0.0),
                Figure(f"{name}.{label}_sigma_range_exponent", float(c[1]) / 2,
                       float(sg[1]) / 2, glm, nin, (), curve, scale=1.0),
                Figure(f"{name}.{label}_sigma_lines_exponent", float(c[2]) / 2,
                       float(sg[2]) / 2, glm, nin, (), curve, scale=1.0),
            ]
    for label, which in (("", run), ("_base", base)):
        w = which.whitened[np.abs(which.whitened) < 10.0]  # the outliers left out
        rms = float(np.sqrt(np.mean(w * w))) if len(w) else math.nan
        figures.append(Figure(
            f"{name}.normalized_error_rms{label}", rms, rms / math.sqrt(2 * max(len(w), 1)),
            "RMS of the whitened residuals within 10 sigma (1 = consistent), at the "
            + ("fitted keys" if not label else "base file's keys"), which.fixes, (),
            Histogram(which.whitened, 1.0), bound=0.0))
    return RangeFit(name, tuple(figures), run.frames, run.fixes)
