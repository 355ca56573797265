"""CARMEN logs (``.log``, ``.clf``, gzipped or not) to records of the project's log format.

A CARMEN log is one message a line, its type first. The lines read here:

``FLASER n r1 .. rn x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp``
    A front laser scan: ``n`` ranges (metres) and the pose of the laser (``x y theta``) and
    of the robot's odometry. Beam ``k`` lies at ``-90 deg + k * 180 / n`` for ``n`` = 180
    or 360 and at ``-90 deg + k * 180 / (n - 1)`` for 181 or 361, counter-clockwise from
    the laser's x axis, turned by the beam offset. Written as ``range_points`` in the
    robot frame and, with ``poses_are_truth``, the pose as ``ground_truth``.
``RLASER ...``
    The same for a rear laser, which looks backwards: its points are turned by ``pi``
    into the robot frame; its pose is never used.
``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r1 .. rn
m e1 .. em laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety
side_safety turn_axis ipc_timestamp hostname logger_timestamp``
    A front laser scan of the newer CARMEN logger (0.7 and later): beam ``k`` at
    ``start_angle + k * resolution`` (radians, laser frame, turned by the beam offset), the
    laser's pose and the robot's, from which the laser's mounting on the robot follows:
    the points are written in the robot frame, the robot's pose is the pose (the
    ``laser_offset`` option is not applied: the line says where the laser is).
``RAWLASER1 type start_angle fov resolution max_range accuracy remission_mode n r1 .. rn m
e1 .. em ipc_timestamp hostname logger_timestamp``
    The same scan without poses; in a log with ``ROBOTLASER1`` lines it repeats them and
    is ignored (counted), else its points are written as a ``FLASER`` scan's, without a
    pose.
``ODOM x y theta tv rv accel ipc_timestamp hostname logger_timestamp``
    Cumulative odometry, written as ``odometry`` (one control cycle each).
``TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp``
    The true pose (CARMEN's simulator), written as ``ground_truth``.
``PARAM name value ...``
    Read for ``robot_frontlaser_offset`` (reported in the context record) and for the front
    laser's ``fov`` and ``resolution`` (``laser_front_laser_*`` or ``laser_frontlaser_*``),
    else ignored. A ``FLASER`` scan of 180, 181, 360 or 361 beams follows the convention
    above; of another count, its beams are ``resolution`` degrees apart (else they span
    ``fov``, radians or degrees; else 180 deg, with a warning), centred on the laser's x
    axis. (A laser mounted upside down, ``flipped``, needs nothing: CARMEN's driver reverses
    its ranges before they are logged.)
``#`` lines, ``NEFF`` and every other type are counted, by type, and skipped.

The log is read twice. The first pass surveys it and decides, per log, what the second
pass applies (all of it in the ``context`` record, and in one summary line):

- **Time** (:mod:`fusion.importers.carmen_time`): the logger clock when it orders the
  records, else the ipc clock, else the logger's stamps spread evenly between their
  changes, else the record order; one warning says which and why.
- **Repeats and zeros.** An ``ODOM`` line right after a scan line (``FLASER``,
  ``ROBOTLASER1``; or after several, one scan written as two kinds of line) with exactly
  its pose is the writer's repeat of the scan's pose (the corrected logs write one after
  every scan, stamped 0 or with left-over memory): ignored, counted. An ``ODOM`` of
  zeros after the odometry has left the origin is a reset, not a pose: ignored, counted.
- **No-returns** (:mod:`fusion.importers.carmen_beams`): the log's own no-return
  reading, found as a spike at the top of its ranges; readings at or above it (and
  ``<= 0``) are dropped, as are stuck beams (one value in nearly every scan).
- **Beam offset**: estimated from the scans at their poses; applied when it is
  significant (:func:`fusion.importers.carmen_beams.significant`: three standard errors
  from 0, known to 0.1 deg, and both halves of the scans agree), else the stated
  convention holds.
  The laser's forward offset is estimated the same way and reported beside
  ``PARAM robot_frontlaser_offset``, not applied (``laser_offset`` applies one).

Assumptions, stated once:

- **Frames.** The ``x y theta`` of a ``FLASER`` line is the pose of the laser. In the
  corrected (scan-matched) logs it equals the line's odometry pose and the following
  ``ODOM`` pose, so the robot frame is taken to *be* the laser frame. ``laser_offset``
  (metres, along the robot's x axis) moves the laser ahead of the robot's centre: the
  points get ``+laser_offset`` in x and the robot's pose is the laser's moved back by it.
- **Order.** With a clock, lines up to ``reorder_window`` seconds out of order are put
  back in time order (the Intel log's ``ODOM`` times jitter); a record earlier than one
  already written is skipped and counted, and so is an ``ODOM`` at the time of the
  previous odometry record (a second cycle at one instant).
- **Bad lines** are skipped and counted with their line numbers; reading goes on.
"""

