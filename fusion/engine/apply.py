"""A report's constraint merged into the filter as the decision's merge spec says.

Each component (x, y, heading) has its own merge method; components that share one are
merged together, heading first, as the paper corrects it. :func:`merge_by_spec` computes
the merge without touching the filter (the gates look at the correction first), and
:func:`commit` writes it.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from fusion.ekf import PoseEKF
from fusion.engine.hypotheses import close
from fusion.engine.info import StepInfo
from fusion.engine.options import EngineOptions
from fusion.geometry import wrap_angle
from fusion.merge import MergeMethod, chi2_as_improbable, constraint_of, merge
from fusion.types import Constraint, FloatArray, Report
from rules.decision import Gate, MergeSpec

__all__ = [
    "DEFAULT_GATE",
    "DEFAULT_SPEC",
    "GateInput",
    "Trial",
    "commit",
    "gate_and_merge",
    "heading_reference",
    "merge_by_spec",
    "merge_groups",
    "pose_reference",
]

DEFAULT_SPEC = MergeSpec()
"""The merge of a localizer the decision names no spec for (frozen: shared)."""

DEFAULT_GATE = Gate()
"""The gate of a localizer the decision names no gate for (frozen: shared)."""


@lru_cache(maxsize=64)
def merge_groups(spec: MergeSpec) -> tuple[tuple[MergeMethod, tuple[str, ...]], ...]:
    """Components grouped by merge method, heading first (as the paper corrects it).

    Cached: a spec is frozen, and the rules use a handful of them."""
    order: dict[MergeMethod, list[str]] = {}
    for comp in ("theta", "x", "y"):
        order.setdefault(getattr(spec, comp), []).append(comp)
    return tuple((method, tuple(comps)) for method, comps in order.items())


class Trial(NamedTuple):
    """A merge computed but not yet written into the filter (:func:`merge_by_spec`).

    Attributes
    ----------
    pose : ndarray, shape (3,)
        The estimate after the merge.
    cov : ndarray, shape (3, 3)
        Its covariance.
    correction : ndarray, shape (3,)
        ``pose - mean``, heading wrapped.
    mahalanobis2 : float
        The squared Mahalanobis distance of the constraint's innovation against the
        estimate before the merge, under ``H P H^T + R``.
    """

    pose: FloatArray
    cov: FloatArray
    correction: FloatArray
    mahalanobis2: float


def merge_by_spec(mean: FloatArray, cov: FloatArray, c: Constraint,
                  spec: MergeSpec) -> Trial | None:
    """Merge ``c`` into ``(mean, cov)`` per the spec's per-component methods.

    Components with different methods are merged group by group, heading first. Returns
    the merge as a :class:`Trial`, or None when nothing could be applied (gate, singular
    geometry). The state is not touched: the caller commits it (see :func:`commit`).
    """
    # merge() never writes into its inputs and returns new arrays: no copies needed
    groups = merge_groups(spec)
    if len(groups) == 1:  # one method for every component (the usual spec)
        method, comps = groups[0]
        r = merge(mean, cov, c, method, components=comps, factor=spec.factor)
        # its correction is the pose - mean computed below, the same float operations
        return Trial(r.pose, r.cov, r.correction, r.mahalanobis2) if r.applied else None
    pose, P = mean, cov
    changed = False
    d2: float | None = None
    for method, comps in groups:
        r = merge(pose, P, c, method, components=comps, factor=spec.factor)
        # the first group's innovation is the whole constraint's against the estimate
        d2 = r.mahalanobis2 if d2 is None else d2
        if r.applied:
            pose, P = r.pose, r.cov
            changed = True
    if not changed or d2 is None:
        return None
    # pose - mean, heading wrapped, in plain floats (the same float64 subtractions)
    (p0, p1, p2), (m0, m1, m2) = pose.tolist(), mean.tolist()
    corr = np.array([p0 - m0, p1 - m1, wrap_angle(p2 - m2)])
    return Trial(pose, P, corr, d2)


def commit(ekf: PoseEKF, c: Constraint, spec: MergeSpec, merged: Trial) -> None:
    """Write a merge into the filter. A spec that is ``ekf`` on all three components goes
    through filterpy's update (:meth:`PoseEKF.update_constraint`), which computes what
    ``fusion.merge.merge(..., "ekf")`` did (tests/engine/test_merge.py checks the two agree);
    the others are written back as they were computed."""
    if spec.x == spec.y == spec.theta == "ekf" and ekf.update_constraint(c).accepted:
        return
    ekf.reset(merged.pose, merged.cov)


@dataclass(frozen=True, slots=True)
class GateInput:
    """A report to merge after its gate: the localizer, its report and the report's
    constraint (built once by the caller, :func:`fusion.merge.constraint_of`), and the
    decision's merge spec and gate for it."""

    name: str
    report: Report
    constraint: Constraint
    spec: MergeSpec
    gate: Gate


