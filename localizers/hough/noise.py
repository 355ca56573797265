"""Range noise learned from the data: a point's residual spread as a function of its range.

A range sensor's noise depends on what it is. A laser's is nearly the same at every range
(about 1 cm); a camera's ground projection grows with range (a pitch error ``d`` moves a
point at ground range ``r`` by about ``r^2 d / h``, ``h`` the camera's height), and a pitch
error is shared by every point of a frame. :class:`RangeNoise` learns this online from the
residuals of the Hough localizer's accepted fixes (docs/hough.md, "Noise from the data"):

* the points of a fix are paired with their nearest map segment at the fix; their signed
  distances are the residuals;
* per range bin (:data:`RangeNoiseParams.edges`), the fix's robust spread (the median of
  ``|d|`` times 1.4826, so clutter and people in front of walls count little) updates a
  running variance, a plain mean over the first ``window`` fixes and an exponential
  forgetting of that length after them, bounded by ``floor_m`` and ``cap_m``;
* the model ``var(r) = a + (b r)^2`` is fitted to the bins: the spread a point's residual
  is expected to have at its range, against which each fix's own residuals are judged;
* the frame's shared scale error cannot be seen in its residuals at the fix (the fix
  absorbs most of it), but in the scale that fits the frame best: with the pose, a scale
  ``s`` of every range is fitted to the same residuals (:func:`frame_scale`), and the
  spread of ``s`` over the fixes, less the part its own estimation noise explains, is the
  shared scale error's variance ``k^2``. A laser's ``s`` is its estimation noise (``k``
  near 0); a camera's pitch error shows as a spread of a few percent.

The robot file's ``range_sigma_rel`` is ``k``'s prior, worth ``prior_fixes`` fixes: a new
robot starts from it, and the data take over within a few dozen fixes. The passes over a
fix's points (the bins' update, the scale's fit) are compiled
(:mod:`localizers.hough._point_kernels`: as array operations on a few dozen points their
cost would be the calls' overhead); the model's fit is a few operations on the bins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion.types import FloatArray
from localizers.hough._kernel_args import kernel_input
from localizers.robust import MAD_TO_SIGMA

__all__ = [
    "MAD_TO_SIGMA", "MEDIAN_CHI2_1", "RangeNoise", "RangeNoiseParams", "RangeNoiseState",
    "frame_scale",
]

MEDIAN_CHI2_1 = 0.4549
"""The median of a chi-square variable of 1 degree of freedom: the median of ``(d /
sigma)^2`` for normal residuals ``d``."""

SCALE_CLIP = 9.0
"""A fix's squared scale beyond this many times the model's expected one counts as that
(the running mean of ``s^2`` is Huber-like: one wrong fix moves it by a bounded step)."""


def frame_scale(
    jac: FloatArray, lever: FloatArray, residuals: FloatArray, floor_m: float
) -> tuple[float, float] | None:
    """The scale of a frame's ranges that fits its points best, with the pose.

    Parameters
    ----------
    jac : ndarray, shape (N, 3)
        Each residual's derivative by the pose ``(x, y, theta)``.
    lever : ndarray, shape (N,)
        Each residual's derivative by a relative scale ``s`` of the point's range (the
        segment's normal dotted with the point's offset from the robot, ``field`` frame).
    residuals : ndarray, shape (N,)
        Signed point-to-segment distances at the fix, metres.
    floor_m : float
        Floor of the residuals' standard deviation, metres.

    Returns
    -------
    (float, float) or None
        The scale ``s`` (the residuals are smallest with every range times ``1 + s``) and
        its variance; None when the scale and the pose cannot be told apart. Points
        beyond three robust standard deviations (the median's absolute deviation times
        :data:`MAD_TO_SIGMA`, at least ``floor_m``) take no part. One compiled pass
        (:func:`~localizers.hough._point_kernels.scale_fit_kernel`).
    """
    from localizers.hough._point_kernels import scale_fit_kernel  # numba: on first use

    ok, s, v = scale_fit_kernel(kernel_input(jac), kernel_input(lever), kernel_input(residuals),
                                (float(floor_m), MAD_TO_SIGMA))
    return (float(s), float(v)) if ok else None


@dataclass(frozen=True)
class RangeNoiseParams:
    """How the noise is learned (the ``range_noise_*`` keys of ``HoughConfig``).

    Attributes
    ----------
    edges : tuple of float
        Inner bin edges, metres, increasing: ``len(edges) + 1`` bins.
    window : int
        Fixes of memory of each bin's running variance.
    min_points : int
        Fewer residuals in a bin: the fix does not update it.
    floor_m, cap_m : float
        Bounds of each bin's standard deviation, metres.
    prior_rel : float
        The prior of the relative part ``k`` (the robot file's ``range_sigma_rel``).
    prior_fixes : float
        The prior's weight, in fixes.
    max_rel : float
        Bound of the learned ``k``.
    """

    edges: tuple[float, ...] = (1.0, 2.0, 3.0, 4.5, 6.5)
    window: int = 50
    min_points: int = 6
    floor_m: float = 0.002
    cap_m: float = 0.15
    prior_rel: float = 0.0
    prior_fixes: float = 2.0
    max_rel: float = 0.1


@dataclass(frozen=True)
class RangeNoiseState:
    """A snapshot of what has been learned (``HoughLocalizer.noise``).

    Attributes
    ----------
    fixes : int
        Fixes learned from.
    sigma_m : ndarray, shape (B,)
        Each bin's standard deviation of the residuals, metres (NaN: no data yet).
    range_m : ndarray, shape (B,)
        Each bin's RMS range, metres (NaN: no data yet).
    constant_m : float
        ``sqrt(a)``: the part of the noise that does not grow with range, metres.
    growth : float
        ``b``: the part that grows with range, metres per metre.
    rel : float
        The relative part ``k`` blended with its prior: the shared scale error used in the
        fix's covariance.
    """

    fixes: int
    sigma_m: FloatArray
    range_m: FloatArray
    constant_m: float
    growth: float
    rel: float


@dataclass
class RangeNoise:
    """The running model (mutable: one per localizer, cleared by :meth:`reset`)."""

    params: RangeNoiseParams
    _var: FloatArray = field(init=False, repr=False)
    _range: FloatArray = field(init=False, repr=False)  # each bin's mean r^2
    _count: NDArray[np.int64] = field(init=False, repr=False)
    _edges: FloatArray = field(init=False, repr=False)
    fixes: int = field(init=False, default=0)
    constant_m: float = field(init=False, default=math.nan)
    growth: float = field(init=False, default=0.0)
    rel: float = field(init=False, default=0.0)
    scales: int = field(init=False, default=0)
    _k2: float = field(init=False, default=0.0)  # running mean of each frame's s^2 - var(s)

    def __post_init__(self) -> None:
        self._edges = np.asarray(self.params.edges, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Forget everything learned: back to the prior."""
        b = len(self._edges) + 1
        self._var = np.zeros(b)  # meaningful where _count > 0
        self._range = np.zeros(b)
        self._count = np.zeros(b, dtype=np.int64)
        self.fixes = 0
        self.scales = 0
        self._k2 = 0.0
        self.constant_m = math.nan
        self.growth = 0.0
        self.rel = min(self.params.prior_rel, self.params.max_rel)

    def state(self) -> RangeNoiseState:
        """A copy of the model as it stands."""
        none = self._count == 0
        return RangeNoiseState(self.fixes, np.where(none, np.nan, np.sqrt(self._var)),
                               np.where(none, np.nan, np.sqrt(self._range)),
                               self.constant_m, self.growth, self.rel)

    def sigma(self, ranges: FloatArray) -> FloatArray:
        """The model's standard deviation of a point at each of ``ranges`` (metres, (N,)):
        ``sqrt(a + (b r)^2)`` (NaN everywhere before any data)."""
        r = np.asarray(ranges, dtype=np.float64)
        return np.sqrt(self.constant_m**2 + (self.growth * r) ** 2)

    def observe_scale(self, scale: float, variance: float) -> None:
        """Learn from one accepted fix's best-fitting scale and its variance
        (:func:`frame_scale`): ``k^2`` is the running mean of each frame's ``s^2 - var(s)``
        (the part of its scale the estimation noise does not explain), blended with the
        prior.

        Each frame's ``s^2 - var(s)`` lies within ``[-max_rel^2, max_rel^2]``, ``s^2``
        clipped at :data:`SCALE_CLIP` times what the model expects: a frame whose scale its
        lines hardly tell from the pose (a corner: ``var(s)`` of order 1, ``s`` near -1)
        says little of ``k`` either way, and one such frame may move the mean no more
        down than up, rather than cancel the whole window's estimate at once."""
        p = self.params
        n = self.scales
        expected = max(self.rel**2 + variance, 1e-8)
        s2 = min(scale * scale, SCALE_CLIP * expected) if n >= p.prior_fixes else scale * scale
        bound = p.max_rel**2
        excess = min(max(s2 - variance, -bound), bound)
        w = 1.0 / min(n + 1, p.window)
        self._k2 += w * (excess - self._k2)
        self.scales = n + 1
        k2 = max(self._k2, 0.0)
        m = float(self.scales)
        blended = (p.prior_fixes * p.prior_rel**2 + m * k2) / (p.prior_fixes + m)
        self.rel = min(math.sqrt(blended), p.max_rel)

    def observe(self, ranges: FloatArray, residuals: FloatArray) -> None:
        """Learn from one accepted fix: the ranges (metres, (N,)) of its points paired
        with a map segment and their signed residuals there (metres, (N,))."""
        from localizers.hough._point_kernels import bins_kernel  # numba: on first use

        p = self.params
        r = kernel_input(ranges)
        if len(r) == 0:
            return
        updated, var, rng, count = bins_kernel(
            r, kernel_input(residuals), self._edges,
            (p.min_points, p.window, p.floor_m, p.cap_m, MAD_TO_SIGMA),
            (self._var, self._range, self._count),
        )
        if not updated:
            return
        self._var, self._range, self._count = var, rng, count
        self.fixes += 1
        self._fit()

    def _fit(self) -> None:
        """``var(r) = a + b^2 r^2`` by least squares over the bins with data, weighted by
        their counts over their variances squared (``a``, ``b^2`` >= 0).

        On the handful of bins as plain floats, each sum added up in the bins' order."""
        p = self.params
        cap = p.window
        # (weight, variance, mean r^2) of each bin with data
        bins = [(float(min(n, cap)), var, r2)
                for var, r2, n in zip(self._var.tolist(), self._range.tolist(),
                                      self._count.tolist(), strict=True) if n > 0]
        sw = swv = 0.0
        for w, var, _ in bins:
            sw += w
            swv += w * var
        mean = swv / sw
        a, k2 = mean, 0.0
        ranges = [r2 for _, _, r2 in bins]
        if len(bins) >= 2 and max(ranges) > min(ranges):
            # relative errors: a bin's variance is known to a fraction of itself, so the
            # far bins' large variances do not swamp the near ones' small ones (the 2x2
            # normal equations of the fit, solved in closed form)
            s0 = s1 = s2 = t0 = t1 = 0.0
            for w, var, r2 in bins:
                q = w / (var * var)
                s0 += q
                s1 += q * r2
                s2 += q * (r2 * r2)
                t0 += q * var
                t1 += q * (var * r2)
            det = s0 * s2 - s1 * s1
            if det > 0.0:
                a, k2 = (s2 * t0 - s1 * t1) / det, (s0 * t1 - s1 * t0) / det
            if k2 < 0.0:  # shrinking with range: all of it is constant
                a, k2 = mean, 0.0
            elif a < p.floor_m**2:  # all of it grows with range
                num = den = 0.0
                for w, var, r2 in bins:
                    num += w * var * r2
                    den += w * r2 * r2
                k2 = num / den
                a = p.floor_m**2
        self.constant_m = math.sqrt(max(a, p.floor_m**2))
        self.growth = math.sqrt(k2)
