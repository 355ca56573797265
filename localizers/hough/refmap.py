"""The map in the Hough domain: reference lines, their prediction from a pose, visibility.

The map's segments become reference points of the Hough domain (Iocchi & Nardi, section
3.2). A map line in the ``field`` frame is ``(alpha, d)``: the points ``p`` with
``p . (cos alpha, sin alpha) = d``. Seen from a robot at ``(x, y, phi)`` (``field`` frame,
metres and radians) it is the line ``(alpha - phi, d - x cos alpha - y sin alpha)`` of the
``base`` frame (:func:`predict_lines`). The map's own error, the wall model, is
:meth:`ReferenceMap.map_cov`; the compiled kernels take the map as :func:`kernel_arrays`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import (
    normalize_lines,
    wrap_half_turn,
)
from fusion.types import BoolArray, FieldMap, FloatArray, IntArray
from localizers.hough._kernel_args import check_shape

__all__ = [
    "ReferenceMap",
    "build_reference",
    "kernel_arrays",
    "predict_lines",
    "visible_arrays",
    "visible_segments",
]





@dataclass(frozen=True, slots=True, eq=False)
class ReferenceMap:
    """The map in the Hough domain, built once per map.

    Segments on nearly one infinite line (directions within ``merge_angle`` and both ends
    within ``merge_distance`` of the line) form one reference line with several extents:
    a map built from real scans breaks a wall into many short, slightly offset pieces
    (furniture, door gaps), which a scan sees as one line.

    Attributes
    ----------
    field_map : FieldMap
    seg_alpha, seg_d : ndarray, shape (S,)
        Each segment's own line in the ``field`` frame: normal angle in ``[0, pi)``, signed
        distance from the origin, metres.
    seg_u0, seg_u1 : ndarray, shape (S,)
        The segment's extent along its line direction ``(-sin alpha, cos alpha)``, metres,
        ``u0 < u1``.
    seg_line : ndarray of intp, shape (S,)
        Index of its reference line.
    line_alpha, line_d : ndarray, shape (G,)
        The reference lines (``field`` frame): a length-weighted total least-squares fit of
        their segments.
    line_uc : ndarray, shape (G,)
        Centroid of the line's segments along ``(-sin alpha, cos alpha)``, metres.
    line_length : ndarray, shape (G,)
        Total length of the line's segments, metres.
    line_span : ndarray, shape (G,)
        Distance from the first end to the last along the line, metres.
    line_spread : ndarray, shape (G,)
        RMS distance of the segments (as uniform mass) from the fitted line, metres: 0 for
        exactly collinear pieces.
    wall_a, wall_b : ndarray, shape (W, 2)
        End points of the walls (segments that block sight), metres.
    wall_seg : ndarray of intp, shape (W,)
        The segment index of each wall.
    samples : ndarray, shape (Q, 2)
        Points along every segment for visibility (``sample_step`` apart), metres.
    sample_seg : ndarray of intp, shape (Q,)
        The segment of each sample.
    pair_a, pair_b : ndarray of intp, shape (P,)
        Ordered pairs of non-parallel reference lines, for global hypotheses.
    pair_delta : ndarray, shape (P,)
        ``line_alpha[b] - line_alpha[a]`` modulo pi, in ``[-pi/2, pi/2)``.
    bounds : tuple of float
        ``(xmin, ymin, xmax, ymax)`` of the map, metres.
    """

    field_map: FieldMap
    seg_alpha: FloatArray
    seg_d: FloatArray
    seg_u0: FloatArray
    seg_u1: FloatArray
    seg_line: IntArray
    line_alpha: FloatArray
    line_d: FloatArray
    line_uc: FloatArray
    line_length: FloatArray
    line_span: FloatArray
    line_spread: FloatArray
    wall_a: FloatArray
    wall_b: FloatArray
    wall_seg: IntArray
    samples: FloatArray
    sample_seg: IntArray
    pair_a: IntArray
    pair_b: IntArray
    pair_delta: FloatArray
    bounds: tuple[float, float, float, float]

    @property
    def n_lines(self) -> int:
        """Number of reference lines ``G``."""
        return len(self.line_alpha)

    def map_cov(
        self, g: IntArray, pose: FloatArray, map_sigma: float, map_sigma_ang: float = 0.0
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Uncertainty of reference lines ``g`` seen from ``pose``: the map's own error.

        Each line's position is uncertain by ``map_sigma`` plus its :attr:`line_spread`
        (metres, across the line) and its direction by ``sqrt(2) * map_sigma / span``
        (its two ends uncertain by ``map_sigma`` each). Seen from the robot, a direction
        error moves the line by its lever, the distance along the line from the robot's
        foot to the segments' centroid.

        ``map_sigma_ang`` adds an angular model error of each line where it is seen (a real
        wall is not perfectly straight, so the scan's fit of its visible part and the map's
        segment differ in direction by about a degree, independently from line to line): it
        adds ``map_sigma_ang^2`` to the direction's variance only, with no lever (the error
        pivots about the seen points, whose centroid is not known here).

        Parameters
        ----------
        g : ndarray of intp, shape (J,)
        pose : ndarray, shape (3,)
            Robot pose, ``field`` frame, metres and radians.
        map_sigma : float
            Metres (>= 0).
        map_sigma_ang : float
            Radians (>= 0).

        Returns
        -------
        var_theta, cov_theta_rho, var_rho : ndarray, shape (J,)
            rad^2, rad*m, m^2, in the reference line's orientation.
        """
        a = self.line_alpha[g]
        u_r = -pose[0] * np.sin(a) + pose[1] * np.cos(a)
        lever = self.line_uc[g] - u_r
        v_a = 2.0 * map_sigma**2 / np.maximum(self.line_span[g], 0.1) ** 2
        v_c = map_sigma**2 + self.line_spread[g] ** 2
        return v_a + map_sigma_ang**2, lever * v_a, v_c + lever**2 * v_a


