"""CARMEN logs (``.log``, ``.clf``, gzipped or not) to records of the project's log format.

A CARMEN log is one message a line, its type first. The lines read here:

``FLASER n r1 .. rn x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp``
    A front laser scan: ``n`` ranges (metres) and the pose of the laser (``x y theta``) and
    of the robot's odometry. Beam ``k`` lies at ``-90 deg + k * 180 / n`` for ``n`` = 180
    or 360 and at ``-90 deg + k * 180 / (n - 1)`` for 181 or 361, counter-clockwise from
    the laser's x axis. Readings ``r <= 0`` or ``r >= max_range`` are no-returns and are
    dropped. Written as ``range_points`` in the robot frame and, with
    ``poses_are_truth``, the pose as ``ground_truth``.
``RLASER ...``
    The same for a rear laser, which looks backwards: its points are turned by ``pi``
    into the robot frame; its pose is never used.
``ODOM x y theta tv rv accel ipc_timestamp hostname logger_timestamp``
    Cumulative odometry, written as ``odometry`` (one control cycle each).
``TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp``
    The true pose (CARMEN's simulator), written as ``ground_truth``.
``PARAM name value ...``
    Read for ``robot_frontlaser_offset`` (reported in the context record), else ignored.

Assumptions, stated once:

- **Frames.** The ``x y theta`` of a ``FLASER`` line is the pose of the laser. In the
  corrected (scan-matched) logs it equals the line's odometry pose and the following
  ``ODOM`` pose, so the robot frame is taken to *be* the laser frame. ``laser_offset``
  (metres, along the robot's x axis) moves the laser ahead of the robot's centre: the
  points get ``+laser_offset`` in x and the robot's pose is the laser's moved back by it.
  The log's ``PARAM robot_frontlaser_offset`` is not applied (in the corrected logs the
  poses are already the laser's), only reported.
  ``beam_offset`` (radians) turns every beam (a calibration: the Freiburg 079 log's 360
  beams fit their corrected poses best half a beam, 0.25 deg, counter-clockwise of the
  stated convention; the context record then says ``carmen_beam_offset_deg``).
- **Time.** Every record takes the line's *logger* timestamp (the last field): the logger
  stamps each message with its own clock as it writes it, so the times of all lines come
  from one clock in file order, while ``ipc_timestamp`` is set by the sending process on
  whatever computer it runs on. Lines up to ``reorder_window`` seconds out of order are
  put back in time order (the Intel log's ``ODOM`` times jitter); a record earlier than
  one already written is skipped and counted. A line stamped exactly 0 has no time (the
  corrected logs repeat every scan's pose as an ``ODOM`` stamped 0): it is ignored, and
  counted.
  An ``ODOM`` with the same time as the previous odometry record would make a second cycle
  at the same instant: it is skipped as out of order too.
- **Bad lines** are skipped and counted with their line numbers; reading goes on.

The reader streams (it holds only the lines of the reorder window) and reads ``.gz``
directly.
"""

from __future__ import annotations

import gzip
import io
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fusion.errors import InputError, reading
from fusion.geometry import compose
from fusion.importers.common import (
    ImportStats,
    ReorderBuffer,
    SyntheticOdometry,
    SyntheticOdometryModel,
)
from fusion.types import (
    ContextRecord,
    ContextValue,
    FloatArray,
    GroundTruthRecord,
    InitialPoseRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)

__all__ = ["CarmenOptions", "CarmenReader", "beam_angles", "read_carmen"]

_BEAM_COUNTS = (180, 181, 360, 361)
_KNOWN = {"FLASER", "RLASER", "ODOM", "TRUEPOS", "PARAM"}
_INITIAL_COV = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])


def beam_angles(n: int, offset: float = 0.0) -> FloatArray:
    """Bearings of the ``n`` beams of a CARMEN scan, radians, laser frame, shape (n,).

    ``-pi/2 + offset + k * pi / n`` for ``n`` = 180 or 360;
    ``-pi/2 + offset + k * pi / (n - 1)`` for 181 or 361 (with ``offset`` 0, the first
    beam at -90 deg, the last at +90 deg). ``offset`` (radians, counter-clockwise) is a
    calibration of the laser's mounting or of the log's beam convention.

    Raises
    ------
    ValueError
        For any other ``n``.
    """
    if n not in _BEAM_COUNTS:
        raise ValueError(f"unsupported beam count {n} (expected 180, 181, 360 or 361)")
    step = math.pi / (n if n in (180, 360) else n - 1)
    return np.asarray(-math.pi / 2.0 + offset + np.arange(n) * step, dtype=np.float64)


