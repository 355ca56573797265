"""Observations matched to map landmarks.

An observation (``base`` frame: a bearing, maybe a range, maybe an ``id``, a colour or a
corner shape) is associated with a map landmark (``field`` frame):

1. by ``id`` when the observation has one (its kind must agree);
2. else by kind, colour and corner shape: an observation compatible with exactly one map
   landmark takes it;
3. else, in ``track`` mode, by the nearest prediction under the prior (Mahalanobis
   distance of the bearing, and range, innovation with the prior's covariance),
   gated at ``gate_sigma``; two landmarks inside the gate make the cycle ``ambiguous``
   (:func:`associate`);
4. in ``global`` mode, every consistent assignment (no landmark used twice) is listed,
   at most ``max_hypotheses`` of them (:func:`_assignments`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import wrap_angle
from fusion.types import Estimate, FieldMap, LandmarkObservation, finite_array
from localizers.landmarks.config import LandmarksConfig
from localizers.landmarks.triangulation import _Q_FLOOR, _obs_arrays

__all__ = ["Association", "associate", "compatible"]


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


def compatible(observations: Sequence[LandmarkObservation], field_map: FieldMap
               ) -> NDArray[np.bool_]:
    """(n, L) mask: observation i may be map landmark j (id, kind, colour, shape).

    A known id must be the landmark's, the kinds equal, and a colour or shape known on
    both sides equal (the test of :func:`associate`). A loop over the pairs: a cycle sees a
    few landmarks of a map of a few, and string comparisons in Python cost less than
    numpy's string arrays."""
    rows = _compatible_rows(observations, field_map)
    return np.array(rows, dtype=bool).reshape(len(observations), len(field_map.landmarks))


def _compatible_rows(observations: Sequence[LandmarkObservation], field_map: FieldMap
                     ) -> list[list[bool]]:
    """:func:`compatible` as lists of bools."""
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
    :func:`~localizers.landmarks.localizer._observations` keep finite numbers only, maps
    are validated); they can from a direct call, a non-finite or indefinite prior, or an
    extreme configuration.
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