def _segment_moments(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Length, centroid (S, 2) and second moment about the origin (S, 2, 2) of segments
    as uniform unit-density mass."""
    e = b - a
    length = np.sqrt(np.einsum("sk,sk->s", e, e))
    m = 0.5 * (a + b)
    second = length[:, None, None] * (
        m[:, :, None] * m[:, None, :] + e[:, :, None] * e[:, None, :] / 12.0
    )
    return length, m, second


class _Lines(NamedTuple):
    """The reference lines of :func:`build_reference` (the ``line_*`` fields of
    :class:`ReferenceMap`) and each segment's line."""

    seg_line: IntArray
    alpha: FloatArray
    d: FloatArray
    uc: FloatArray
    length: FloatArray
    span: FloatArray
    spread: FloatArray


def _reference_lines(a: FloatArray, b: FloatArray, alpha: FloatArray, d: FloatArray,
                     merge_angle: float, merge_distance: float) -> _Lines:
    """Segments ``a`` -> ``b`` on their lines ``(alpha, d)`` merged into reference lines as
    :func:`build_reference` says, with each line's extent and spread along it."""
    n_seg = len(alpha)
    length, centre, second = _segment_moments(a, b)
    tol_a = max(float(merge_angle), 1e-6)
    tol_d = max(float(merge_distance), 1e-6)
    seg_line = np.full(n_seg, -1, dtype=np.intp)
    # per line: accumulated mass, first moment, second moment; current (alpha, d)
    l_mass: list[float] = []
    l_first: list[FloatArray] = []
    l_second: list[FloatArray] = []
    l_alpha: list[float] = []
    l_d: list[float] = []
    for i in np.argsort(-length, kind="stable"):  # once per map, not per cycle
        joined = -1
        if l_alpha:
            la = np.asarray(l_alpha)
            ld = np.asarray(l_d)
            dth = np.abs(wrap_half_turn(alpha[i] - la))
            na = np.abs(a[i, 0] * np.cos(la) + a[i, 1] * np.sin(la) - ld)
            nb = np.abs(b[i, 0] * np.cos(la) + b[i, 1] * np.sin(la) - ld)
            ok = np.flatnonzero((dth <= tol_a) & (na <= tol_d) & (nb <= tol_d))
            if len(ok):
                joined = int(ok[np.argmin((na + nb)[ok])])
        if joined < 0:
            seg_line[i] = len(l_alpha)
            l_mass.append(float(length[i]))
            l_first.append(length[i] * centre[i])
            l_second.append(second[i].copy())
            l_alpha.append(float(alpha[i]))
            l_d.append(float(d[i]))
            continue
        seg_line[i] = joined
        l_mass[joined] += float(length[i])
        l_first[joined] = l_first[joined] + length[i] * centre[i]
        l_second[joined] = l_second[joined] + second[i]
        m = l_first[joined] / l_mass[joined]
        cov = l_second[joined] / l_mass[joined] - np.outer(m, m)
        _, evecs = np.linalg.eigh(cov)
        nrm = evecs[:, 0]  # the normal: direction of least spread
        th_n, d_n = normalize_lines(
            np.array([math.atan2(nrm[1], nrm[0])]), np.array([float(m @ nrm)])
        )
        l_alpha[joined] = float(th_n[0])
        l_d[joined] = float(d_n[0])
    la_arr = np.array(l_alpha, dtype=np.float64)
    n_line = len(la_arr)
    mass = np.array(l_mass, dtype=np.float64)
    line_uc = np.zeros(n_line)
    line_spread = np.zeros(n_line)
    line_span = np.zeros(n_line)
    for g in range(n_line):
        cg, sg = math.cos(la_arr[g]), math.sin(la_arr[g])
        m = l_first[g] / mass[g]
        line_uc[g] = -m[0] * sg + m[1] * cg
        nrm = np.array([cg, sg])
        spread2 = float(nrm @ (l_second[g] / mass[g]) @ nrm) - float(m @ nrm) ** 2
        line_spread[g] = math.sqrt(max(spread2, 0.0)) if spread2 > 1e-12 else 0.0
        members = np.flatnonzero(seg_line == g)
        ends = np.vstack([a[members], b[members]])
        u = -ends[:, 0] * sg + ends[:, 1] * cg
        line_span[g] = float(u.max() - u.min())
    return _Lines(seg_line, la_arr, np.array(l_d, dtype=np.float64), line_uc, mass,
                  line_span, line_spread)


def _visibility_samples(field_map: FieldMap, sample_step: float) -> tuple[FloatArray, IntArray]:
    """Points along every segment, ``sample_step`` apart at most (two at least), and the
    segment of each: :attr:`ReferenceMap.samples` and :attr:`~ReferenceMap.sample_seg`."""
    a = field_map.seg_start
    dvec = field_map.seg_end - a
    samples: list[FloatArray] = []
    sample_seg: list[IntArray] = []
    for i in range(len(a)):
        n = max(2, math.ceil(field_map.segments[i].length / sample_step))
        t = (np.arange(n) + 0.5) / n
        samples.append(a[i] + t[:, None] * dvec[i])
        sample_seg.append(np.full(n, i, dtype=np.intp))
    if not samples:
        return np.zeros((0, 2)), np.zeros(0, np.intp)
    return np.vstack(samples), np.concatenate(sample_seg)


def _line_pairs(line_alpha: FloatArray, min_pair_angle: float
                ) -> tuple[IntArray, IntArray, FloatArray]:
    """The ordered pairs of reference lines at least ``min_pair_angle`` apart and the
    angle from the first to the second: the ``pair_*`` fields of :class:`ReferenceMap`."""
    n_line = len(line_alpha)
    gi, gj = np.meshgrid(np.arange(n_line), np.arange(n_line), indexing="ij")
    delta = wrap_half_turn(line_alpha[gj] - line_alpha[gi])
    ok = (gi != gj) & (np.abs(delta) >= min_pair_angle)
    return gi[ok].astype(np.intp), gj[ok].astype(np.intp), delta[ok]


def build_reference(
    field_map: FieldMap,
    sample_step: float = 0.25,
    min_pair_angle: float = math.radians(15),
    merge_angle: float = math.radians(2.0),
    merge_distance: float = 0.05,
) -> ReferenceMap:
    """The map's reference lines in the Hough domain (``field`` frame).

    Segments are taken longest first; each joins the first reference line whose direction
    is within ``merge_angle`` of its own and whose line passes within ``merge_distance`` of
    both its ends (the line is then refitted to all its segments), or starts a new one.

    Parameters
    ----------
    field_map : FieldMap
    sample_step : float
        Spacing of the visibility samples along segments, metres.
    min_pair_angle : float
        Smallest angle between two lines of a global hypothesis pair, radians.
    merge_angle : float
        Radians (0 merges only exactly collinear segments, within 1e-6).
    merge_distance : float
        Metres.

    Returns
    -------
    ReferenceMap
    """
    a = field_map.seg_start
    b = field_map.seg_end
    dvec = b - a
    direction = np.arctan2(dvec[:, 1], dvec[:, 0])
    alpha, _ = normalize_lines(direction + 0.5 * math.pi, np.zeros(len(direction)))
    c, s = np.cos(alpha), np.sin(alpha)
    d = a[:, 0] * c + a[:, 1] * s
    ua = -a[:, 0] * s + a[:, 1] * c
    ub = -b[:, 0] * s + b[:, 1] * c
    seg_line, line_alpha, line_d, line_uc, line_length, line_span, line_spread = (
        _reference_lines(a, b, alpha, d, merge_angle, merge_distance)
    )
    samples, sample_seg = _visibility_samples(field_map, sample_step)
    pair_a, pair_b, pair_delta = _line_pairs(line_alpha, min_pair_angle)
    walls = field_map.seg_blocks_sight
    return ReferenceMap(
        field_map=field_map,
        seg_alpha=alpha,
        seg_d=d,
        seg_u0=np.minimum(ua, ub),
        seg_u1=np.maximum(ua, ub),
        seg_line=seg_line,
        line_alpha=line_alpha,
        line_d=line_d,
        line_uc=line_uc,
        line_length=line_length,
        line_span=line_span,
        line_spread=line_spread,
        wall_a=a[walls].copy(),
        wall_b=b[walls].copy(),
        wall_seg=np.flatnonzero(walls).astype(np.intp),
        samples=samples,
        sample_seg=sample_seg,
        pair_a=pair_a,
        pair_b=pair_b,
        pair_delta=pair_delta,
        bounds=field_map.bounds(),
    )


def predict_lines(ref: ReferenceMap, pose: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The reference lines as seen from ``pose``, ``base`` frame, not normalized.

    Parameters
    ----------
    ref : ReferenceMap
    pose : ndarray, shape (3,) or (H, 3)
        Robot pose(s) in the ``field`` frame, metres and radians.

    Returns
    -------
    theta, rho : ndarray, shape (G,) or (H, G)
        ``alpha - phi`` (radians, not wrapped) and ``d - x cos alpha - y sin alpha`` metres.
    """
    p = np.asarray(pose, dtype=np.float64)
    x, y, phi = p[..., 0, None], p[..., 1, None], p[..., 2, None]
    theta = ref.line_alpha - phi
    rho = ref.line_d - x * np.cos(ref.line_alpha) - y * np.sin(ref.line_alpha)
    return theta, rho


def visible_segments(ref: ReferenceMap, position: FloatArray, max_range: float) -> BoolArray:
    """Which segments have a sample in sight from ``position`` (compiled:
    :func:`localizers.hough._track_kernels.visible_kernel`).

    A sample is in sight when it is within ``max_range`` and no wall other than its own
    segment crosses the open segment from ``position`` to it. Only the samples and the
    walls within ``max_range`` are tested (a large built map has hundreds of walls).

    Parameters
    ----------
    ref : ReferenceMap
    position : ndarray, shape (2,)
        The sensor's position in the ``field`` frame, metres.
    max_range : float
        Metres.

    Returns
    -------
    ndarray of bool, shape (S,)
    """
    from localizers.hough import _track_kernels as tk  # numba: loaded on first use only

    check_shape("position", np.asarray(position)[:2], (2,))
    out: BoolArray = tk.visible_kernel(
        *visible_arrays(ref), np.asarray(position, dtype=np.float64), float(max_range)
    )
    return out


def kernel_arrays(ref: ReferenceMap) -> tuple[NDArray[np.generic], ...]:
    """The map's arrays as the compiled kernels take them
    (:mod:`localizers.hough._track_kernels`):
    ``(line_alpha, line_d, line_uc, line_span, line_spread, seg_alpha, seg_u0, seg_u1,
    seg_line)``."""
    return (
        ref.line_alpha,
        ref.line_d,
        ref.line_uc,
        ref.line_span,
        ref.line_spread,
        ref.seg_alpha,
        ref.seg_u0,
        ref.seg_u1,
        np.asarray(ref.seg_line, dtype=np.int64),
    )


def visible_arrays(
    ref: ReferenceMap,
) -> tuple[FloatArray, NDArray[np.int64], FloatArray, FloatArray, NDArray[np.int64], int]:
    """The map's arguments of the compiled visibility test
    (:func:`localizers.hough._track_kernels.visible_kernel`, before the position and the
    range):
    ``(samples, sample_seg, wall_a, wall_b, wall_seg, n_segments)``."""
    return (
        ref.samples,
        np.asarray(ref.sample_seg, dtype=np.int64),
        ref.wall_a,
        ref.wall_b,
        np.asarray(ref.wall_seg, dtype=np.int64),
        len(ref.seg_alpha),
    )