@dataclass(frozen=True, slots=True)
class CarmenOptions:
    """How to convert a CARMEN log.

    Attributes
    ----------
    poses_are_truth : bool
        Write each ``FLASER`` pose (moved to the robot's centre) as ``ground_truth``: for
        corrected logs, whose poses are scan-matched.
    synthetic : SyntheticOdometryModel or None
        Derive the odometry from the ``FLASER`` poses with this seeded error model (one
        ``odometry`` record per scan, at the scan's time) instead of the ``ODOM`` lines,
        which are then ignored; a ``context`` record says so.
    initial_pose : bool
        Write an ``initial_pose`` at the first scan, from its pose (``field`` frame), with
        standard deviations 5 cm, 5 cm, 2 deg. Odometry before the first scan is skipped.
    max_range : float
        Readings at or above it are no-returns (metres). The corrected logs' no-return
        readings are 81.83 m (Intel) and 81.91 m (Freiburg); others use 50 m.
    laser_offset : float
        The laser's position ahead of the robot's centre along its x axis, metres.
    beam_offset : float
        Radians added to every beam's bearing (:func:`beam_angles`), counter-clockwise:
        0 follows the stated convention. Measured on the Freiburg 079 log (360 beams), the
        single-scan Hough fixes against a map built from the log are biased by +0.42 deg in
        heading with 0 and by +0.01 deg with half a beam (``math.radians(0.25)``): that
        log's beams lie at ``-89.75 + k / 2`` degrees, symmetric about the laser's axis
        (docs/real-data.md). The Intel log (180 beams) shows no bias with 0.
    reorder_window : float
        Seconds: lines up to this much earlier than the latest line read are put back in
        time order (the Intel log's ``ODOM`` times jitter by up to 0.6 s); earlier ones
        are skipped as out of order.
    """

    poses_are_truth: bool = False
    synthetic: SyntheticOdometryModel | None = None
    initial_pose: bool = False
    max_range: float = 50.0
    laser_offset: float = 0.0
    beam_offset: float = 0.0
    reorder_window: float = 2.0


@dataclass(frozen=True, slots=True)
class _Item:
    """One parsed line, waiting in the reorder buffer."""

    lineno: int
    tag: str
    pose: Pose | None = None  # robot pose (FLASER: field frame; ODOM: odom; TRUEPOS: field)
    points: FloatArray | None = None


@dataclass
class _State:
    last_odom_t: float = -math.inf
    started: bool = False
    seen_scan: bool = False
    params: dict[str, ContextValue] = field(default_factory=dict)