from __future__ import annotations

import gzip
import io
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fusion.errors import InputError, reading
from fusion.geometry import compose, relative, transform_points
from fusion.importers.carmen_beams import (
    MaxRange,
    OffsetEstimate,
    ScanSample,
    detect_max_range,
    estimate_offsets,
    significant,
    stuck_beams,
)
from fusion.importers.carmen_time import TimeConfig, Timing, assign_times, token_quantum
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
_DATA = {"FLASER": 1, "RLASER": 2, "ODOM": 0, "TRUEPOS": 3, "ROBOTLASER1": 1, "RAWLASER1": 1}
_LASERS = ("FLASER", "RLASER", "ROBOTLASER1", "RAWLASER1")
_FRONT = ("ROBOTLASER1", "FLASER", "RAWLASER1")
"""The front-laser lines, in the order they are preferred when a log has several kinds (the
newer logger writes each scan as ``RAWLASER1`` and again as ``ROBOTLASER1``, with poses;
a converted log may have ``FLASER`` lines beside them)."""
_MAX_BEAMS = 100_000
_TURN = 2.0 * math.pi + 1e-6
_LASER_PARAMS = {f"laser_front{sep}laser_{key}": key for sep in ("_", "")
                 for key in ("fov", "resolution")}
"""The ``PARAM`` names of the front laser's layout (both spellings the logs use)."""
_PLAUSIBLE = {"fov": 360.0, "resolution": 10.0}
"""The largest value of each (the field of view in radians or degrees, the resolution in
degrees)."""
_INITIAL_COV = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
_MAX_SAMPLE = 8192
_REPEAT = "ODOM lines repeating the scan's pose"
_ZERO = "ODOM lines of zeros after the robot moved"
_FEW_ODOM = 0.5
"""With fewer kept ``ODOM`` lines than this per ``FLASER`` line, the log's odometry is also
its scan lines' own odometry poses (orebro: 18 ``ODOM`` lines besides the repeats, 237
scans)."""
_FEW = "few ODOM lines"
_ORDER = "record order"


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
    max_range : float or None
        Readings at or above it are no-returns (metres); None detects the log's own
        no-return reading (:func:`fusion.importers.carmen_beams.detect_max_range`).
    laser_offset : float
        The laser's position ahead of the robot's centre along its x axis, metres.
    beam_offset : float or None
        Radians added to every beam's bearing (:func:`beam_angles`), counter-clockwise;
        None estimates it from the scans (applied when significant, else 0).
    reorder_window : float
        Seconds: lines up to this much earlier than the latest line read are put back in
        time order (the Intel log's ``ODOM`` times jitter by up to 0.6 s); earlier ones
        are skipped as out of order. Also the clock check's tolerance.
    """

    poses_are_truth: bool = False
    synthetic: SyntheticOdometryModel | None = None
    initial_pose: bool = False
    max_range: float | None = None
    laser_offset: float = 0.0
    beam_offset: float | None = None
    reorder_window: float = 2.0


@dataclass(frozen=True, slots=True)
class _Item:
    """One parsed data line."""

    lineno: int
    tag: str
    logger: float
    ipc: float
    quanta: tuple[float, float]
    pose: FloatArray  # FLASER: laser pose, field; ROBOTLASER1: robot pose; ODOM: odom;
    # TRUEPOS: field; RLASER, RAWLASER1: nan
    ranges: FloatArray | None = None
    odom: FloatArray | None = None  # FLASER, ROBOTLASER1: the line's own odometry pose
    layout: tuple[float, float] | None = None  # ROBOTLASER1, RAWLASER1: first beam, step
    mount: FloatArray | None = None  # ROBOTLASER1: the laser's pose in the robot frame


@dataclass
class _Scans:
    """A sample of one kind of front-laser line's scans, by beam count."""

    scans: dict[int, list[FloatArray]] = field(default_factory=dict)
    scan_poses: dict[int, list[FloatArray]] = field(default_factory=dict)
    stride: dict[int, int] = field(default_factory=dict)
    seen: dict[int, int] = field(default_factory=dict)
    lines: list[int] = field(default_factory=list)

    def add_scan(self, ranges: FloatArray, pose: FloatArray) -> None:
        """Keep every ``stride``-th scan of its beam count; the stride doubles when full
        (``pose`` nan: a scan without one, kept for the no-return and stuck-beam tests)."""
        n = len(ranges)
        k = self.seen.get(n, 0)
        self.seen[n] = k + 1
        stride = self.stride.setdefault(n, 1)
        if k % stride:
            return
        self.scans.setdefault(n, []).append(ranges)
        self.scan_poses.setdefault(n, []).append(pose)
        if len(self.scans[n]) >= _MAX_SAMPLE:
            self.scans[n] = self.scans[n][::2]
            self.scan_poses[n] = self.scan_poses[n][::2]
            self.stride[n] = stride * 2


@dataclass
class _Survey:
    """What the first pass collects."""

    kinds: list[int] = field(default_factory=list)
    logger: list[float] = field(default_factory=list)
    ipc: list[float] = field(default_factory=list)
    q_logger: list[float] = field(default_factory=list)
    q_ipc: list[float] = field(default_factory=list)
    poses: list[FloatArray] = field(default_factory=list)
    excluded: dict[int, str] = field(default_factory=dict)
    front: dict[str, _Scans] = field(default_factory=dict)  # by tag, _FRONT's

    def front_scans(self) -> tuple[str, _Scans]:
        """The kind of front-laser line the log is read with, the first of :data:`_FRONT`
        it has (the others repeat the same scans with less in them, and are excluded),
        and its scans ("" and none when it has no scan)."""
        chosen = next((tag for tag in _FRONT if tag in self.front), "")
        for tag, sc in self.front.items():
            if tag != chosen:
                for k in sc.lines:
                    self.excluded[k] = f"{tag} lines (the {chosen} lines hold the same scans)"
        return chosen, self.front.get(chosen, _Scans())


@dataclass(frozen=True, slots=True)
class Decisions:
    """What the survey decided for a log (all of it is written in the context record).

    Attributes
    ----------
    timing : Timing
        The data lines' times and where they come from.
    excluded : dict
        Data-line index to the reason it is ignored (repeats, zeros).
    max_range : MaxRange
        The no-return reading (detected, or the option's).
    max_range_source : str
        ``detected``, ``none found`` or ``option``.
    stuck : dict
        Beam count to the indices of its stuck beams.
    beams : dict
        Beam count to the number of scans with it.
    offsets : OffsetEstimate or None
        The estimate (None when the option gave the beam offset).
    beam_offset : float
        The beam offset applied, radians.
    beam_offset_source : str
        ``option``, ``estimated`` or ``stated convention`` (the estimate not significant).
    odom_lines : int
        The ``ODOM`` lines kept (neither repeats nor zeros).
    front : str
        The kind of front-laser line the log is read with (``ROBOTLASER1``, ``FLASER``,
        ``RAWLASER1``; "" when it has none).
    layout_note : str
        What was assumed of a ``FLASER`` scan's beams that no line or ``PARAM`` states
        ("" when nothing was).
    scan_odometry : str
        Why each scan line's own odometry pose is also written as an ``odometry``
        record at the scan's time ("" when it is not): ``few ODOM lines`` (fewer kept
        than one per two scans) or ``record order`` (the time is the record order, so a
        scan's time is its place in the file and the ``ODOM`` lines around it do not
        say where the robot was when it was taken; the scan line's own pose does).
    """

    timing: Timing
    excluded: dict[int, str]
    max_range: MaxRange
    max_range_source: str
    stuck: dict[int, list[int]]
    beams: dict[int, int]
    offsets: OffsetEstimate | None
    beam_offset: float
    beam_offset_source: str
    odom_lines: int = 0
    scan_odometry: str = ""
    layout_note: str = ""
    front: str = ""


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
        Filled in while iterating; complete when the iteration ends (with the one-line
        ``decided`` summary and the time ``warnings``).
    decisions : Decisions or None
        What the survey decided; set when the iteration starts.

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
        self.decisions: Decisions | None = None
        self._odo: SyntheticOdometry | None = None
        self._mount_inv = np.array([-self.options.laser_offset, 0.0, 0.0])
        self._angles: dict[int, FloatArray] = {}
        self._layouts: dict[int, tuple[float, float]] = {}  # ROBOTLASER1, RAWLASER1
        self._laser: dict[str, float] = {}  # the front laser's PARAM lines
        self._params: dict[str, ContextValue] = {}
        self._last_odom_t = -math.inf
        self._started = False
        self._seen_scan = False
        self._scan_odom = False

    # ------------------------------------------------------------------ reading

    def _open(self) -> io.TextIOWrapper:
        with reading(self.name), self.path.open("rb") as fh:
            magic = fh.read(2)
        if magic == b"\x1f\x8b":
            return io.TextIOWrapper(
                gzip.GzipFile(self.path, "rb"), encoding="utf-8", errors="replace"
            )
        return io.TextIOWrapper(io.FileIO(self.path, "r"), encoding="utf-8", errors="replace")

    def _items(self) -> Iterator[_Item]:
        """The data lines, parsed; everything else counted in ``self.stats``."""
        with self._open() as fh:
            lineno = 0
            try:
                for lineno, line in enumerate(fh, start=1):
                    self.stats.read += 1
                    item = self._parse(lineno, line)
                    if item is not None:
                        yield item
            except (OSError, EOFError) as exc:  # a truncated or corrupt .gz
                self.stats.malformed.append(
                    (lineno + 1, f"{self.name}:{lineno + 1}: cannot read further: {exc}")
                )

    def __iter__(self) -> Iterator[Record]:
        self.stats = ImportStats(self.name)
        dec = self._survey()
        self.decisions = dec
        self.stats = ImportStats(self.name)
        scan_odo = self._scan_odometry_text(dec) if dec.scan_odometry and \
            self.options.synthetic is None else ""
        # one warning says what was done about the clock and, with it, about the odometry
        said = "; ".join(w for w in (dec.timing.warning, dec.layout_note, scan_odo) if w)
        if said:
            self.stats.warnings.append(f"{self.name}: warning: {said}")
        self._odo = SyntheticOdometry(self.options.synthetic) if self.options.synthetic else None
        self._last_odom_t = -math.inf
        self._started = False
        self._seen_scan = False
        self._scan_odom = bool(dec.scan_odometry) and self._odo is None
        clocked = dec.timing.source in ("logger", "ipc")
        buf: ReorderBuffer[_Item] = ReorderBuffer(self.options.reorder_window if clocked else 0.0)
        for k, it in enumerate(self._items()):
            reason = dec.excluded.get(k)
            if reason is not None:
                self.stats.ignored[reason] += 1
                continue
            t = float(dec.timing.times[k])
            if not buf.push(t, it):
                self._late(it, t, buf.released_t)
                continue
            for t_r, it_r in buf.pop_ready():
                yield from self._convert(t_r, it_r)
        for t_r, it_r in buf.drain():
            yield from self._convert(t_r, it_r)
        self.stats.decided = self._decided(dec)
        if not self.stats.written:
            raise InputError.single(
                self.name, 0, 0, "(file)",
                "no FLASER, RLASER, ROBOTLASER1, RAWLASER1, ODOM or TRUEPOS line could be read: "
                "not a CARMEN log?",
            )

    # ------------------------------------------------------------------ the survey

    def _survey(self) -> Decisions:
        sv = _Survey()
        self._params = {}
        self._laser = {}
        self._layouts = {}
        # the poses of the scan lines since the last other line: an ODOM line with one of
        # them repeats it (a log may write each scan as two kinds of line)
        run: list[FloatArray] = []
        moved = False
        for k, it in enumerate(self._items()):
            sv.kinds.append(_DATA[it.tag])
            sv.logger.append(it.logger)
            sv.ipc.append(it.ipc)
            sv.q_logger.append(it.quanta[0])
            sv.q_ipc.append(it.quanta[1])
            sv.poses.append(it.pose)
            if it.tag == "ODOM":
                zero = not np.any(it.pose)
                if any(np.array_equal(it.pose, p) for p in run):
                    sv.excluded[k] = _REPEAT
                elif zero and moved:
                    sv.excluded[k] = _ZERO
                moved = moved or not zero
            if it.tag in _FRONT:
                assert it.ranges is not None
                sc = sv.front.setdefault(it.tag, _Scans())
                sc.lines.append(k)
                # the offsets' estimate matches the scans at the laser's pose
                sc.add_scan(it.ranges, it.pose if it.mount is None else compose(it.pose, it.mount))
            if it.tag in ("FLASER", "ROBOTLASER1"):
                run.append(it.pose)
            elif it.tag != "RAWLASER1":  # a scan without a pose neither adds nor ends one
                run = []
        kind, front = sv.front_scans()
        if kind == "FLASER":
            self._layouts = {}  # the lines left out state layouts the FLASER lines do not
        kinds = np.array(sv.kinds, dtype=np.int64)
        keep = np.array([k not in sv.excluded for k in range(len(kinds))], dtype=bool)
        poses = np.array(sv.poses, dtype=np.float64).reshape(-1, 3)
        cfg = TimeConfig(window=self.options.reorder_window)
        sub = assign_times(
            np.array(sv.logger)[keep], np.array(sv.ipc)[keep],
            (np.array(sv.q_logger)[keep], np.array(sv.q_ipc)[keep]), kinds[keep], poses[keep], cfg,
        )
        times = np.full(len(kinds), math.nan)
        times[keep] = sub.times
        timing = Timing(sub.source, times, sub.placed, sub.checks, sub.warning)
        n_scans = sum(front.seen.values())
        n_odom = int(np.sum((kinds == _DATA["ODOM"]) & keep))
        dec = self._decide_beams(front, sv.excluded, timing)
        why = ""
        posed = kind in ("FLASER", "ROBOTLASER1")  # scan lines with an odometry pose
        if posed and n_scans and n_odom < _FEW_ODOM * n_scans:
            why = _FEW
        elif posed and n_scans and timing.source == _ORDER:
            why = _ORDER
        return replace(dec, odom_lines=n_odom, scan_odometry=why, front=kind)

    def _scan_odometry_text(self, dec: Decisions) -> str:
        n_scans = sum(dec.beams.values())
        if dec.scan_odometry == _FEW:
            repeats = list(dec.excluded.values()).count(_REPEAT)
            why = (f"only {dec.odom_lines} ODOM lines besides {repeats} repeating the scans' "
                   f"poses, fewer than one per two of its {n_scans} scans")
        else:
            why = ("with the record order a scan's time is its place in the file, so the "
                   "ODOM lines around it do not say where the robot was at the scan")
        return (f"{why}: each {dec.front} line's own odometry pose is also an odometry record "
                "at the scan's time (the ODOM lines kept as well)")

    def _decide_beams(self, sv: _Scans, excluded: dict[int, str], timing: Timing) -> Decisions:
        scans = {n: np.array(v, dtype=np.float64) for n, v in sv.scans.items()}
        if self.options.max_range is not None:
            mr = MaxRange(self.options.max_range, self.options.max_range, 0)
            mr_source = "option"
        else:
            every = np.concatenate([a.ravel() for a in scans.values()]) if scans else np.zeros(0)
            mr = detect_max_range(every)
            mr_source = "detected" if math.isfinite(mr.cutoff) else "none found"
        stuck = {n: [int(b) for b in stuck_beams(a)] for n, a in scans.items()}
        offsets: OffsetEstimate | None = None
        if self.options.beam_offset is not None:
            beam, source = self.options.beam_offset, "option"
        else:
            beam, source = 0.0, "stated convention"
            if scans:
                n = max(sv.seen, key=lambda b: sv.seen[b])
                posed = np.all(np.isfinite(np.array(sv.scan_poses[n])), axis=1)
                r = scans[n][posed]
                r[(r >= mr.cutoff) | (r <= 0.0)] = np.nan
                r[:, stuck[n]] = np.nan
                if len(r):
                    sample = ScanSample(r, np.array(sv.scan_poses[n])[posed],
                                        self._bearings(n, 0.0))
                    offsets = estimate_offsets(sample)
                    if significant(sample, offsets):
                        beam, source = offsets.beam, "estimated"
        self._angles = {n: self._bearings(n, beam) for n in (*_BEAM_COUNTS, *sv.seen)}
        odd = [n for n in sorted(sv.seen) if n not in _BEAM_COUNTS and n not in self._layouts]
        assumed = [n for n in odd if self._flaser_step(n)[1].startswith("taken")]
        note = ""
        if assumed:
            note = (f"FLASER scans of {', '.join(map(str, assumed))} beams: no PARAM states "
                    "the front laser's resolution or field of view; the beams are taken to "
                    "span 180 deg, centred on the laser's x axis")
        return Decisions(timing, excluded, mr, mr_source, stuck, dict(sv.seen), offsets,
                         beam, source, layout_note=note)

    def _bearings(self, n: int, offset: float) -> FloatArray:
        """The bearings of a scan of ``n`` beams: the layout its lines state
        (``ROBOTLASER1``, ``RAWLASER1``), else the ``FLASER`` layout (the convention, else
        the ``PARAM`` lines')."""
        layout = self._layouts.get(n)
        if layout is not None:
            return np.asarray(layout[0] + offset + np.arange(n) * layout[1], dtype=np.float64)
        if n in _BEAM_COUNTS:
            b = beam_angles(n)
        else:
            step = self._flaser_step(n)[0]
            b = (np.arange(n) - 0.5 * (n - 1)) * step
        return np.asarray(b + offset, dtype=np.float64)

    def _flaser_step(self, n: int) -> tuple[float, str]:
        """The angle between two beams of a ``FLASER`` scan of ``n`` beams whose count has
        no convention (radians), and where it comes from."""
        res, fov = self._laser.get("resolution"), self._laser.get("fov")
        if res is not None and res > 0.0:
            return math.radians(res), f"{res:g} deg apart (PARAM resolution)"
        if fov is not None and fov > 0.0:
            span = fov if fov <= 2.0 * math.pi + 1e-6 else math.radians(fov)
            return span / (n - 1), f"spanning {math.degrees(span):g} deg (PARAM fov)"
        return math.pi / (n - 1), "taken to span 180 deg"

    # ------------------------------------------------------------------ bookkeeping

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

    @staticmethod
    def _stamp(token: str) -> float:
        """A time stamp as written; ``nan`` when it is not a number (it then has no time)."""
        try:
            return float(token)
        except ValueError:
            return math.nan

    # ------------------------------------------------------------------ parsing a line

    def _parse(self, lineno: int, line: str) -> _Item | None:
        tokens = line.split()
        if not tokens:
            return None
        tag = tokens[0]
        if tag.startswith("#"):
            self.stats.ignored["comment lines"] += 1
            return None
        if tag == "PARAM":
            self.stats.ignored["PARAM lines"] += 1
            name = tokens[1] if len(tokens) >= 3 else ""
            key = "offset" if name == "robot_frontlaser_offset" else _LASER_PARAMS.get(name)
            if key is not None:
                try:
                    value = float(tokens[2])
                except ValueError:
                    self._bad(lineno, tag, f"field 3 is not a number: {tokens[2]!r}")
                    return None
                if key == "offset":
                    self._params["carmen_frontlaser_offset_m"] = value
                elif 0.0 < value <= _PLAUSIBLE[key]:
                    self._laser[key] = value
                else:
                    self._bad(lineno, tag, f"{name} {tokens[2]} is not in (0, {_PLAUSIBLE[key]:g}]")
            return None
        if tag not in _DATA:
            self.stats.unknown[tag] += 1
            return None
        if tag in ("FLASER", "RLASER"):
            return self._parse_laser(lineno, tag, tokens)
        if tag in ("ROBOTLASER1", "RAWLASER1"):
            return self._parse_robotlaser(lineno, tag, tokens)
        if len(tokens) != 10:
            self._bad(lineno, tag, f"expected 10 fields, found {len(tokens)}")
            return None
        pose = self._numbers(lineno, tag, tokens, range(1, 4))
        if pose is None:
            return None
        return _Item(lineno, tag, self._stamp(tokens[9]), self._stamp(tokens[7]),
                     (token_quantum(tokens[9]), token_quantum(tokens[7])), pose)

    def _parse_laser(self, lineno: int, tag: str, tokens: list[str]) -> _Item | None:
        if len(tokens) < 2:
            self._bad(lineno, tag, "no beam count")
            return None
        try:
            n = int(tokens[1])
        except ValueError:
            self._bad(lineno, tag, f"field 2 (beam count) is not an integer: {tokens[1]!r}")
            return None
        if not 2 <= n <= _MAX_BEAMS:
            self._bad(lineno, tag, f"beam count {n} out of range (2 to {_MAX_BEAMS})")
            return None
        expected = n + 11
        if len(tokens) != expected:
            self._bad(lineno, tag, f"expected {expected} fields for {n} beams, found {len(tokens)}")
            return None
        ranges = self._numbers(lineno, tag, tokens, range(2, 2 + n))
        poses = self._numbers(lineno, tag, tokens, range(2 + n, 8 + n))
        if ranges is None or poses is None:
            return None
        laser = tag == "FLASER"
        pose = poses[0:3] if laser else np.full(3, math.nan)
        return _Item(lineno, tag, self._stamp(tokens[10 + n]), self._stamp(tokens[8 + n]),
                     (token_quantum(tokens[10 + n]), token_quantum(tokens[8 + n])), pose, ranges,
                     poses[3:6] if laser else None)

    def _parse_robotlaser(self, lineno: int, tag: str, tokens: list[str]) -> _Item | None:
        head = self._numbers(lineno, tag, tokens, range(1, min(9, len(tokens))))
        if head is None:
            return None
        if len(head) < 8 or head[7] != int(head[7]):
            self._bad(lineno, tag, "no beam count in field 9" if len(head) < 8 else
                      f"field 9 (beam count) is not a count: {tokens[8]!r}")
            return None
        n = int(head[7])
        if not 1 <= n <= _MAX_BEAMS:
            self._bad(lineno, tag, f"beam count {n} out of range (1 to {_MAX_BEAMS})")
            return None
        start, step = float(head[1]), float(head[3])
        if not (0.0 < step and (n - 1) * step <= _TURN and abs(start) <= _TURN):
            self._bad(lineno, tag, f"beams at {tokens[2]} + k * {tokens[4]} rad: not within a "
                      "turn (field 3, the first beam, and field 5, the resolution)")
            return None
        m_at = 9 + n
        fixed = 24 if tag == "ROBOTLASER1" else 13  # the fields besides the beams' and remissions'
        m = int(tokens[m_at]) if len(tokens) > m_at and tokens[m_at].isdecimal() else -1
        if m < 0:
            self._bad(lineno, tag, f"field {m_at + 1} (remission count) is not a count"
                      if len(tokens) > m_at else f"expected at least {n + fixed} fields "
                      f"for {n} beams, found {len(tokens)}")
            return None
        expected = n + m + fixed
        if len(tokens) != expected:
            self._bad(lineno, tag, f"expected {expected} fields for {n} beams and {m} "
                      f"remissions, found {len(tokens)}")
            return None
        known = self._layouts.setdefault(n, (start, step))
        if abs(known[0] - start) > 1e-6 or abs(known[1] - step) > 1e-9:
            self._bad(lineno, tag, f"beams at {start:g} + k * {step:g} rad, not as the log's "
                      f"first scan of {n} beams ({known[0]:g} + k * {known[1]:g})")
            return None
        ranges = self._numbers(lineno, tag, tokens, range(9, 9 + n))
        if ranges is None:
            return None
        base = m_at + 1 + m
        if tag == "RAWLASER1":
            return _Item(lineno, tag, self._stamp(tokens[base + 2]), self._stamp(tokens[base]),
                         (token_quantum(tokens[base + 2]), token_quantum(tokens[base])),
                         np.full(3, math.nan), ranges, None, (start, step))
        poses = self._numbers(lineno, tag, tokens, range(base, base + 6))
        if poses is None:
            return None
        robot = poses[3:6]
        return _Item(lineno, tag, self._stamp(tokens[base + 13]), self._stamp(tokens[base + 11]),
                     (token_quantum(tokens[base + 13]), token_quantum(tokens[base + 11])),
                     robot, ranges, robot, (start, step), relative(robot, poses[0:3]))

    # ------------------------------------------------------------------ converting, in order

    def _points(self, ranges: FloatArray) -> FloatArray:
        dec = self.decisions
        assert dec is not None
        n = len(ranges)
        keep = (ranges > 0.0) & (ranges < dec.max_range.cutoff)
        keep[dec.stuck.get(n, [])] = False
        r = ranges[keep]
        a = self._angles[n][keep]
        return np.column_stack([r * np.cos(a), r * np.sin(a)])

    def _convert(self, t: float, it: _Item) -> Iterator[Record]:
        recs: list[Record] = []
        if it.tag in _LASERS:
            assert it.ranges is not None
            pts = self._points(it.ranges)
            if it.tag in ("RLASER", "RAWLASER1"):
                if it.tag == "RLASER":
                    pts = -pts  # the rear laser looks backwards: turned by pi
                pts.flags.writeable = False  # no pose: only the points
                recs.append(RangePointsRecord(t=t, points=pts))
            else:
                if it.mount is None:
                    pts[:, 0] += self.options.laser_offset
                    pose = Pose.from_array(compose(it.pose, self._mount_inv))
                else:  # the line says where the laser is on the robot
                    pts = transform_points(it.mount, pts)
                    pose = Pose.from_array(it.pose)
                pts.flags.writeable = False
                if self.options.initial_pose and not self._seen_scan:
                    recs.append(InitialPoseRecord(t=t, pose=pose, cov=_INITIAL_COV.copy()))
                if self._odo is not None:
                    if t == self._last_odom_t:
                        self._repeat(it, t)
                        return
                    recs.append(OdometryRecord(t=t, pose=self._odo.step(pose)))
                    self._last_odom_t = t
                elif self._scan_odom and it.odom is not None and t != self._last_odom_t:
                    recs.append(OdometryRecord(t=t, pose=Pose.from_array(it.odom)))
                    self._last_odom_t = t
                recs.append(RangePointsRecord(t=t, points=pts))
                if self.options.poses_are_truth:
                    recs.append(GroundTruthRecord(t=t, pose=pose))
                self._seen_scan = True
        elif it.tag == "ODOM":
            if self._odo is not None:
                self.stats.ignored["ODOM lines (synthetic odometry)"] += 1
                return
            if self.options.initial_pose and not self._seen_scan:
                self.stats.ignored["ODOM lines before the first scan"] += 1
                return
            if t == self._last_odom_t:
                self._repeat(it, t)
                return
            recs.append(OdometryRecord(t=t, pose=Pose.from_array(it.pose)))
            self._last_odom_t = t
        else:  # TRUEPOS
            recs.append(GroundTruthRecord(t=t, pose=Pose.from_array(it.pose)))
        if not self._started:
            self._started = True
            recs.insert(0, ContextRecord(t=t, values=self._context()))
        for r in recs:
            self.stats.written[r.type] += 1
            yield r

    def _repeat(self, it: _Item, t: float) -> None:
        self.stats.out_of_order.append(
            (it.lineno, f"{self.name}:{it.lineno}: {it.tag}: time {t:.6f} repeats the previous "
                        "odometry record's: skipped")
        )

    # ------------------------------------------------------------------ what was decided

    def _context(self) -> dict[str, ContextValue]:
        dec = self.decisions
        assert dec is not None
        values: dict[str, ContextValue] = {"source": "carmen"}
        if self._odo is not None:
            values.update(self._odo.model.context_values())
        else:
            values["odometry"] = "log"
        values.update(self._params)
        values["carmen_time_source"] = dec.timing.source
        values["carmen_beams"] = ", ".join(f"{n} x{c}" for n, c in sorted(dec.beams.items()))
        values["carmen_max_range_m"] = (dec.max_range.value
                                        if math.isfinite(dec.max_range.value) else None)
        values["carmen_max_range_source"] = dec.max_range_source
        values["carmen_no_returns"] = dec.max_range.count
        stuck = [f"{n}:{b}" for n, bs in sorted(dec.stuck.items()) for b in bs]
        values["carmen_stuck_beams"] = ", ".join(stuck) if stuck else ""
        values["carmen_beam_offset_deg"] = math.degrees(dec.beam_offset)
        values["carmen_beam_offset_source"] = dec.beam_offset_source
        if dec.offsets is not None and math.isfinite(dec.offsets.beam_se):
            o = dec.offsets
            values["carmen_beam_offset_estimate_deg"] = math.degrees(o.beam)
            values["carmen_beam_offset_se_deg"] = math.degrees(o.beam_se)
        if dec.offsets is not None and math.isfinite(dec.offsets.forward_se):
            values["carmen_forward_offset_estimate_m"] = dec.offsets.forward
            values["carmen_forward_offset_se_m"] = dec.offsets.forward_se
        values["carmen_data_lines"] = len(dec.timing.times)
        values["carmen_repeats_ignored"] = sum(1 for v in dec.excluded.values() if v == _REPEAT)
        values["carmen_zero_odom_ignored"] = sum(1 for v in dec.excluded.values() if v == _ZERO)
        values["carmen_lines_placed_by_order"] = dec.timing.placed
        if self._odo is None:
            values["carmen_odometry_source"] = ("ODOM and scan lines" if self._scan_odom
                                                else "ODOM lines")
        return values

    def _decided(self, dec: Decisions) -> str:
        beams = ", ".join(f"{c} scans of {n} beams" for n, c in sorted(dec.beams.items()))
        if dec.max_range_source == "none found":
            mr = "no no-return reading found"
        else:
            mr = (f"no-returns at {dec.max_range.value:g} m ({dec.max_range_source}; "
                  f"readings >= {dec.max_range.cutoff:g} m dropped)")
        stuck = sum(len(v) for v in dec.stuck.values())
        parts = [f"{self.name}: time from {dec.timing.source}", beams or "no scans", mr]
        if stuck:
            parts.append(f"{stuck} stuck beam(s) dropped")
        bo = f"beam offset {math.degrees(dec.beam_offset):+.3f} deg ({dec.beam_offset_source}"
        o = dec.offsets
        if o is not None and math.isfinite(o.beam_se):
            bo += (f"; estimate {math.degrees(o.beam):+.3f} +- {math.degrees(o.beam_se):.3f} "
                   f"deg from {o.beam_pairs} scan pairs")
        elif o is not None:
            bo += f"; {o.beam_pairs} scan pairs: too few to estimate"
        parts.append(bo + ")")
        if o is not None and math.isfinite(o.forward_se):
            parts.append(f"laser {o.forward:+.3f} +- {o.forward_se:.3f} m ahead of the pose "
                         f"(estimated from {o.forward_pairs} pairs, not applied)")
        if "carmen_frontlaser_offset_m" in self._params:
            parts.append(f"PARAM robot_frontlaser_offset "
                         f"{self._params['carmen_frontlaser_offset_m']:g}")
        if self._scan_odom:
            parts.append(f"odometry also from each scan line's own pose ({dec.scan_odometry}; "
                         f"{dec.odom_lines} ODOM lines)")
        if dec.timing.placed and dec.timing.source in ("logger", "ipc"):
            parts.append(f"{dec.timing.placed} lines without a usable stamp placed between "
                         "their neighbours")
        return "; ".join(parts)


def read_carmen(path: str | Path, options: CarmenOptions | None = None) -> CarmenReader:
    """A :class:`CarmenReader` over ``path``: iterate it for the records, then read ``stats``.

    Records come in time order, each a :mod:`fusion.types` record: ``range_points`` in the
    ``base`` frame (metres), ``odometry`` in the ``odom`` frame, ``ground_truth`` and
    ``initial_pose`` in the ``field`` frame (metres, radians).
    """
    return CarmenReader(path, options)
