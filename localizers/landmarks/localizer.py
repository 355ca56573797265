"""The landmarks localizer: one cycle's observations to a pose report, and ``fusion locate``.

In ``track`` mode the observations are associated around the prior, brought back to the
record's time with odometry (:func:`~localizers.landmarks.association.associate`), and
triangulated, dropping the
worst-fitting one while the rest disagree; in ``global`` mode every consistent assignment
is tried (:mod:`localizers.landmarks.global_search`). :func:`locate_from_snapshot` is the
entry point of ``fusion locate``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from fusion.geometry import angle_diff, compose, inverse, wrap_angle, wrap_angle_array
from fusion.types import (
    CompassRecord,
    Constraint,
    Estimate,
    FieldMap,
    FloatArray,
    LandmarkObservation,
    LandmarksRecord,
    MatchEvidence,
    Pose,
    QualityValue,
    Record,
    Report,
    ReportStatus,
)
from localizers.base import LocalizerInput, MatchMode, backend_entry
from localizers.landmarks.association import associate, compatible
from localizers.landmarks.config import GDOP_SINGULAR, QUALITY, LandmarksConfig
from localizers.landmarks.global_search import search_global
from localizers.landmarks.noise_learn import LandmarksNoise
from localizers.landmarks.triangulation import Fix, solve

__all__ = ["LEARN_EVERY", "LandmarksBackend", "LandmarksLocalizer", "locate_from_snapshot"]

LEARN_EVERY = 4
"""Once the noise is learnt, one record in this many at a pose reference is learnt from."""


def _observations(records: Sequence[Record]) -> tuple[float | None, list[LandmarkObservation]]:
    """The observations of the latest landmarks records (all those with the latest ``t``)."""
    recs = [r for r in records if isinstance(r, LandmarksRecord)]
    if not recs:
        return None, []
    t = max(r.t for r in recs)
    obs = [o for r in recs if r.t == t for o in r.observations
           if math.isfinite(o.bearing) and (o.range is None or math.isfinite(o.range))]
    return t, obs


def _move(fix_pose: FloatArray, cov: FloatArray, motion: FloatArray
          ) -> tuple[FloatArray, FloatArray]:
    """Bring ``field_T_base(t_rec)`` to the cycle: ``pose (+) motion``, cov ``G C G^T``."""
    pose = compose(fix_pose, motion)
    c, s = math.cos(float(fix_pose[2])), math.sin(float(fix_pose[2]))
    ux, uy = float(motion[0]), float(motion[1])
    G = np.array([[1.0, 0.0, -s * ux - c * uy], [0.0, 1.0, c * ux - s * uy], [0.0, 0.0, 1.0]])
    with np.errstate(over="ignore", invalid="ignore"):  # the caller checks finiteness
        new = G @ cov @ G.T
        return pose, 0.5 * (new + new.T)


def _report(
    source: str, t: float, fix: Fix | None, quality: dict[str, QualityValue],
    prior: Pose | None, candidates: tuple[tuple[Pose, float], ...] = (),
    motion: FloatArray | None = None, reason_if_none: str = "",
) -> Report:
    if fix is None or not fix.ok:
        if fix is not None:
            quality.update(gdop=fix.gdop, residual=fix.residual, degenerate=fix.degenerate)
        return Report(source, t, ReportStatus.NONE, quality=quality,
                      reason=fix.reason if fix is not None else reason_if_none)
    pose_a, cov = fix.pose, fix.cov
    if motion is not None and np.all(np.isfinite(motion)):
        pose_a, cov = _move(pose_a, cov, motion)
        if not (np.all(np.isfinite(pose_a)) and np.all(np.isfinite(cov))):
            # an odometry increment near the largest float overflows the moved fix
            return Report(source, t, ReportStatus.NONE, quality=quality,
                          reason="the odometry since the landmarks were seen is too large "
                                 "to bring their fix to the cycle")
        with np.errstate(over="ignore", invalid="ignore"):
            moved = [(compose(c.to_array(), motion), s) for c, s in candidates]
        candidates = tuple((Pose.from_array(p), s) for p, s in moved if np.all(np.isfinite(p)))
    pose = Pose.from_array(pose_a)
    quality.update(gdop=fix.gdop, residual=fix.residual, degenerate="", used=fix.used)
    if prior is not None:
        quality["correction_m"] = math.hypot(pose.x - prior.x, pose.y - prior.y)
        quality["correction_deg"] = math.degrees(abs(angle_diff(pose.theta, prior.theta)))
    constraint = Constraint(H=np.eye(3), z=pose.to_array(), R=cov,
                            angular=np.array([False, False, True]))
    return Report(source, t, ReportStatus.POSE, pose=pose, cov=cov, constraint=constraint,
                  quality=quality, candidates=candidates)


def _base_quality(count: int) -> dict[str, QualityValue]:
    return {"count": count, "used": 0, "ranged": 0, "unmatched": 0, "gdop": GDOP_SINGULAR,
            "residual": 0.0, "ambiguous": False, "hypotheses": 0, "candidates": 0,
            "degenerate": "", "correction_m": None, "correction_deg": None}


class LandmarksLocalizer:
    """Landmark triangulation for one map; between cycles it keeps only the noise it
    learns (:mod:`localizers.landmarks.noise_learn`)."""

    def __init__(self, name: str, config: LandmarksConfig, field_map: FieldMap) -> None:
        self.name = name
        self.config = config
        self.field_map = field_map
        self.noise = LandmarksNoise(config.learn, math.radians(config.bearing_sigma_deg),
                                    config.range_sigma_rel)
        self.reset()

    def reset(self) -> None:
        """Forget the learnt noise: back to the robot file's figures."""
        self.noise.reset()
        self._in_use = self.config  # the robot file's figures, or the learnt ones
        # (cycle time, the record's observations, base(t_obs)_T_base(t) or None): the
        # cycle's record, waiting for the cycle's pose reference
        self._pending: tuple[float, list[LandmarkObservation], FloatArray | None] | None = None
        self._referenced = 0  # records that met a pose reference

    def pose_reference(self, t: float, pose: FloatArray, cov: FloatArray) -> None:
        """Learn the observations' noise from the cycle's record at another localizer's
        full fix (:class:`localizers.base.PoseReferenced`)."""
        pending = self._pending
        self._pending = None
        if (pending is None or pending[0] != t or not self.config.learn.enabled
                or not self.field_map.landmarks):
            return
        learn = self.config.learn
        self._referenced += 1
        # once learnt, one record in LEARN_EVERY is enough (the noise moves slowly)
        if self.noise.state().bearing_samples >= learn.min_samples and (
                self._referenced % LEARN_EVERY):
            return
        _, obs, motion = pending
        at = _at_record(np.asarray(pose, dtype=np.float64), motion)
        if not (np.all(np.isfinite(at)) and np.all(np.isfinite(cov))):
            return
        residuals = _residuals(obs, self.field_map, at, cov, self.noise.bearing,
                               learn.gate_sigma)
        if not self.noise.observe(*residuals):
            return
        used = self._in_use
        bearing_deg, rel = math.degrees(self.noise.bearing), self.noise.rel
        # the figures in use follow the learnt ones once they move by a per cent
        if not (math.isclose(bearing_deg, used.bearing_sigma_deg, rel_tol=0.01)
                and math.isclose(rel, used.range_sigma_rel, rel_tol=0.01)):
            self._in_use = self.config.model_copy(update={
                "bearing_sigma_deg": bearing_deg, "range_sigma_rel": rel})

    def estimate(
        self, observations: Sequence[LandmarkObservation], t: float, mode: MatchMode,
        prior: Estimate | None = None, heading: float | None = None,
        heading_sigma: float = math.radians(3.0),
        motion: FloatArray | None = None,
    ) -> Report:
        """Triangulate from observations taken at one time.

        Parameters
        ----------
        observations : sequence of LandmarkObservation
            ``base`` frame at the observations' time.
        t : float
            The report's time, seconds.
        mode : {"track", "global"}
            ``track`` needs ``prior``; ``global`` tries every consistent assignment.
        prior : Estimate, optional
            Predicted ``field_T_base`` (metres, radians) for association and the
            ``correction_*`` figures.
        heading, heading_sigma : float, optional
            A known heading, ``field`` frame, and its sigma, radians.
        motion : ndarray, shape (3,), optional
            ``base(t_obs)_T_base(t)`` to bring the result to ``t``.

        Returns
        -------
        Report
            ``POSE`` with the pose ``field_T_base(t)``, or ``NONE`` with a reason.
        """
        cfg = self._in_use
        quality = _base_quality(len(observations))
        quality.update(bearing_sigma_deg=cfg.bearing_sigma_deg,
                       range_sigma_rel=cfg.range_sigma_rel)
        ranged = sum(1 for o in observations if o.range is not None and o.range > 0)
        quality["ranged"] = ranged if cfg.use_ranges else 0
        prior_pose = prior.pose if prior is not None else None
        if not observations:
            return _report(self.name, t, None, quality, prior_pose,
                           reason_if_none="no landmark observation this cycle")
        if not self.field_map.landmarks:
            return _report(self.name, t, None, quality, prior_pose,
                           reason_if_none="the map has no landmarks")
        if mode == "global" or prior is None:
            g = search_global(observations, self.field_map, cfg, heading, heading_sigma)
            quality.update(hypotheses=g.hypotheses, unmatched=g.unmatched,
                           ambiguous=g.ambiguous, candidates=len(g.candidates))
            return _report(self.name, t, g.fix, quality, prior_pose, g.candidates, motion,
                           reason_if_none="no landmark matches the map")
        # the observations are of the record's time: the prior is brought back to it
        at_obs = prior
        if motion is not None and np.all(np.isfinite(motion)):
            back = _at_record(prior.pose.to_array(), motion)
            if np.all(np.isfinite(back)):
                at_obs = Estimate(prior.t, Pose.from_array(back), prior.cov, prior.mode)
        assoc = associate(observations, self.field_map, at_obs, cfg)
        quality.update(unmatched=assoc.unmatched, ambiguous=assoc.ambiguous, hypotheses=1)
        if len(assoc.obs_index) == 0:
            named_obs = np.array([o.id is not None or o.color is not None
                                  for o in observations], dtype=bool)
            named = int(np.count_nonzero(
                named_obs & compatible(observations, self.field_map).any(axis=1)))
            if named:
                # a post of a colour (or an id) the map has, seen where the prior puts
                # none: the prior, more likely than the post, is wrong (a line matcher can
                # follow a pose translated along parallel lines, its own fixes agreeing
                # with it); a colour the map has nowhere says nothing of the prior
                return Report(self.name, t, ReportStatus.NONE, quality=quality,
                              reason=f"{named} landmarks of a colour or id seen where the "
                                     "prior puts none of them",
                              evidence=MatchEvidence(len(observations), found=named,
                                                     inconsistent=True))
            return _report(self.name, t, None, quality, prior_pose,
                           reason_if_none="no observation matches a map landmark")
        sel = [observations[i] for i in assoc.obs_index.tolist()]
        P = self.field_map.lm_position[assoc.lm_index]
        b = np.array([o.bearing for o in sel], dtype=np.float64)
        r = np.array([o.range if o.range is not None else np.nan for o in sel])
        fix = solve(P, b, r, config=cfg, heading=heading, heading_sigma=heading_sigma)
        # an outlier among the matches: drop the worst-fitting observation and retry
        while not fix.ok and fix.degenerate == "" and len(sel) > 2:
            worst = _worst(P, b, r, fix.pose, cfg)
            keep = np.arange(len(sel)) != worst
            P, b, r = P[keep], b[keep], r[keep]
            sel = [o for o, k in zip(sel, keep.tolist(), strict=True) if k]
            quality["unmatched"] = int(quality["unmatched"] or 0) + 1
            fix = solve(P, b, r, config=cfg, heading=heading, heading_sigma=heading_sigma)
        return _report(self.name, t, fix, quality, prior_pose, (), motion)

    def update(self, inp: LocalizerInput) -> Report:
        """Triangulate from the cycle's latest landmarks record(s).

        The observations of the landmarks records with the latest ``t`` are used
        (``base`` frame at that ``t``); the pose is brought to the cycle's time with
        ``inp.motion_to_cycle``. Returns ``POSE`` (``field`` frame) or ``NONE``.
        """
        self._pending = None
        t_obs, obs = _observations(inp.cycle.records)
        if t_obs is None:
            quality = _base_quality(0)
            quality.update(bearing_sigma_deg=self._in_use.bearing_sigma_deg,
                           range_sigma_rel=self._in_use.range_sigma_rel)
            return Report(self.name, inp.cycle.t, ReportStatus.NONE,
                          quality=quality, reason="no landmarks record this cycle")
        motion = inp.motion_to_cycle(t_obs) if t_obs < inp.cycle.t else None
        if obs:
            self._pending = (float(inp.cycle.t), obs, motion)
        return self.estimate(obs, inp.cycle.t, inp.mode, inp.prior, motion=motion)


