"""The Hough transform of a point set: voting, local maxima and sub-cell line refinement.

This is steps 2 and 3 of Iocchi & Nardi's method (section 3.1): every point ``(x, y)``
votes for all the lines ``rho = x cos(theta) + y sin(theta)`` through it, on a grid of
``theta`` in ``[0, pi)`` (step ``d_theta``) and signed ``rho`` (step ``d_rho``); the local
maxima of the votes are the lines of the scan. A grid maximum is only as precise as its
cell (the paper quotes 3 deg x 10 cm), so each maximum is then refined by a total
least-squares fit to its inlier points, which gives ``(theta, rho)`` well inside the cell and
their covariance.

Conventions
-----------
All points and lines here are in one frame chosen by the caller (the robot frame ``base``
when called by the localizer), metres and radians. A line is ``(theta, rho)`` with
``theta`` in ``[0, pi)`` and signed ``rho``: the line ``(theta, rho)`` is the same as
``(theta - pi, -rho)``, which is why the non-maximum suppression wraps at ``theta = 0/pi``
with ``rho`` mirrored.

The grid of ``rho`` is symmetric: cell ``r`` is centred on ``(r - k) * d_rho`` for
``r = 0 .. 2k``, with ``k * d_rho`` at least the largest point norm, so no vote falls off the
grid. The ``theta`` step is adjusted to ``pi / round(pi / d_theta)`` so that the grid closes
exactly at ``pi``. Cell ``n`` of ``theta`` is centred on ``n * d_theta``; a value votes for
the nearest centre (as ``cv2.HoughLinesPointSet`` does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import wrap_half_turn
from fusion.types import BoolArray, FloatArray, IntArray
from localizers.hough._kernel_args import counter_dtype, kernel_input

__all__ = [
    "Accumulator",
    "HoughTransform",
    "LineParams",
    "Lines",
    "Peaks",
    "detect_lines",
    "find_lines",
    "find_peaks",
    "line_difference",
    "pack_params",
    "refine_lines",
]

ScratchArray = NDArray[np.unsignedinteger[Any]]
"""The vote counters of the compiled voting (:meth:`HoughTransform.scratch`)."""
_CONVERGED_THETA = 2e-5
"""Refinement stops when no line turns by more than this between two fits, radians..."""
_CONVERGED_RHO = 2e-5
"""...and none moves by more than this, metres."""


@dataclass(frozen=True, slots=True, eq=False)
class Accumulator:
    """The vote counts of one transform.

    Attributes
    ----------
    votes : ndarray of int64, shape (n_theta, n_rho)
        ``votes[n, r]``: number of points whose curve passes through cell ``(n, r)``.
    d_theta : float
        Theta step, radians (``pi / n_theta``).
    d_rho : float
        Rho step, metres.
    k_rho : int
        Half width of the rho grid in cells: ``n_rho = 2 * k_rho + 1``, cell ``r`` is centred
        on ``(r - k_rho) * d_rho``.
    """

    votes: NDArray[np.int64]
    d_theta: float
    d_rho: float
    k_rho: int

    @property
    def n_theta(self) -> int:
        """Number of theta cells."""
        return int(self.votes.shape[0])

    @property
    def n_rho(self) -> int:
        """Number of rho cells (odd)."""
        return int(self.votes.shape[1])

    def theta_of(self, n: IntArray | int) -> FloatArray:
        """Centre of theta cell(s) ``n``, radians in ``[0, pi)``."""
        return np.asarray(n, dtype=np.float64) * self.d_theta

    def rho_of(self, r: IntArray | int) -> FloatArray:
        """Centre of rho cell(s) ``r``, metres (signed)."""
        return (np.asarray(r, dtype=np.float64) - self.k_rho) * self.d_rho


class HoughTransform:
    """A Hough grid with its trigonometric tables and reusable work buffers.

    A point votes for cell ``trunc(x cos/d + y sin/d + k + 0.5)`` of each theta row
    (compiled: :func:`localizers.hough._kernels.vote_kernel`). The reusable vote buffer
    (:meth:`scratch`) makes an instance not thread-safe: use one per thread.

    Parameters
    ----------
    d_theta : float
        Wanted theta step, radians, in ``(0, pi/4]``; adjusted to ``pi / round(pi / d_theta)``.
    d_rho : float
        Rho step, metres, > 0.

    Raises
    ------
    ValueError
        If a step is out of range or not finite.
    """

    def __init__(self, d_theta: float, d_rho: float) -> None:
        if not (math.isfinite(d_theta) and 0.0 < d_theta <= math.pi / 4.0):
            raise ValueError(f"d_theta must be in (0, pi/4] radians, got {d_theta!r}")
        if not (math.isfinite(d_rho) and d_rho > 0.0):
            raise ValueError(f"d_rho must be a positive number of metres, got {d_rho!r}")
        self.n_theta = round(math.pi / d_theta)
        self.d_theta = math.pi / self.n_theta
        self.d_rho = float(d_rho)
        self.thetas: FloatArray = np.arange(self.n_theta, dtype=np.float64) * self.d_theta
        self.cos_over_d: FloatArray = np.cos(self.thetas) / self.d_rho
        """``cos(theta) / d_rho`` per theta cell."""
        self.sin_over_d: FloatArray = np.sin(self.thetas) / self.d_rho
        """``sin(theta) / d_rho`` per theta cell."""
        self._scratch: dict[type[np.unsignedinteger[Any]], ScratchArray] = {}
        self._packed: tuple[LineParams | None, NDArray[np.int64], FloatArray] = (
            None, np.zeros(0, dtype=np.int64), np.zeros(0)
        )

    def packed_params(
        self, params: LineParams | None
    ) -> tuple[NDArray[np.int64], FloatArray]:
        """``params`` (the defaults when None) as the two arrays
        :func:`localizers.hough._kernels.lines_kernel` takes, built once per
        :class:`LineParams` object (``radius_theta = radius_rho = nms_radius``)."""
        if params is not None and self._packed[0] is params:
            return self._packed[1], self._packed[2]
        iprm, fprm = pack_params(params)
        if params is not None:
            self._packed = (params, iprm, fprm)
        return iprm, fprm

    def scratch(self, k_rho: int, n_points: int = 0) -> ScratchArray:
        """A zeroed buffer of at least ``n_theta * (2 k_rho + 1)`` vote counters, kept
        between calls, for the compiled voting (which leaves it zeroed again: see
        :func:`localizers.hough._kernels.vote_peaks_kernel`).

        The counters are of one type for every scan up to 65535 points
        (:func:`localizers.hough._kernel_args.counter_dtype`: one compilation of each kernel),
        ``uint32`` beyond. One buffer is kept per type."""
        dtype = counter_dtype(n_points)
        need = self.n_theta * (2 * k_rho + 1)
        buf = self._scratch.get(dtype)
        if buf is None or len(buf) < need:
            size = need if buf is None else max(need, 2 * len(buf))
            buf = self._scratch[dtype] = np.zeros(size, dtype=dtype)
        return buf

    def k_rho_for(self, points: FloatArray) -> int:
        """Half width (cells) of the rho grid that holds every vote of ``points`` (N, 2)."""
        if len(points) == 0:
            return 1
        r2 = float(np.einsum("nk,nk->n", points, points).max())
        return math.ceil(math.sqrt(r2) / self.d_rho) + 1

    def vote(self, points: FloatArray, k_rho: int | None = None) -> Accumulator:
        """Vote every point for every theta cell.

        Parameters
        ----------
        points : ndarray, shape (N, 2)
            Points, metres, in the caller's frame; finite. ``N`` may be 0.
        k_rho : int, optional
            Half width of the rho grid in cells; by default the smallest that holds every
            point (:meth:`k_rho_for`). A smaller value raises ``ValueError``.

        Returns
        -------
        Accumulator
            Votes of shape ``(n_theta, 2 * k_rho + 1)``.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        need = self.k_rho_for(pts)
        k = need if k_rho is None else int(k_rho)
        if k < need:
            raise ValueError(f"k_rho={k} is too small for these points (needs {need})")
        from localizers.hough import _kernels as hk  # numba: loaded on first use only

        votes = hk.vote_kernel(kernel_input(pts), self.cos_over_d, self.sin_over_d, k)
        return Accumulator(votes, self.d_theta, self.d_rho, k)


