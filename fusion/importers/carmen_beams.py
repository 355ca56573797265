"""What a CARMEN log's laser scans say about the laser: no-return value, stuck beams, offsets.

The importer surveys the scans before converting them (:mod:`fusion.importers.carmen`);
this module holds the decisions made from the ranges alone, each a plain function of
numpy arrays:

- :func:`detect_max_range`: the reading a log writes for "no return". Lasers write it
  as one value (or a tight cluster of values) at the top of the log's ranges: SICKs in
  centimetre mode 81.83 or 81.91 m, in millimetre mode 32.767 m and the error codes just
  below it; some converters 50 m or a noisy 51.1-51.2 m. Found as a spike: the readings
  within 1 % of the log's largest reading outnumber, ten times over (and are ten at
  least), the readings of an equally wide band of the 10 % below it; or no reading lies
  in the 30 % below them (a short log's few no-returns, far above every return).
- :func:`stuck_beams`: beams that read one value in nearly every scan while their
  neighbours do not (a padding beam: one log's 181st beam reads 50.0 m in every scan).
- :func:`estimate_offsets`: the rotation of the beams (``beam_offset``) and the
  laser's position ahead of the pose (``forward``) that make scans a few poses apart
  agree best at their corrected poses. A beam rotation ``d`` turns scan ``j`` seen from
  scan ``i`` by nothing but moves it by ``R(-d) t - t`` (``t`` the translation between
  the poses, in ``i``'s frame): scans taken while driving disagree across the direction
  of travel by ``|t| d``. A forward offset ``f`` moves it by ``(R(dth) - I) (f, 0)``:
  scans taken while turning disagree. Each is one parameter shared by a sample of pairs
  of scans a few poses apart, found by Gauss-Newton on the point-to-line distances
  (Huber) of scan ``j``'s wall points to scan ``i``'s, each pair with its own small
  rotation (the poses' heading errors) eliminated; its standard error is a block
  jackknife over the pairs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from fusion.geometry import wrap_angle_array
from fusion.types import FloatArray

__all__ = [
    "MaxRange",
    "OffsetEstimate",
    "OffsetSearch",
    "ScanSample",
    "detect_max_range",
    "estimate_offsets",
    "significant",
    "stuck_beams",
]


@dataclass(frozen=True, slots=True)
class MaxRange:
    """The log's no-return reading.

    Attributes
    ----------
    value : float
        The most frequent reading of the spike (metres); ``inf`` when the log has none.
    cutoff : float
        Readings at or above it are no-returns (the lowest reading of the spike); ``inf``
        when there is none.
    count : int
        Readings in the spike.
    """

    value: float
    cutoff: float
    count: int


def detect_max_range(ranges: FloatArray, band: float = 0.01, ratio: float = 10.0) -> MaxRange:
    """The no-return reading of a log from its ranges (any shape; metres).

    Parameters
    ----------
    ranges : ndarray
        Readings of many scans; ``<= 0`` and non-finite ones are ignored.
    band : float
        The spike's relative width: readings within ``band`` of the largest.
    ratio : float
        How many times denser than the 10 % below it the spike must be.

    Returns
    -------
    MaxRange
        ``inf`` values when no spike stands out (every reading is then a return).
    """
    r = np.asarray(ranges, dtype=np.float64).ravel()
    r = r[np.isfinite(r) & (r > 0.0)]
    none = MaxRange(math.inf, math.inf, 0)
    if len(r) == 0:
        return none
    top = float(r.max())
    lo = top * (1.0 - band)
    spike = r[r >= lo]
    below = np.count_nonzero((r >= top * (1.0 - 11.0 * band)) & (r < lo)) / 10.0
    gap = not np.any((r >= 0.7 * top) & (r < lo))
    if not gap and (len(spike) < 10 or len(spike) < ratio * max(below, 1.0)):
        return none
    vals, counts = np.unique(np.round(spike, 4), return_counts=True)
    return MaxRange(float(vals[int(np.argmax(counts))]), float(spike.min()), len(spike))


def stuck_beams(
    scans: FloatArray, share: float = 0.9, neighbour_share: float = 0.5
) -> NDArray[np.int64]:
    """Indices of the beams that read one value in nearly every scan, unlike their neighbours.

    Parameters
    ----------
    scans : ndarray, shape (m, n)
        The ranges of ``m`` scans of ``n`` beams.
    share : float
        A beam is stuck when its most frequent reading fills this share of the scans...
    neighbour_share : float
        ...and the most frequent readings of the beams next to it fill less than this.

    Returns
    -------
    ndarray of int
        Beam indices (empty when fewer than 20 scans: too few to tell).
    """
    m, n = scans.shape
    if m < 20:
        return np.zeros(0, dtype=np.int64)
    srt = np.sort(scans, axis=0)
    # the longest run of equal values down each column is its modal share
    same = np.diff(srt, axis=0) == 0.0
    best = np.zeros(n, dtype=np.int64)
    run = np.zeros(n, dtype=np.int64)
    for row in same:  # m rows of n booleans: a loop over scans, not over points
        run = np.where(row, run + 1, 0)
        best = np.maximum(best, run)
    modal = (best + 1) / m
    left = np.concatenate([[0.0], modal[:-1]])
    right = np.concatenate([modal[1:], [0.0]])
    stuck = (modal >= share) & (np.maximum(left, right) < neighbour_share)
    return np.flatnonzero(stuck).astype(np.int64)


@dataclass(frozen=True, slots=True)
class ScanSample:
    """Scans with their corrected poses, for :func:`estimate_offsets`.

    Attributes
    ----------
    ranges : ndarray, shape (m, n)
        Readings (metres); no-returns already set to ``nan``.
    poses : ndarray, shape (m, 3)
        The scans' poses (field frame), in time order.
    bearings : ndarray, shape (n,)
        The beams' bearings with no offset (radians).
    """

    ranges: FloatArray
    poses: FloatArray
    bearings: FloatArray


@dataclass(frozen=True, slots=True)
class OffsetSearch:
    """How :func:`estimate_offsets` searches.

    Attributes
    ----------
    max_beam_deg : float
        The beam offset's estimate is clipped to ``-max .. +max`` degrees.
    max_forward_m : float
        The forward offset's estimate is clipped to ``-max .. +max`` metres.
    pairs : int
        Pairs of scans scored (at most).
    max_points : float
        Readings beyond this (metres) are left out: far points carry the poses' heading
        error times their range.
    reach_m : float
        A point farther than this from the other scan is not paired.
    huber_m : float
        The point-to-line residual's Huber width.
    min_move_m, max_move_m : float
        Pairs for the beam offset: translation between the poses.
    min_turn_deg : float
        Pairs for the forward offset: rotation between the poses at least this.
    max_gap : int
        Scans at most this many apart are paired.
    """

    max_beam_deg: float = 1.0
    max_forward_m: float = 0.5
    pairs: int = 200
    max_points: float = 20.0
    reach_m: float = 0.3
    huber_m: float = 0.03
    min_move_m: float = 0.5
    max_move_m: float = 4.0
    min_turn_deg: float = 10.0
    max_gap: int = 30


@dataclass(frozen=True, slots=True)
class OffsetEstimate:
    """What :func:`estimate_offsets` found.

    Attributes
    ----------
    beam : float
        The beam offset, radians (counter-clockwise); 0 when no pair could be scored.
    forward : float
        The laser's position ahead of the pose, metres; 0 when no pair could be scored.
    beam_pairs, forward_pairs : int
        Pairs of scans scored for each.
    beam_se, forward_se : float
        Standard errors (radians, metres), a block jackknife over the pairs; ``inf``
        when fewer than three pairs could be scored.
    """

    beam: float
    forward: float
    beam_pairs: int
    forward_pairs: int
    beam_se: float
    forward_se: float


@dataclass(frozen=True, slots=True)
class _Pair:
    tree: cKDTree
    normals: FloatArray  # (k, 2) of the reference scan's points
    ref: FloatArray  # (k, 2) reference points, in its own frame
    pts: FloatArray  # (q, 2) the other scan's points turned into the reference's axes
    t: FloatArray  # (2,) translation between the poses, reference frame
    rot: FloatArray  # (2, 2) rotation between the poses


def _points(ranges: FloatArray, bearings: FloatArray, cap: float) -> tuple[FloatArray, FloatArray]:
    """The points (k, 2) of one scan that lie on a straight stretch, and its normals (k, 2).

    A point is kept when it and its three neighbours on each side along the scan are
    returns within ``max(0.2 m, 6 r step)`` of it (``step`` the beams' spacing) and fit
    a line within 3 cm (RMS; some logs print ranges to 5 cm): walls, not clutter or
    corners. Its normal is the principal axis of least spread of those seven points.
    """
    w = 3
    ok = np.isfinite(ranges) & (ranges < cap)
    r = np.where(ok, ranges, 0.0)
    xy = np.column_stack([r * np.cos(bearings), r * np.sin(bearings)])
    n = len(r)
    if n < 2 * w + 1:
        return np.zeros((0, 2)), np.zeros((0, 2))
    win = np.lib.stride_tricks.sliding_window_view(xy, 2 * w + 1, axis=0)  # (n-2w, 2, 7)
    okw = np.lib.stride_tricks.sliding_window_view(ok, 2 * w + 1).all(axis=1)
    centre = xy[w:n - w]
    d = win - centre[:, :, None]
    step = abs(float(bearings[1] - bearings[0]))
    reach = np.maximum(0.2, 6.0 * step * r[w:n - w])
    near = (np.hypot(d[:, 0], d[:, 1]) < reach[:, None]).all(axis=1)
    mean = win.mean(axis=2)
    c = win - mean[:, :, None]
    sxx = (c[:, 0] ** 2).mean(axis=1)
    syy = (c[:, 1] ** 2).mean(axis=1)
    sxy = (c[:, 0] * c[:, 1]).mean(axis=1)
    # smallest eigenvalue of [[sxx, sxy], [sxy, syy]] and its eigenvector
    half = 0.5 * (sxx + syy)
    rad = np.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2)
    lam = half - rad
    ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the largest spread
    nrm = np.column_stack([-np.sin(ang), np.cos(ang)])
    good = okw & near & (lam < 0.03**2)
    return centre[good], nrm[good]


def _pair(sample: ScanSample, i: int, j: int, cap: float) -> _Pair | None:
    ref, nrm = _points(sample.ranges[i], sample.bearings, cap)
    oth, _ = _points(sample.ranges[j], sample.bearings, cap)
    if len(ref) < 30 or len(oth) < 30:
        return None
    pi, pj = sample.poses[i], sample.poses[j]
    c, s = math.cos(pi[2]), math.sin(pi[2])
    d = pj[:2] - pi[:2]
    t = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    dth = pj[2] - pi[2]
    rot = np.array([[math.cos(dth), -math.sin(dth)], [math.sin(dth), math.cos(dth)]])
    return _Pair(cKDTree(ref), nrm, ref, oth @ rot.T, t, rot)


ShiftOf = Callable[["_Pair", float], FloatArray]
"""The shift of a pair's points for one value of the searched offset."""


def _pick(poses: FloatArray, cfg: OffsetSearch, turning: bool) -> list[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j <= i + max_gap``, spread over the log.

    For the beam offset, ``j`` is the farthest scan within ``min_move_m .. max_move_m``
    whose heading differs by less than ``min_turn_deg``; for the forward offset, the
    first that has turned by ``min_turn_deg`` within ``max_move_m``.
    """
    m = len(poses)
    gaps = np.arange(1, cfg.max_gap + 1)
    i = np.arange(m)[:, None]
    j = np.minimum(i + gaps[None, :], m - 1)
    d = np.hypot(poses[j, 0] - poses[i, 0], poses[j, 1] - poses[i, 1])
    turn = np.abs(wrap_angle_array(poses[j, 2] - poses[i, 2]))
    real = j > i
    small = np.radians(cfg.min_turn_deg)
    if turning:
        ok = real & (turn >= small) & (d <= cfg.max_move_m)
        first = np.argmax(ok, axis=1)
        rows = np.flatnonzero(ok.any(axis=1))
        found = [(int(r), int(j[r, first[r]])) for r in rows]
    else:
        ok = real & (turn < small) & (d >= cfg.min_move_m) & (d <= cfg.max_move_m)
        far = np.argmax(np.where(ok, d, -1.0), axis=1)
        rows = np.flatnonzero(ok.any(axis=1))
        found = [(int(r), int(j[r, far[r]])) for r in rows]
    if len(found) > cfg.pairs:
        keep = np.linspace(0, len(found) - 1, cfg.pairs).round().astype(int)
        found = [found[k] for k in keep]
    return found


def _solve(pairs: list[_Pair], shift_of: ShiftOf, cfg: OffsetSearch) -> tuple[float, float]:
    """The offset shared by the pairs, and its standard error (Gauss-Newton, Huber).

    Each pair also gets its own small rotation (the poses' heading errors), eliminated in
    closed form; each round pairs the points again at the current estimate. The
    standard error comes from the spread of the pairs' own estimates.
    """
    v = 0.0
    rot = np.zeros(len(pairs))
    eps = 1e-4
    se = math.inf
    for _ in range(5):
        num = np.zeros(len(pairs))
        den = np.zeros(len(pairs))
        he = np.zeros(len(pairs))
        gh = np.zeros(len(pairs))
        hh = np.ones(len(pairs))
        for k, p in enumerate(pairs):
            c, s = math.cos(rot[k]), math.sin(rot[k])
            q = p.pts @ np.array([[c, s], [-s, c]])  # turned by the pair's rotation
            sh = shift_of(p, v)
            dist, idx = p.tree.query(q + sh, distance_upper_bound=cfg.reach_m)
            hit = np.isfinite(dist)
            if np.count_nonzero(hit) < 20:
                continue
            qn = q[hit]
            nrm = p.normals[idx[hit]]
            e = np.einsum("ij,ij->i", qn + sh - p.ref[idx[hit]], nrm)
            g = nrm @ ((shift_of(p, v + eps) - sh) / eps)
            h = nrm[:, 1] * qn[:, 0] - nrm[:, 0] * qn[:, 1]  # n . (J q), J a quarter turn
            w = np.minimum(1.0, cfg.huber_m / np.maximum(np.abs(e), 1e-12))
            hh[k] = float(np.sum(w * h * h))
            gh[k] = float(np.sum(w * g * h))
            he[k] = float(np.sum(w * h * e))
            # the pair's rotation eliminated: Schur complement of the 2x2 normal equations
            num[k] = -(float(np.sum(w * g * e)) - gh[k] * he[k] / hh[k])
            den[k] = float(np.sum(w * g * g)) - gh[k] * gh[k] / hh[k]
        total = float(den.sum())
        if total <= 0.0:
            return 0.0, math.inf
        step = float(num.sum()) / total
        v += step
        used = den > 0.0
        rot[used] += -(he[used] + gh[used] * step) / hh[used]
        se = _jackknife(num, den)
    return v, se


def _jackknife(num: FloatArray, den: FloatArray, blocks: int = 10) -> float:
    """Standard error of ``sum(num) / sum(den)`` by the delete-a-block jackknife.

    The pairs are in time order and neighbouring pairs share scans (and the poses'
    errors), so they are left out in ``blocks`` contiguous blocks, not one by one.
    """
    b = min(blocks, int(np.count_nonzero(den > 0.0)))
    if b < 3:
        return math.inf
    parts = np.array_split(np.arange(len(num)), b)
    tn, td = float(num.sum()), float(den.sum())
    est = np.array([(tn - num[ix].sum()) / (td - den[ix].sum()) for ix in parts])
    return float(math.sqrt((b - 1) / b * float(np.sum((est - est.mean()) ** 2))))


def estimate_offsets(sample: ScanSample, cfg: OffsetSearch | None = None) -> OffsetEstimate:
    """The beam offset and the laser's forward offset that make the scans agree best.

    Parameters
    ----------
    sample : ScanSample
        Scans in time order with their poses.
    cfg : OffsetSearch, optional

    Returns
    -------
    OffsetEstimate
        The beam offset is estimated with no forward offset, then the forward offset with
        the beam offset found.
    """
    cfg = cfg or OffsetSearch()

    def beam_shift(p: _Pair, d: float) -> FloatArray:
        c, s = math.cos(d), math.sin(d)
        return np.array([c * p.t[0] + s * p.t[1], -s * p.t[0] + c * p.t[1]])

    pairs = [p for i, j in _pick(sample.poses, cfg, turning=False)
             if (p := _pair(sample, i, j, cfg.max_points)) is not None]
    beam, beam_se = _solve(pairs, beam_shift, cfg) if pairs else (0.0, math.inf)
    beam = float(np.clip(beam, -math.radians(cfg.max_beam_deg), math.radians(cfg.max_beam_deg)))

    cb, sb = math.cos(beam), math.sin(beam)
    back = np.array([[cb, sb], [-sb, cb]])  # R(-beam)

    def fwd_shift(p: _Pair, f: float) -> FloatArray:
        # the laser at (f, 0) of each pose: the other scan's points move by
        # R(dth) (f, 0) - (f, 0), seen from the reference laser
        return np.asarray(back @ (p.t + p.rot[:, 0] * f - np.array([f, 0.0])))

    turned = [p for i, j in _pick(sample.poses, cfg, turning=True)
              if (p := _pair(sample, i, j, cfg.max_points)) is not None]
    forward, fwd_se = _solve(turned, fwd_shift, cfg) if turned else (0.0, math.inf)
    forward = float(np.clip(forward, -cfg.max_forward_m, cfg.max_forward_m))
    return OffsetEstimate(beam, forward, len(pairs), len(turned), beam_se, fwd_se)


def significant(sample: ScanSample, est: OffsetEstimate, cfg: OffsetSearch | None = None) -> bool:
    """Whether the beam offset ``est`` (of ``sample``) is to be applied.

    It must be at least three standard errors from 0 with a standard error of at most
    0.1 deg, and the estimates of the even and of the odd scans alone must each lie at
    least two of their standard errors from 0 on the same side: on the real logs the
    estimate moves by more than its jackknife error when the pairs are chosen from
    other scans (Freiburg 079: +0.11 deg from all scans, -0.14 and -0.10 from either
    half), so one estimate alone is not trusted.
    """
    if not (abs(est.beam) >= 3.0 * est.beam_se and est.beam_se <= math.radians(0.1)):
        return False
    for half in (0, 1):
        sub = ScanSample(sample.ranges[half::2], sample.poses[half::2], sample.bearings)
        h = estimate_offsets(sub, cfg)
        if not (h.beam * est.beam > 0.0 and abs(h.beam) >= 2.0 * h.beam_se):
            return False
    return True