def _at_record(pose: FloatArray, motion: FloatArray | None) -> FloatArray:
    """``pose`` (3,), ``field_T_base`` at the cycle's time, brought back to the record's
    with the odometry's ``motion`` since it (``base(t_obs)_T_base(t)``; None: the same
    time)."""
    return pose if motion is None else compose(pose, inverse(motion))


def _residuals(obs: Sequence[LandmarkObservation], field_map: FieldMap, pose: FloatArray,
               cov: FloatArray, bearing_sigma: float, gate_sigma: float
               ) -> tuple[FloatArray, FloatArray]:
    """The observations' residuals at a reference pose (3,) of covariance ``cov`` (3, 3;
    the reference's at the cycle, taken as it is at the record's time: it only widens the
    pairing gate),
    each paired with the compatible map landmark of nearest predicted bearing within
    ``gate_sigma`` of ``bearing_sigma`` (radians) and the reference's bearing sigma:
    bearing residuals (rad) and relative range residuals (as
    :meth:`~localizers.landmarks.noise_learn.LandmarksNoise.observe` takes them)."""
    d = field_map.lm_position - pose[:2]  # (L, 2)
    dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)
    seen_b = np.array([o.bearing for o in obs])
    e = wrap_angle_array(seen_b[:, None] - (np.arctan2(d[:, 1], d[:, 0]) - pose[2])[None, :])
    # bearing = atan2(dy, dx) - theta: its gradient by (x, y, theta), one row a landmark
    jb = np.stack([d[:, 1] / dist**2, -d[:, 0] / dist**2, -np.ones(len(dist))], axis=1)
    vb = np.einsum("li,ij,lj->l", jb, cov, jb)  # (L,)
    gate = gate_sigma * np.sqrt(bearing_sigma**2 + vb)
    cost = np.where(compatible(obs, field_map) & (np.abs(e) <= gate[None, :]), np.abs(e),
                    np.inf)
    lm = np.argmin(cost, axis=1)
    rows = np.arange(len(obs))
    paired = np.isfinite(cost[rows, lm])
    rows, lm = rows[paired], lm[paired]
    seen_r = np.array([math.nan if o.range is None else o.range for o in obs])[rows]
    ranged = np.isfinite(seen_r) & (seen_r > 0)
    rel = (seen_r - dist[lm]) / dist[lm]
    return e[rows, lm], rel[ranged]