def pack_params(params: LineParams | None) -> tuple[NDArray[np.int64], FloatArray]:
    """``params`` (the defaults when None) as the two arrays the compiled line kernels
    take: int64 ``(min_votes, radius_theta, radius_rho, max_peaks, iterations,
    min_inliers, min_run)`` (``radius_theta = radius_rho = nms_radius``) and float64
    ``(min_relative, point_sigma, gate_sigmas, min_length, max_shared, max_gap)``."""
    p = params if params is not None else LineParams()
    iprm = np.array(
        [p.min_votes, p.nms_radius, p.nms_radius, p.max_peaks, p.iterations, p.min_inliers,
         p.min_run],
        dtype=np.int64,
    )
    fprm = np.array(
        [p.min_relative, p.point_sigma, p.gate_sigmas, p.min_length, p.max_shared, p.max_gap],
        dtype=np.float64,
    )
    return iprm, fprm


@dataclass(frozen=True, slots=True, eq=False)
class Peaks:
    """Local maxima of an accumulator, strongest first.

    Attributes
    ----------
    n, r : ndarray of intp, shape (K,)
        Theta and rho cell indices.
    votes : ndarray of int64, shape (K,)
    theta, rho : ndarray, shape (K,)
        Cell centres, radians in ``[0, pi)`` and metres.
    """

    n: IntArray
    r: IntArray
    votes: NDArray[np.int64]
    theta: FloatArray
    rho: FloatArray

    def __len__(self) -> int:
        return len(self.n)


