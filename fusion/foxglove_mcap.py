"""A replay as an MCAP file for Foxglove: the writer behind ``fusion run --mcap`` and
``fusion export mcap`` (:mod:`fusion.mcap_export`).

Messages use Foxglove's own schemas through the official SDK (``foxglove-sdk``), so
Foxglove's 3D, Plot, Log and Raw Messages panels show them without any set-up
(docs/foxglove.md lists the topics). Frames: ``field`` (the map frame) and ``base`` (the
robot frame, placed by ``/tf`` at each cycle's estimate).

The writer takes one cycle at a time (the log's records, the estimate, the trace record)
so that a replay writes the file as it goes and an export of saved files writes the very
same messages.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from fusion.errors import UsageError
from fusion.logio import Closing, EstimateRow
from fusion.replay import CycleHook, Policy, trace_record
from fusion.types import (
    Cycle,
    Estimate,
    FieldMap,
    FloatArray,
    GroundTruthRecord,
    LandmarksRecord,
    Pose,
    RangePointsRecord,
    Record,
)

__all__ = [
    "ELLIPSE_SIGMAS",
    "TOPICS",
    "McapReplayWriter",
    "check_output",
    "ellipse",
    "lift_covariance",
    "replay_hook",
    "state_of",
]

TOPICS: dict[str, str] = {
    "/map": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransform",
    "/estimate": "foxglove.Odometry",
    "/estimate/pose": "foxglove.PoseInFrame",
    "/estimate/ellipse": "foxglove.SceneUpdate",
    "/ground_truth": "foxglove.PoseInFrame",
    "/range_points": "foxglove.PointCloud",
    "/landmarks": "foxglove.SceneUpdate",
    "/reports": "foxglove.Log",
    "/decision": "foxglove.Log",
}
"""Every topic the writer may fill, with its Foxglove schema (a topic whose data the
inputs lack, say ``/ground_truth`` of a robot's own log, gets no channel)."""

ELLIPSE_SIGMAS = math.sqrt(5.991)
"""Half-axes of the position ellipse in standard deviations: the 95 % region of a 2-D
normal (chi-square quantile 5.991 of 2 degrees of freedom)."""

FIELD = "field"
BASE = "base"

# colours (r, g, b, a) of the scene, chosen to read on Foxglove's dark and light themes
_WALL = (0.55, 0.55, 0.6, 1.0)
_LINE = (0.95, 0.95, 0.95, 1.0)
_LANDMARK = (1.0, 0.6, 0.1, 1.0)
_ELLIPSE = (0.2, 0.6, 1.0, 0.35)
_SEEN = (1.0, 0.9, 0.2, 0.9)
_NAMED = {"yellow": (1.0, 0.85, 0.0, 1.0), "blue": (0.1, 0.3, 1.0, 1.0),
          "red": (0.9, 0.1, 0.1, 1.0), "green": (0.1, 0.8, 0.2, 1.0)}


class _Channel(Protocol):
    def log(self, message: Any, *, log_time: int | None = None) -> None: ...


def state_of(est: Estimate | EstimateRow) -> EstimateRow:
    """What the writer draws of one cycle's estimate, as an estimates file's line: the
    line itself, or an engine's estimate in that form (its time, pose, covariance,
    ``mode``, ``applied``, ``rules`` and, in ``extra``, ``lost``)."""
    if isinstance(est, EstimateRow):
        return est
    return EstimateRow(est.t, est.pose.to_array(), np.asarray(est.cov), est.mode.value,
                       est.applied, est.rules, est.extra)


def check_output(out: str | Path, inputs: Sequence[str | Path | None]) -> None:
    """Refuse (:class:`UsageError`) an MCAP path that names one of the command's inputs:
    no output may replace an input."""
    target = Path(out)
    for src in inputs:
        if src is None or str(src) == "-":
            continue
        p = Path(src)
        same = (target.exists() and p.exists() and os.path.samefile(target, p)) or (
            target.resolve() == p.resolve())
        if same:
            raise UsageError(f"--mcap/--out {out} would replace the input {src}")


class McapReplayWriter(Closing):
    """Write a replay, cycle by cycle, as one MCAP file (a context manager).

    Parameters
    ----------
    path : path
        The MCAP file; replaced if it exists (check it with :func:`check_output` first).
    field_map : FieldMap
        Drawn once, on ``/map``, at the first cycle's time.
    metadata : mapping, optional
        Written as the file's ``fusion`` metadata record (provenance: version, hashes).

    Times: a message's log time is its record's ``t`` in nanoseconds; a log whose first
    cycle starts before ``t = 0`` is shifted so that it starts at 0 (MCAP times are
    unsigned).
    """

    def __init__(self, path: str | Path, field_map: FieldMap,
                 metadata: Mapping[str, str] | None = None) -> None:
        import foxglove
        from foxglove.mcap import MCAPWriteOptions

        self._fx = foxglove
        self.path = Path(path)
        self.map = field_map
        self._context = foxglove.Context()
        # compression on this thread: the writer runs beside the replay on a small machine
        options = MCAPWriteOptions(compression_threads=0)
        self._writer = foxglove.open_mcap(self.path, allow_overwrite=True,
                                          context=self._context, writer_options=options)
        if metadata:
            self._writer.write_metadata("fusion", dict(metadata))
        self._channels: dict[str, _Channel] = {}
        self.counts: dict[str, int] = {}
        self._origin: float | None = None
        self._last_mode: str | None = None
        self._closed = False

    # ------------------------------------------------------------------ the file

    def close(self) -> None:
        """Finish the file (its summary: statistics and indexes)."""
        if not self._closed:
            self._closed = True
            self._writer.close()

    def _channel(self, topic: str) -> _Channel:
        ch = self._channels.get(topic)
        if ch is None:
            from foxglove import channels

            kind = TOPICS[topic].removeprefix("foxglove.")
            cls = getattr(channels, f"{kind}Channel")
            ch = cls(topic, context=self._context)
            self._channels[topic] = ch
        return ch

    def _log(self, topic: str, message: object, t: float) -> None:
        self._channel(topic).log(message, log_time=self._ns(t))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _ns(self, t: float) -> int:
        origin = self._origin or 0.0
        return max(0, round((t - origin) * 1e9))

    def _stamp(self, t: float) -> Any:
        ns = self._ns(t)
        return self._fx.messages.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    # ------------------------------------------------------------------ one cycle

    def write_cycle(self, cycle: Cycle, state: EstimateRow | None = None,
                    trace: Mapping[str, Any] | None = None) -> None:
        """Write one cycle: the map (first cycle only), the estimate and ``/tf``, the
        cycle's ground truth, range points and landmark sightings, and the decision and
        the localizers' reports (from ``trace``, the trace record of the cycle, or from
        ``state`` alone)."""
        records: list[Record] = [*cycle.late, *cycle.records]
        if self._origin is None:
            first = min([cycle.t, *(r.t for r in records)])
            self._origin = min(0.0, first)
            self._write_map(cycle.t)
        if state is not None:
            self._write_estimate(state)
        for rec in records:
            if isinstance(rec, GroundTruthRecord):
                self._write_pose("/ground_truth", rec.pose, rec.t)
            elif isinstance(rec, RangePointsRecord) and len(rec.points):
                self._write_points(rec, cycle.t)
            elif isinstance(rec, LandmarksRecord) and rec.observations:
                self._write_sightings(rec, cycle.t)
        if trace is not None:
            self._write_reports(trace, cycle.t)
        if state is not None or trace is not None:
            self._write_decision(cycle.t, state, trace)

    # ------------------------------------------------------------------ primitives

    def _pose_msg(self, x: float, y: float, theta: float) -> Any:
        m = self._fx.messages
        return m.Pose(position=m.Vector3(x=x, y=y, z=0.0),
                      orientation=m.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2),
                                               w=math.cos(theta / 2)))

    def _color(self, rgba: tuple[float, float, float, float]) -> Any:
        r, g, b, a = rgba
        return self._fx.messages.Color(r=r, g=g, b=b, a=a)

    def _write_map(self, t: float) -> None:
        m = self._fx.messages
        entities = []
        for seg in self.map.segments:
            line = m.LinePrimitive(
                type=m.LinePrimitiveLineType.LineStrip, thickness=0.05 if seg.kind == "wall"
                else 0.03, points=[m.Point3(x=seg.start[0], y=seg.start[1], z=0.0),
                                   m.Point3(x=seg.end[0], y=seg.end[1], z=0.0)],
                color=self._color(_WALL if seg.kind == "wall" else _LINE))
            entities.append(m.SceneEntity(
                timestamp=self._stamp(t), frame_id=FIELD, id=f"segment/{seg.id}",
                frame_locked=True, lines=[line],
                metadata=[m.KeyValuePair(key="id", value=seg.id),
                          m.KeyValuePair(key="kind", value=seg.kind)]))
        for lm in self.map.landmarks:
            x, y = lm.position
            meta = [m.KeyValuePair(key="id", value=lm.id), m.KeyValuePair(key="kind",
                                                                           value=lm.kind)]
            if lm.color:
                meta.append(m.KeyValuePair(key="color", value=lm.color))
            entities.append(m.SceneEntity(
                timestamp=self._stamp(t), frame_id=FIELD, id=f"landmark/{lm.id}",
                frame_locked=True, metadata=meta,
                spheres=[m.SpherePrimitive(pose=self._pose_msg(x, y, 0.0),
                                           size=m.Vector3(x=0.15, y=0.15, z=0.15),
                                           color=self._color(_NAMED.get(lm.color or "",
                                                                        _LANDMARK)))],
                texts=[m.TextPrimitive(pose=self._pose_msg(x, y + 0.2, 0.0), billboard=True,
                                       font_size=12.0, scale_invariant=True,
                                       color=self._color(_LANDMARK), text=lm.id)]))
        self._log("/map", m.SceneUpdate(entities=entities), t)

    def _write_pose(self, topic: str, pose: Pose, t: float) -> None:
        m = self._fx.messages
        self._log(topic, m.PoseInFrame(timestamp=self._stamp(t), frame_id=FIELD,
                                       pose=self._pose_msg(pose.x, pose.y, pose.theta)), t)

    def _write_estimate(self, s: EstimateRow) -> None:
        m = self._fx.messages
        x, y, theta = (float(v) for v in s.pose)
        pose = self._pose_msg(x, y, theta)
        stamp = self._stamp(s.t)
        self._log("/estimate", m.Odometry(timestamp=stamp, frame_id=FIELD, body_frame_id=BASE,
                                          pose=pose, pose_covariance=lift_covariance(s.cov)),
                  s.t)
        self._log("/estimate/pose", m.PoseInFrame(timestamp=stamp, frame_id=FIELD, pose=pose),
                  s.t)
        self._log("/tf", m.FrameTransform(
            timestamp=stamp, parent_frame_id=FIELD, child_frame_id=BASE,
            translation=m.Vector3(x=x, y=y, z=0.0),
            rotation=m.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2),
                                  w=math.cos(theta / 2))), s.t)
        a, b, angle = ellipse(s.cov)
        sphere = m.SpherePrimitive(pose=self._pose_msg(x, y, angle),
                                   size=m.Vector3(x=2 * a, y=2 * b, z=0.01),
                                   color=self._color(_ELLIPSE))
        self._log("/estimate/ellipse", m.SceneUpdate(entities=[m.SceneEntity(
            timestamp=stamp, frame_id=FIELD, id="estimate/ellipse", spheres=[sphere],
            metadata=[m.KeyValuePair(key="mode", value=s.mode)])]), s.t)

    def _write_points(self, rec: RangePointsRecord, t_cycle: float) -> None:
        m = self._fx.messages
        pts = np.zeros((len(rec.points), 3), dtype=np.float32)
        pts[:, :2] = rec.points
        f32 = m.PackedElementFieldNumericType.Float32
        fields = [m.PackedElementField(name=n, offset=4 * i, type=f32)
                  for i, n in enumerate("xyz")]
        # stamped at the cycle: /tf places the robot frame at the cycle's estimate
        self._log("/range_points", m.PointCloud(
            timestamp=self._stamp(t_cycle), frame_id=BASE, pose=self._pose_msg(0, 0, 0),
            point_stride=12, fields=fields, data=pts.tobytes()), t_cycle)

    def _write_sightings(self, rec: LandmarksRecord, t_cycle: float) -> None:
        m = self._fx.messages
        lines = []
        for o in rec.observations:
            r = o.range if o.range is not None else 1.0
            end = m.Point3(x=r * math.cos(o.bearing), y=r * math.sin(o.bearing), z=0.0)
            lines.append(m.LinePrimitive(
                type=m.LinePrimitiveLineType.LineStrip, thickness=0.02,
                points=[m.Point3(x=0.0, y=0.0, z=0.0), end],
                color=self._color(_NAMED.get(o.color or "", _SEEN))))
        self._log("/landmarks", m.SceneUpdate(entities=[m.SceneEntity(
            timestamp=self._stamp(t_cycle), frame_id=BASE, id="landmarks/seen",
            lines=lines)]), t_cycle)

    def _write_reports(self, trace: Mapping[str, Any], t: float) -> None:
        m = self._fx.messages
        reports = trace.get("reports")
        if not isinstance(reports, Mapping):
            return
        for name, rep in reports.items():
            if not isinstance(rep, Mapping):
                continue
            status = str(rep.get("status", "?"))
            reason = rep.get("reason") or ""
            got = rep.get("quality")
            quality: Mapping[str, Any] = got if isinstance(got, Mapping) else {}
            figures = ", ".join(f"{k} {_fmt(v)}" for k, v in quality.items() if k != "time_ms")
            text = f"{status}" + (f" ({reason})" if reason else "") + (
                f"; {figures}" if figures else "")
            level = m.LogLevel.Debug if status == "none" else m.LogLevel.Info
            self._log("/reports", m.Log(timestamp=self._stamp(t), level=level, message=text,
                                        name=str(name)), t)

    def _write_decision(self, t: float, s: EstimateRow | None,
                        trace: Mapping[str, Any] | None) -> None:
        m = self._fx.messages
        tr: Mapping[str, Any] = trace or {}
        mode = s.mode if s is not None else str(tr.get("mode", tr.get("strategy", "?")))
        applied = s.applied if s is not None else tuple(tr.get("applied") or ())
        rules = s.rules if s is not None else tuple(tr.get("rules") or tr.get("fired") or ())
        lost = s.extra.get("lost") is True if s is not None else bool(tr.get("lost"))
        parts = [f"mode {mode}"]
        changed = self._last_mode is not None and mode != self._last_mode
        if changed:
            parts[0] += f" (was {self._last_mode})"
        self._last_mode = mode
        parts.append(f"applied {', '.join(applied) or 'nothing'}")
        why = {str(f.get("rule")): f.get("values") for f in tr.get("trace") or ()
               if isinstance(f, Mapping)}
        fired = []
        for r in rules:
            values = why.get(r)
            if isinstance(values, Mapping) and values:
                fired.append(f"{r} [" + ", ".join(f"{k} = {_fmt(v)}"
                                                  for k, v in values.items()) + "]")
            else:
                fired.append(r)
        parts.append(f"rules {'; '.join(fired) or '-'}")
        refused = tr.get("refused")
        if isinstance(refused, Mapping):
            parts.extend(f"refused {k}: {v}" for k, v in refused.items())
        if lost:
            parts.append("LOST")
        level = m.LogLevel.Warning if (changed or lost) else m.LogLevel.Info
        self._log("/decision", m.Log(timestamp=self._stamp(t), level=level,
                                     message=" | ".join(parts), name="decision"), t)