def _worst(P: FloatArray, b: FloatArray, r: FloatArray, pose: FloatArray,
           cfg: LandmarksConfig) -> int:
    """Index of the observation with the largest normalized residual at ``pose``."""
    dx, dy = P[:, 0] - pose[0], P[:, 1] - pose[1]
    eb = wrap_angle_array(b - (np.arctan2(dy, dx) - pose[2])) / math.radians(
        cfg.bearing_sigma_deg)
    rr = np.hypot(dx, dy)
    has = np.isfinite(r) & (r > 0) & cfg.use_ranges
    sig = np.maximum(cfg.range_sigma_min_m, cfg.range_sigma_rel * np.where(has, r, 0.0))
    er = np.where(has, (np.where(has, r, 0.0) - rr) / sig, 0.0)
    return int(np.argmax(eb * eb + er * er))


LandmarksBackend = backend_entry(
    "landmarks", LandmarksConfig, QUALITY, LandmarksLocalizer,
    "Registry entry of landmark triangulation (kind ``landmarks``).")


# --------------------------------------------------------------------------- fusion locate


def locate_from_snapshot(
    field_map: FieldMap,
    records: Sequence[Record],
    *,
    guess: Estimate | None = None,
    config: LandmarksConfig | None = None,
    compass_offset_deg: float = 0.0,
    compass_sigma_deg: float = 3.0,
    use_compass: bool = True,
) -> Report:
    """One-shot localization from a snapshot's landmark (and compass) records.

    Parameters
    ----------
    field_map : FieldMap
        The map with its landmarks, ``field`` frame.
    records : sequence of Record
        The snapshot (all its records are taken as simultaneous): the observations of
        every ``landmarks`` record, and the heading of the last ``compass`` record.
    guess : Estimate, optional
        ``--guess``: the pose ``field_T_base`` (metres, radians) with a covariance;
        associates around it (track mode). Without it the search is global.
    config : LandmarksConfig, optional
        Noise and thresholds (defaults when omitted).
    compass_offset_deg, compass_sigma_deg : float
        The compass heading plus the offset is the robot's ``field`` heading; its sigma.
    use_compass : bool
        False: ignore compass records.

    Returns
    -------
    Report
        ``source="landmarks"``, ``t`` of the snapshot's last record. ``POSE`` with the
        best pose, its covariance, ``candidates`` best first (global mode) and the
        ``ambiguous`` quality figure; or ``NONE`` with a reason.
    """
    cfg = config if config is not None else LandmarksConfig()
    obs = [o for r in records if isinstance(r, LandmarksRecord) for o in r.observations
           if math.isfinite(o.bearing) and (o.range is None or math.isfinite(o.range))]
    heading: float | None = None
    if use_compass:
        compass = [r for r in records if isinstance(r, CompassRecord)
                   and math.isfinite(r.heading)]
        if compass:
            heading = wrap_angle(compass[-1].heading + math.radians(compass_offset_deg))
    t = max((r.t for r in records), default=0.0)
    loc = LandmarksLocalizer("landmarks", cfg, field_map)
    report = loc.estimate(obs, t, "track" if guess is not None else "global", guess,
                          heading=heading, heading_sigma=math.radians(compass_sigma_deg))
    if report.status is ReportStatus.POSE and not report.candidates and report.pose:
        report = Report(report.source, report.t, report.status, report.pose, report.cov,
                        report.constraint, report.quality, report.reason,
                        ((report.pose, math.exp(-0.5 * float(
                            report.quality.get("residual") or 0.0) ** 2)),))
    return report
