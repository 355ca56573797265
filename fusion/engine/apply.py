"""A report's constraint merged into the filter as the decision's merge spec says.

Each component (x, y, heading) has its own merge method; components that share one are
merged together, heading first, as the paper corrects it. :func:`merge_by_spec` computes
the merge without touching the filter (the gates look at the correction first), and
:func:`commit` writes it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from fusion.ekf import PoseEKF
from fusion.geometry import wrap_angle
from fusion.merge import MergeMethod, merge
from fusion.types import Constraint, FloatArray
from rules.decision import Gate, MergeSpec

__all__ = ["DEFAULT_GATE", "DEFAULT_SPEC", "commit", "merge_by_spec", "merge_groups"]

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


def merge_by_spec(
    mean: FloatArray,
    cov: FloatArray,
    c: Constraint,
    spec: MergeSpec,
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """Merge ``c`` into ``(mean, cov)`` per the spec's per-component methods.

    Components with different methods are merged group by group, heading first. Returns
    the new pose (3,), covariance (3, 3) and the correction (3,, heading wrapped), or None
    when nothing could be applied (gate, singular geometry). The state is not touched: the
    caller commits it (see :func:`commit`).
    """
    # merge() never writes into its inputs and returns new arrays: no copies needed
    groups = merge_groups(spec)
    if len(groups) == 1:  # one method for every component (the usual spec)
        method, comps = groups[0]
        r = merge(mean, cov, c, method, components=comps, factor=spec.factor)
        # its correction is the pose - mean computed below, the same float operations
        return (r.pose, r.cov, r.correction) if r.applied else None
    pose, P = mean, cov
    changed = False
    for method, comps in groups:
        r = merge(pose, P, c, method, components=comps, factor=spec.factor)
        if r.applied:
            pose, P = r.pose, r.cov
            changed = True
    if not changed:
        return None
    # pose - mean, heading wrapped, in plain floats (the same float64 subtractions)
    (p0, p1, p2), (m0, m1, m2) = pose.tolist(), mean.tolist()
    corr = np.array([p0 - m0, p1 - m1, wrap_angle(p2 - m2)])
    return pose, P, corr


def commit(ekf: PoseEKF, c: Constraint, spec: MergeSpec,
            merged: tuple[FloatArray, FloatArray, FloatArray]) -> None:
    """Write a merge into the filter. A spec that is ``ekf`` on all three components goes
    through filterpy's update (:meth:`PoseEKF.update_constraint`), which computes what
    ``fusion.merge.merge(..., "ekf")`` did (tests/engine/test_merge.py checks the two agree);
    the others are written back as they were computed."""
    if spec.x == spec.y == spec.theta == "ekf" and ekf.update_constraint(c).accepted:
        return
    ekf.reset(merged[0], merged[1])