def find_peaks(
    acc: Accumulator,
    min_votes: int = 8,
    min_relative: float = 0.1,
    radius_theta: int = 2,
    radius_rho: int = 2,
    max_peaks: int = 30,
) -> Peaks:
    """Local maxima above a threshold, with non-maximum suppression wrapping at 0 / pi.

    A cell is a peak when its votes reach ``max(min_votes, min_relative * max votes)``, it
    beats its 8 neighbours (ties are broken by the flat cell index, the lower wins, so a
    plateau gives one peak), and no stronger such maximum lies within the
    ``(2 radius_theta + 1) x (2 radius_rho + 1)`` window around it. Across
    ``theta = pi`` the window continues at ``theta = 0`` with ``rho`` mirrored
    (cell ``r`` becomes ``n_rho - 1 - r``), because ``(pi, rho)`` is the line ``(0, -rho)``.

    Parameters
    ----------
    acc : Accumulator
    min_votes : int
        Absolute threshold, votes (>= 1).
    min_relative : float
        Relative threshold as a fraction of the largest count, in ``[0, 1]``.
    radius_theta, radius_rho : int
        Half sizes of the suppression window, cells (>= 1).
    max_peaks : int
        At most this many peaks, the strongest.

    Returns
    -------
    Peaks
        Strongest first (ties: lower theta cell, then lower rho cell).
    """
    from localizers.hough import _kernels as hk  # numba: loaded on first use only

    n, r, v = hk.find_peaks_kernel(acc.votes, (int(min_votes), float(min_relative),
                                               int(radius_theta), int(radius_rho),
                                               int(max_peaks)))
    n, r = n.astype(np.intp, copy=False), r.astype(np.intp, copy=False)
    return Peaks(n, r, v, acc.theta_of(n), acc.rho_of(r))