def gate_and_merge(ekf: PoseEKF, pending: dict[str, tuple[FloatArray, int]], g: GateInput,
                   opts: EngineOptions, info: StepInfo) -> str:
    """Merge ``g.constraint`` into ``ekf`` after its gate: ``applied``, ``pending`` (a
    large correction waiting for confirmations, kept in ``pending``), ``held`` (an
    improbable one waiting so) or ``refused`` (the reason in ``info.refused``; an applied
    merge is named in ``info.applied``)."""
    name, rep, c, spec, gate = g.name, g.report, g.constraint, g.spec, g.gate
    mean, cov = ekf.mean, ekf.cov
    trial = merge_by_spec(mean, cov, c, spec)
    if trial is None:
        info.refused[name] = "refused by the merge (gate or singular)"
        return "refused"
    corr = trial.correction
    cx, cy, ct = corr.tolist()
    dist = math.hypot(cx, cy)
    turn = abs(math.degrees(ct))
    large = (gate.max_correction_m is not None and dist > gate.max_correction_m) or (
        gate.max_correction_deg is not None and turn > gate.max_correction_deg)
    # where the rules gate a localizer, a measurement the estimate finds improbable is a
    # large correction too, however little the optimal gain moves the estimate: a fix
    # that is precise across the direction it is wrong in pulls the estimate off by a
    # fraction of its error. A gate the rules did not set (no limit, no confirmations:
    # trust-all, a heading merged ungated) stays open
    d2 = trial.mahalanobis2
    k = len(c.z)
    gated = (gate.max_correction_m is not None or gate.max_correction_deg is not None
             or gate.confirmations > 0)
    improbable = (gated and not large and opts.improbable_sigmas is not None
                  and 1 <= k <= 3 and math.isfinite(d2)
                  and d2 > chi2_as_improbable(opts.improbable_sigmas, k))
    if large or improbable:
        what = (f"large correction {dist:.2f} m / {turn:.1f} deg" if large else
                f"improbable correction (Mahalanobis^2 {d2:.1f}, beyond "
                f"{opts.improbable_sigmas:g} sigma)")
        if gate.confirmations <= 0:
            pending.pop(name, None)
            info.refused[name] = f"{what.removeprefix('large ')} over the gate"
            return "refused"
        # the pose the report says (a partial one: the merge's, in the field frame)
        target = rep.pose.to_array() if rep.pose is not None else trial.pose
        prev = pending.get(name)
        count = 1
        if prev is not None and close(prev[0], target, opts.consistent_m,
                                       opts.consistent_deg):
            count = prev[1] + 1
        if count < gate.confirmations + 1:
            pending[name] = (target, count)
            info.refused[name] = f"{what}: {count} of {gate.confirmations + 1} confirmations"
            # an improbable fix is still a sample of the odometry's noise (the prior may
            # be too tight); a large jump is not
            return "held" if improbable else "pending"
        pending.pop(name, None)
    else:
        pending.pop(name, None)
    commit(ekf, c, spec, trial)
    info.applied.append(name)
    return "applied"


def heading_reference(reports: Mapping[str, Report], applied: Sequence[str],
                      learners: Collection[str]) -> tuple[str, float, float] | None:
    """The heading measured by one of the cycle's applied reports, as ``(name, heading
    rad, variance rad^2)``: the row of the constraint it was merged by
    (:func:`fusion.merge.constraint_of`) that observes the heading alone (``[0, 0, 1]``; a
    full fix's, or a partial one's along parallel lines), of smallest positive variance,
    among the reports of localizers not in ``learners`` (those that learn from it:
    :class:`~localizers.base.HeadingReferenced`); None without one."""
    best: tuple[str, float, float] | None = None
    for name in applied:
        rep = reports.get(name)
        c = None if name in learners or rep is None else constraint_of(rep)
        if c is None:
            continue
        angular = c.angular.tolist()
        for i, row in enumerate(c.H.tolist()):
            if angular[i] and row == [0.0, 0.0, 1.0]:
                var = float(c.R[i, i])
                heading = float(c.z[i])
                if 0.0 < var < math.inf and math.isfinite(heading) and (
                        best is None or var < best[2]):
                    best = (name, heading, var)
    return best


def pose_reference(reports: Mapping[str, Report], applied: Sequence[str],
                   learners: Collection[str]) -> tuple[str, FloatArray, FloatArray] | None:
    """The full pose fix among the cycle's applied reports (the constraint it was merged
    by observes x, y and the heading: ``H = I``), of smallest position variance, as
    ``(name, pose (3,), covariance (3, 3))``, among the reports of localizers not in
    ``learners`` (:class:`~localizers.base.PoseReferenced`); None without one."""
    best: tuple[str, FloatArray, FloatArray] | None = None
    best_var = math.inf
    for name in applied:
        rep = reports.get(name)
        c = None if name in learners or rep is None else constraint_of(rep)
        if c is None or c.H.tolist() != _IDENTITY:
            continue
        var = float(c.R[0, 0] + c.R[1, 1])
        if 0.0 < var < best_var and all(map(math.isfinite, c.z.tolist())) and all(
                math.isfinite(v) for row in c.R.tolist() for v in row):
            best, best_var = (name, c.z, c.R), var
    return best


_IDENTITY = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
"""A full fix's measurement matrix, as ``tolist`` gives it (plain floats: cheaper to
compare per cycle than numpy's)."""