def lift_covariance(cov: FloatArray) -> list[float]:
    """The 3x3 (x, y, theta) covariance as the 6x6 row-major (x, y, z, roll, pitch, yaw)
    one of ``foxglove.Odometry``; z, roll and pitch are exact (zero) for a robot on the
    ground."""
    out = [0.0] * 36
    rows = np.asarray(cov, dtype=np.float64).tolist()
    for i, a in enumerate(_LIFT):
        for j, b in enumerate(_LIFT):
            out[6 * a + b] = rows[i][j]
    return out


_LIFT = (0, 1, 5)
"""Where x, y and theta (yaw) sit among the 6x6 covariance's rows and columns."""


def ellipse(cov: FloatArray) -> tuple[float, float, float]:
    """Half-axes (metres) and orientation (radians) of the position block's
    :data:`ELLIPSE_SIGMAS` ellipse, the larger axis first (the 2x2 eigen-decomposition in
    closed form: once per cycle, where a general solver costs more than the rest)."""
    (a, b, _), (b2, d, _) = np.asarray(cov, dtype=np.float64)[:2].tolist()
    b = 0.5 * (b + b2)
    mid, rad = 0.5 * (a + d), math.hypot(0.5 * (a - d), b)
    big, small = max(0.0, mid + rad), max(0.0, mid - rad)
    angle = 0.5 * math.atan2(2.0 * b, a - d)
    return ELLIPSE_SIGMAS * math.sqrt(big), ELLIPSE_SIGMAS * math.sqrt(small), angle


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "missing" if v is None else str(v)


def replay_hook(writer: McapReplayWriter) -> CycleHook:
    """The :data:`~fusion.replay.CycleHook` that writes each cycle of a replay to
    ``writer`` (``fusion run --mcap``): the same messages as exporting the run's
    estimates and trace afterwards."""

    def hook(cycle: Cycle, est: Estimate, policy: Policy) -> None:
        tr = trace_record(policy, est) if hasattr(policy, "info") else None
        writer.write_cycle(cycle, state_of(est), tr)

    return hook