def line_difference(
    theta1: FloatArray | float,
    rho1: FloatArray | float,
    theta2: FloatArray | float,
    rho2: FloatArray | float,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Difference of line 2 from line 1 as lines (modulo ``pi`` in theta), broadcasting.

    Returns
    -------
    d_theta : ndarray
        ``theta2 - theta1`` modulo ``pi``, radians in ``[-pi/2, pi/2)``.
    d_rho : ndarray
        ``rho2' - rho1`` metres, where ``rho2'`` is ``rho2`` with its sign flipped when line
        2 had to be turned by an odd multiple of ``pi`` to come within ``pi/2`` of line 1.
    flipped : ndarray of bool
        Where that flip happened.
    """
    t1 = np.asarray(theta1, dtype=np.float64)
    t2 = np.asarray(theta2, dtype=np.float64)
    raw = t2 - t1
    dth = wrap_half_turn(raw)
    turns = np.rint((raw - dth) / math.pi)
    flipped = np.mod(turns, 2.0) != 0.0
    r2 = np.where(flipped, -np.asarray(rho2, dtype=np.float64), rho2)
    return dth, r2 - np.asarray(rho1, dtype=np.float64), flipped


@dataclass(frozen=True, slots=True, eq=False)
class Lines:
    """Refined lines of a scan, strongest (most inliers) first.

    Attributes
    ----------
    theta : ndarray, shape (K,)
        Normal angle, radians in ``[0, pi)``.
    rho : ndarray, shape (K,)
        Signed distance from the origin of the points' frame, metres.
    cov : ndarray, shape (K, 2, 2)
        Covariance of ``(theta, rho)``: rad^2, rad*m, m^2.
    inliers : ndarray of bool, shape (K, N)
        Which of the ``N`` input points support each line.
    count : ndarray of intp, shape (K,)
        Number of inliers.
    sigma : ndarray, shape (K,)
        RMS of the inliers' distances to the line, metres.
    u_min, u_max : ndarray, shape (K,)
        Extent of the inliers along the line direction ``(-sin theta, cos theta)``, metres,
        measured from the foot of the normal from the origin.
    votes : ndarray of int64, shape (K,)
        Votes of the grid maximum each line came from.
    """

    theta: FloatArray
    rho: FloatArray
    cov: FloatArray
    inliers: BoolArray
    count: IntArray
    sigma: FloatArray
    u_min: FloatArray
    u_max: FloatArray
    votes: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.theta)

    def select(self, keep: IntArray | BoolArray) -> Lines:
        """The lines at ``keep`` (indices or mask), in that order."""
        return Lines(
            self.theta[keep],
            self.rho[keep],
            self.cov[keep],
            self.inliers[keep],
            self.count[keep],
            self.sigma[keep],
            self.u_min[keep],
            self.u_max[keep],
            self.votes[keep],
        )

    @staticmethod
    def empty(n_points: int) -> Lines:
        """No lines, for ``n_points`` input points."""
        z = np.zeros(0, dtype=np.float64)
        return Lines(
            z,
            z,
            np.zeros((0, 2, 2)),
            np.zeros((0, n_points), dtype=bool),
            np.zeros(0, dtype=np.intp),
            z,
            z,
            z,
            np.zeros(0, dtype=np.int64),
        )


@dataclass(frozen=True, slots=True)
class LineParams:
    """The parameters of line detection (:func:`detect_lines`): the maxima, then their
    refinement (:func:`refine_lines`).

    Attributes
    ----------
    min_votes : int
        Absolute threshold of a maximum, votes (>= 1).
    min_relative : float
        Relative threshold as a fraction of the largest count, in ``[0, 1]``.
    nms_radius : int
        Half size of the suppression window in both directions, cells (>= 1).
    max_peaks : int
        At most this many maxima, the strongest.
    point_sigma : float
        Expected noise of a point across its surface, metres (> 0).
    gate_sigmas : float
        Inlier gate in units of ``point_sigma``.
    iterations : int
        Most fits per line (>= 1).
    min_inliers : int
        Fewest inliers for a line (>= 2).
    min_length : float
        Shortest extent of the inliers along the line, metres.
    max_shared : float
        Largest fraction of a line's inliers that may belong to a stronger line, in (0, 1].
    max_gap, min_run : float, int
        Before the refits, a line keeps only inliers in runs of at least ``min_run`` points
        with no gap wider than ``max_gap`` metres along the line: stray points far along
        the infinite line (noise, another wall's crossing) would tilt it by leverage.
    """

    min_votes: int = 10
    min_relative: float = 0.2
    nms_radius: int = 2
    max_peaks: int = 20
    point_sigma: float = 0.02
    gate_sigmas: float = 3.0
    iterations: int = 6
    min_inliers: int = 8
    min_length: float = 0.2
    max_shared: float = 0.5
    max_gap: float = 0.5
    min_run: int = 5


def refine_lines(
    points: FloatArray,
    peaks: Peaks,
    d_theta: float,
    d_rho: float,
    params: LineParams | None = None,
) -> Lines:
    """Refine grid maxima by total least squares on their inlier points.

    Each peak's first inliers are the points within the reach of its cell: distance to the
    cell-centre line at most ``d_rho + |u| d_theta + gate_sigmas * point_sigma``, with ``u``
    the point's position along the line (a line anywhere in the cell, and its neighbours,
    stays inside). A TLS fit gives a line, whose inliers are the points within the gate
    ``gate_sigmas * point_sigma`` of it, and a second fit follows. Then peaks with fewer than
    ``min_inliers`` inliers are dropped, and so is a peak when more than ``max_shared`` of
    its inliers support a peak with more inliers: the side lobes of a noisy line's maximum
    (lines crossing its band of points at a small angle) go that way, while two real lines
    share only the points near their crossing. The surviving lines are refitted until they
    move by less than 2e-5 rad and 2e-5 m or their inliers stop changing (at most
    ``iterations`` fits), each point now supporting only the line nearest to it, so that
    the few points of another line where it crosses this one do not tilt it. Lines whose
    inliers span less than ``min_length`` are dropped at the end.

    The covariance is that of a TLS fit with isotropic noise ``s^2`` (``s`` the inliers'
    RMS distance, at least ``point_sigma / 4``): ``var(theta) = s^2 / (n L)``,
    ``var(rho) = s^2 / n + u_c^2 var(theta)``, ``cov(theta, rho) = u_c var(theta)``, with
    ``L`` the inliers' variance along the line and ``u_c`` their centroid's position along it.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        The points that voted, metres.
    peaks : Peaks
        Grid maxima of their accumulator.
    d_theta, d_rho : float
        Grid steps, radians and metres.
    params : LineParams, optional
        Its refinement fields (``point_sigma`` ... ``min_run``); the defaults when None.

    Returns
    -------
    Lines
        Most inliers first; ``theta`` in ``[0, pi)``.
    """
    pts = kernel_input(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    if len(peaks) == 0 or len(pts) < 2:
        return Lines.empty(len(pts))
    from localizers.hough import _kernels as hk  # numba: loaded on first use only

    iprm, fprm = pack_params(params)
    out = hk.refine_kernel(
        pts, (peaks.theta, peaks.rho, np.asarray(peaks.votes, dtype=np.int64)),
        (float(d_theta), float(d_rho)), iprm, fprm,
    )
    theta, rho, cov, inliers, count, sigma, u_min, u_max, votes = out
    return Lines(
        theta, rho, cov, inliers, count.astype(np.intp, copy=False), sigma, u_min, u_max, votes
    )


def detect_lines(
    points: FloatArray, transform: HoughTransform, params: LineParams | None = None
) -> tuple[Lines, Accumulator, Peaks]:
    """Vote, find the maxima and refine them: the lines of a scan, with the whole grid
    and its maxima (for figures and diagnostics; :func:`find_lines` is the per-cycle path,
    the same lines without building the grid).

    ``points`` is (N, 2), metres, in one frame, finite; ``params`` (the defaults when None)
    holds the parameters of :func:`find_peaks` (with ``radius_theta = radius_rho =
    nms_radius``) and of :func:`refine_lines`.

    Returns
    -------
    lines : Lines
    acc : Accumulator
    peaks : Peaks

    Raises
    ------
    ValueError
        If a point is not finite.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not bool(np.isfinite(pts).all()):
        raise ValueError("every point must be finite to vote")
    p = params if params is not None else LineParams()
    acc = transform.vote(pts)
    peaks = find_peaks(acc, p.min_votes, p.min_relative, p.nms_radius, p.nms_radius,
                       p.max_peaks)
    return refine_lines(pts, peaks, transform.d_theta, transform.d_rho, p), acc, peaks


def find_lines(
    points: FloatArray, transform: HoughTransform, params: LineParams | None = None
) -> Lines:
    """The lines of :func:`detect_lines`, without its accumulator and peaks: the per-cycle
    path.

    The compiled kernel votes into the transform's reusable buffer
    (:meth:`HoughTransform.scratch`) and looks for maxima only among the cells that reached
    ``min_votes`` (:func:`localizers.hough._kernels.vote_peaks_kernel`), instead of
    allocating and scanning a whole grid; the lines are the same as
    ``detect_lines(...)[0]`` (tested). Like the transform's other buffers, this makes a
    transform not thread-safe.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        Metres, in one frame, finite.
    transform : HoughTransform
    params : LineParams, optional
        The defaults when None.

    Returns
    -------
    Lines

    Raises
    ------
    ValueError
        If a point is not finite.
    """
    pts = kernel_input(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    from localizers.hough import _kernels as hk  # numba: loaded on first use only

    iprm, fprm = transform.packed_params(params)
    n = len(pts)
    while True:
        out = hk.lines_kernel(
            pts, transform.cos_over_d, transform.sin_over_d, transform.d_theta,
            transform.d_rho, transform.scratch(1, n), iprm, fprm,
        )
        if out[0] != hk.LINES_SCRATCH:
            break
        transform.scratch(out[1], n)  # grow the buffer for this k_rho, then vote again
    if out[0] == hk.LINES_NOT_FINITE:
        raise ValueError("every point must be finite to vote")
    return Lines(*out[2:])