class CarmenReader:
    """Iterate over the records of a CARMEN log, counting what is skipped.

    Parameters
    ----------
    path : str or Path
        The log; read as gzip when it starts with the gzip magic bytes.
    options : CarmenOptions

    Attributes
    ----------
    stats : ImportStats
        Filled in while iterating; complete when the iteration ends.

    Raises
    ------
    InputError
        (when iteration starts) if the file is missing or unreadable; (at its end) if no
        line could be converted.
    """

    def __init__(self, path: str | Path, options: CarmenOptions | None = None) -> None:
        self.path = Path(path)
        self.name = str(path)
        self.options = options or CarmenOptions()
        self.stats = ImportStats(self.name)
        self._odo: SyntheticOdometry | None = None
        self._st = _State()
        self._mount_inv = np.array([-self.options.laser_offset, 0.0, 0.0])

    # ------------------------------------------------------------------ reading

    def _open(self) -> io.TextIOWrapper:
        with reading(self.name), self.path.open("rb") as fh:
            magic = fh.read(2)
        if magic == b"\x1f\x8b":
            return io.TextIOWrapper(
                gzip.GzipFile(self.path, "rb"), encoding="utf-8", errors="replace"
            )
        return io.TextIOWrapper(io.FileIO(self.path, "r"), encoding="utf-8", errors="replace")

    def __iter__(self) -> Iterator[Record]:
        self._st = _State()
        self.stats = ImportStats(self.name)
        self._odo = SyntheticOdometry(self.options.synthetic) if self.options.synthetic else None
        buf: ReorderBuffer[_Item] = ReorderBuffer(self.options.reorder_window)
        with self._open() as fh:
            lineno = 0
            try:
                for lineno, line in enumerate(fh, start=1):
                    self.stats.read += 1
                    item = self._parse(lineno, line)
                    if item is None:
                        continue
                    t, it = item
                    if t == 0.0:
                        self.stats.ignored["lines stamped 0 (no time)"] += 1
                        continue
                    if not buf.push(t, it):
                        self._late(it, t, buf.released_t)
                        continue
                    for t_r, it_r in buf.pop_ready():
                        yield from self._convert(t_r, it_r)
            except (OSError, EOFError) as exc:  # a truncated or corrupt .gz
                self.stats.malformed.append(
                    (lineno + 1, f"{self.name}:{lineno + 1}: cannot read further: {exc}")
                )
        for t_r, it_r in buf.drain():
            yield from self._convert(t_r, it_r)
        if not self.stats.written:
            raise InputError.single(
                self.name, 0, 0, "(file)",
                "no FLASER, RLASER, ODOM or TRUEPOS line could be read: not a CARMEN log?",
            )

    def _bad(self, lineno: int, tag: str, message: str) -> None:
        self.stats.malformed.append((lineno, f"{self.name}:{lineno}: {tag}: {message}"))

    def _late(self, it: _Item, t: float, before: float) -> None:
        self.stats.out_of_order.append(
            (it.lineno, f"{self.name}:{it.lineno}: {it.tag}: time {t:.6f} is earlier than "
                        f"{before:.6f}, already written: skipped")
        )

    def _numbers(self, lineno: int, tag: str, tokens: list[str], idx: range) -> FloatArray | None:
        """Parse ``tokens[idx]`` as finite floats; None (and counted) when one is not."""
        try:
            arr = np.array(tokens[idx.start:idx.stop], dtype=np.float64)
        except ValueError:
            for i in idx:
                try:
                    float(tokens[i])
                except ValueError:
                    self._bad(lineno, tag, f"field {i + 1} is not a number: {tokens[i]!r}")
                    return None
            raise  # pragma: no cover - numpy and float() disagree
        if not np.all(np.isfinite(arr)):
            i = idx.start + int(np.flatnonzero(~np.isfinite(arr))[0])
            self._bad(lineno, tag, f"field {i + 1} is not finite: {tokens[i]!r}")
            return None
        return arr

    # ------------------------------------------------------------------ parsing a line

    def _parse(self, lineno: int, line: str) -> tuple[float, _Item] | None:
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            return None
        tag = tokens[0]
        if tag not in _KNOWN:
            self.stats.unknown[tag] += 1
            return None
        if tag == "PARAM":
            if len(tokens) >= 3 and tokens[1] == "robot_frontlaser_offset":
                try:
                    self._st.params["carmen_frontlaser_offset_m"] = float(tokens[2])
                except ValueError:
                    self._bad(lineno, tag, f"field 3 is not a number: {tokens[2]!r}")
            return None
        if tag in ("FLASER", "RLASER"):
            return self._parse_laser(lineno, tag, tokens)
        if len(tokens) != 10:
            self._bad(lineno, tag, f"expected 10 fields, found {len(tokens)}")
            return None
        pose = self._numbers(lineno, tag, tokens, range(1, 4))
        t_arr = self._numbers(lineno, tag, tokens, range(9, 10))
        if pose is None or t_arr is None:
            return None
        if tag == "ODOM" and self.options.synthetic is not None:
            self.stats.ignored["ODOM lines (synthetic odometry)"] += 1
            return None
        return float(t_arr[0]), _Item(lineno, tag, pose=Pose.from_array(pose))

    def _parse_laser(self, lineno: int, tag: str, tokens: list[str]) -> tuple[float, _Item] | None:
        if len(tokens) < 2:
            self._bad(lineno, tag, "no beam count")
            return None
        try:
            n = int(tokens[1])
        except ValueError:
            self._bad(lineno, tag, f"field 2 (beam count) is not an integer: {tokens[1]!r}")
            return None
        if n not in _BEAM_COUNTS:
            self._bad(lineno, tag, f"unsupported beam count {n} (expected 180, 181, 360 or 361)")
            return None
        expected = n + 11
        if len(tokens) != expected:
            self._bad(lineno, tag, f"expected {expected} fields for {n} beams, found {len(tokens)}")
            return None
        ranges = self._numbers(lineno, tag, tokens, range(2, 2 + n))
        poses = self._numbers(lineno, tag, tokens, range(2 + n, 8 + n))
        t_arr = self._numbers(lineno, tag, tokens, range(10 + n, 11 + n))
        if ranges is None or poses is None or t_arr is None:
            return None
        ang = beam_angles(n, self.options.beam_offset)
        keep = (ranges > 0.0) & (ranges < self.options.max_range)
        r = ranges[keep]
        a = ang[keep]
        pts = np.column_stack([r * np.cos(a), r * np.sin(a)])
        if tag == "RLASER":
            pts = -pts  # the rear laser looks backwards: turned by pi; its pose is not used
            pts.flags.writeable = False
            return float(t_arr[0]), _Item(lineno, tag, points=pts)
        pts[:, 0] += self.options.laser_offset
        pts.flags.writeable = False
        robot = Pose.from_array(compose(poses[0:3], self._mount_inv))
        return float(t_arr[0]), _Item(lineno, tag, pose=robot, points=pts)

    # ------------------------------------------------------------------ converting, in order

    def _convert(self, t: float, it: _Item) -> Iterator[Record]:
        st = self._st
        recs: list[Record] = []
        if it.tag == "FLASER":
            assert it.pose is not None
            assert it.points is not None
            if self.options.initial_pose and not st.seen_scan:
                recs.append(InitialPoseRecord(t=t, pose=it.pose, cov=_INITIAL_COV.copy()))
            if self._odo is not None:
                if t == st.last_odom_t:
                    self._repeat(it, t)
                    return
                recs.append(OdometryRecord(t=t, pose=self._odo.step(it.pose)))
                st.last_odom_t = t
            recs.append(RangePointsRecord(t=t, points=it.points))
            if self.options.poses_are_truth:
                recs.append(GroundTruthRecord(t=t, pose=it.pose))
            st.seen_scan = True
        elif it.tag == "RLASER":
            assert it.points is not None
            recs.append(RangePointsRecord(t=t, points=it.points))
        elif it.tag == "ODOM":
            assert it.pose is not None
            if self.options.initial_pose and not st.seen_scan:
                self.stats.ignored["ODOM lines before the first scan"] += 1
                return
            if t == st.last_odom_t:
                self._repeat(it, t)
                return
            recs.append(OdometryRecord(t=t, pose=it.pose))
            st.last_odom_t = t
        else:  # TRUEPOS
            assert it.pose is not None
            recs.append(GroundTruthRecord(t=t, pose=it.pose))
        if not st.started:
            st.started = True
            values: dict[str, ContextValue] = {"source": "carmen"}
            if self._odo is not None:
                values.update(self._odo.model.context_values())
            else:
                values["odometry"] = "log"
            values.update(st.params)
            if self.options.beam_offset != 0.0:
                values["carmen_beam_offset_deg"] = math.degrees(self.options.beam_offset)
            recs.insert(0, ContextRecord(t=t, values=values))
        for r in recs:
            self.stats.written[r.type] += 1
            yield r

    def _repeat(self, it: _Item, t: float) -> None:
        self.stats.out_of_order.append(
            (it.lineno, f"{self.name}:{it.lineno}: {it.tag}: time {t:.6f} repeats the previous "
                        "odometry record's: skipped")
        )


def read_carmen(path: str | Path, options: CarmenOptions | None = None) -> CarmenReader:
    """A :class:`CarmenReader` over ``path``: iterate it for the records, then read ``stats``.

    Records come in time order, each a :mod:`fusion.types` record: ``range_points`` in the
    ``base`` frame (metres), ``odometry`` in the ``odom`` frame, ``ground_truth`` and
    ``initial_pose`` in the ``field`` frame (metres, radians).
    """
    return CarmenReader(path, options)
