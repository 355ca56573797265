"""The simulated world: one control cycle at a time, through :meth:`World.step`.

Each call to :meth:`World.step` advances the world by one cycle (``1 / rate_hz`` s; the
first call makes the cycle at ``t = 0`` without moving) and returns that cycle's log
records: the context changes, the sensor records that are due, the odometry record and
the ground truth. A :class:`~fusion.sim.behaviour.Command` passed to ``step`` overrides
the behaviour for that cycle (stop, turn in place), which is the hook a closed-loop run
uses to let the engine ask the robot to look around.

Every random choice draws from a stream of its own, derived from the seed and the
component's name (behaviour, other robots, events and each sensor), so that turning one
sensor on or off does not change what the others produce.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from fusion.geometry import compose, wrap_angle
from fusion.sim.behaviour import Command, Controller, OtherRobots, arc_increment
from fusion.sim.events import Action, EventQueue, SimEvent
from fusion.sim.raycast import FreeSpace
from fusion.sim.scenario import (
    ContextScalar,
    CrashEvent,
    KickRestartEvent,
    KidnapEvent,
    PoseSpec,
    Scenario,
    TaskEvent,
)
from fusion.sim.sensors import (
    Camera,
    CameraFrame,
    Compass,
    CompassReading,
    LandmarkDetector,
    Laser,
    LaserScan,
    Odometer,
)
from fusion.types import (
    CompassRecord,
    ContextRecord,
    EventRecord,
    FieldMap,
    FloatArray,
    GroundTruthRecord,
    InitialPoseRecord,
    LandmarksRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
    read_only,
)

__all__ = ["World", "rng_stream"]


def rng_stream(seed: int, name: str) -> np.random.Generator:
    """The random generator of one component: seeded by ``seed`` and the component's name."""
    key = zlib.crc32(name.encode("utf-8"))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))


def _pose_of(spec: PoseSpec) -> FloatArray:
    return np.array([spec.x, spec.y, wrap_angle(math.radians(spec.heading_deg))])


class World:
    """The simulated world of one scenario.

    Parameters
    ----------
    scenario : Scenario
    field_map : FieldMap
        The map the scenario names (loaded by the caller).
    seed : int or None
        Overrides the scenario's ``seed``.

    Attributes
    ----------
    t : float
        Time of the last cycle made, seconds (-1 before the first).
    pose : ndarray, shape (3,)
        The robot's true pose, field frame (metres, radians).
    odom_pose : ndarray, shape (3,)
        Its cumulative odometry pose, odom frame.
    others : OtherRobots
        The other robots (``others.xy``, shape (K, 2), field frame).
    events : list of SimEvent
        The events that took effect so far.
    last_camera, last_laser, last_compass : CameraFrame, LaserScan, CompassReading or None
        The latest raw measurement of each sensor, with its truth (for tests).
    """

    def __init__(self, scenario: Scenario, field_map: FieldMap, seed: int | None = None) -> None:
        self.scenario = sc = scenario
        self.map = field_map
        self.seed = sc.seed if seed is None else seed
        self.dt = 1.0 / sc.rate_hz
        self.n_cycles = math.floor(sc.duration_s * sc.rate_hz + 1e-9) + 1
        self.k = -1
        self.t = -1.0
        wall = field_map.seg_is_wall
        self.free = FreeSpace(
            field_map.bounds(), field_map.seg_start[wall], field_map.seg_end[wall]
        )
        self.radius = sc.robot.radius_m
        rng_b = rng_stream(self.seed, "behaviour")
        if sc.start.pose is not None:
            self.pose = _pose_of(sc.start.pose)
        else:
            margin = getattr(sc.behaviour, "margin_m", 0.3)
            xy = self.free.sample(rng_b, self.radius + margin, tries=4096)
            if xy is None:
                raise ValueError("no free start position on this map")
            self.pose = np.array([xy[0], xy[1], rng_b.uniform(-math.pi, math.pi)])
        self.controller = Controller(sc.behaviour, sc.robot, self.free, rng_b)
        self.others = OtherRobots(
            sc.other_robots, self.free, self.pose[:2], self.radius, rng_stream(self.seed, "others")
        )
        self.rng_events = rng_stream(self.seed, "events")
        self.odometer = Odometer(sc.odometry, rng_stream(self.seed, "odometry"))
        self.odom_pose = self.odometer.pose.copy()
        s = sc.sensors
        self.camera = (
            Camera(s.camera, field_map, rng_stream(self.seed, "camera")) if s.camera else None
        )
        self.laser = Laser(s.laser, field_map, rng_stream(self.seed, "laser")) if s.laser else None
        self.compass = (
            Compass(s.compass, self.radius, self.others.radii, rng_stream(self.seed, "compass"))
            if s.compass else None
        )
        self.landmarks = (
            LandmarkDetector(s.landmarks, field_map, rng_stream(self.seed, "landmarks"))
            if s.landmarks else None
        )
        self.queue = EventQueue(list(sc.events))
        self.events: list[SimEvent] = []
        self.hold_until = -1.0
        self.pushes: list[tuple[int, FloatArray]] = []
        self.last_nearest: float | None = None
        self.last_camera: CameraFrame | None = None
        self.last_laser: LaserScan | None = None
        self.last_compass: CompassReading | None = None

    # ------------------------------------------------------------------ helpers

    @property
    def done(self) -> bool:
        """True when every cycle of the scenario has been made."""
        return self.k + 1 >= self.n_cycles

    def _due(self, rate: float) -> bool:
        ratio = rate / self.scenario.rate_hz
        k = self.k
        return k == 0 or math.floor(k * ratio + 1e-9) > math.floor((k - 1) * ratio + 1e-9)

    def _free_pose(self) -> FloatArray:
        xy = self.free.sample(self.rng_events, self.radius + 0.3, tries=4096)
        if xy is None:  # pragma: no cover - a map without free space fails at start
            return self.pose.copy()
        return np.array([xy[0], xy[1], self.rng_events.uniform(-math.pi, math.pi)])

    def _teleport(self, to: FloatArray, kind: str, flagged: bool) -> None:
        before = Pose.from_array(self.pose)
        self.pose = to
        self.controller.teleported(self.pose)
        self.events.append(SimEvent(self.t, kind, before, Pose.from_array(to), flagged))

    def _crash(self, ev: CrashEvent) -> FloatArray:
        """The field-frame displacement ``(dx, dy, dtheta)`` (3,) of a crash, landing free."""
        rot = math.radians(ev.rotation_deg)
        xy = self.pose[:2]
        tries = 1 if ev.direction_deg is not None else 32
        length = ev.displacement_m
        for _ in range(8):
            for _try in range(tries):
                ang = (
                    math.radians(ev.direction_deg) if ev.direction_deg is not None
                    else float(self.rng_events.uniform(-math.pi, math.pi))
                )
                d = np.array([length * math.cos(ang), length * math.sin(ang)])
                if self.free.is_free((xy + d)[None, :], self.radius)[0]:
                    return np.array([d[0], d[1], rot])
            length *= 0.75
        return np.array([0.0, 0.0, rot])

    def _apply(self, action: Action, context: dict[str, ContextScalar]) -> None:
        if action.kind == "context":
            context.update(action.values)
            return
        if action.kind == "release":
            return
        ev = action.event
        if isinstance(ev, CrashEvent):
            disp = self._crash(ev)
            n = max(1, round(ev.duration_s / self.dt))
            before = Pose.from_array(self.pose)
            self.pushes.append((n, disp / n))
            after = self.pose + disp
            self.events.append(
                SimEvent(self.t, "crash", before, Pose.from_array(after), ev.flagged)
            )
            if ev.flagged:
                context["crash"] = True
                self.queue.push(
                    Action(ev.t + ev.flag_duration_s, "context", values={"crash": False})
                )
        elif isinstance(ev, KidnapEvent):
            to = _pose_of(ev.to) if ev.to is not None else self._free_pose()
            self._teleport(to, "kidnap", False)
        elif isinstance(ev, KickRestartEvent):
            if ev.to is not None:
                self._teleport(_pose_of(ev.to), "kick_restart", True)
            else:
                p = Pose.from_array(self.pose)
                self.events.append(SimEvent(self.t, "kick_restart", p, p, True))
            self.hold_until = max(self.hold_until, ev.t + ev.wait_s)
            context["kick_restart"] = True
            self.queue.push(Action(ev.t + ev.wait_s, "context", values={"kick_restart": False}))
        elif isinstance(ev, TaskEvent):
            context["task"] = ev.task
            self.events.append(SimEvent(self.t, "task"))
        elif ev is not None:
            context.update(ev.values)
            self.events.append(SimEvent(self.t, "context"))

    def _can_move(self, new: FloatArray) -> bool:
        """Whether the robot may step to ``new`` (3,), field frame: clear of walls, and not
        into contact with another robot (unless the step takes it away from it)."""
        if not self.free.is_free(new[None, :2], self.radius)[0]:
            return False
        xy, radii = self.others.xy, self.others.radii
        if len(xy) == 0:
            return True
        gap = np.hypot(xy[:, 0] - new[0], xy[:, 1] - new[1])
        cur = np.hypot(xy[:, 0] - self.pose[0], xy[:, 1] - self.pose[1])
        return not bool(np.any((gap < radii + self.radius + 0.02) & (gap < cur)))

    def _move(self, command: Command) -> FloatArray:
        """Advance the true pose one cycle; returns the true base-frame increment the wheels
        made (3,), which odometry measures (external pushes excluded)."""
        if self.pushes:
            total = np.zeros(3)
            rest = []
            for n, inc in self.pushes:
                total += inc
                if n > 1:
                    rest.append((n - 1, inc))
            self.pushes = rest
            x, y, th = self.pose
            self.pose = np.array([x + total[0], y + total[1], wrap_angle(th + total[2])])
        if self.t < self.hold_until - 1e-9 and command.kind == "behaviour":
            command = Command("stop")
        v, w = self.controller.velocity(self.pose, self.dt, command)
        u = arc_increment(v, w, self.dt)
        new = compose(self.pose, u)
        if (u[0] != 0.0 or u[1] != 0.0) and not self._can_move(new):
            self.controller.blocked(self.pose, self.dt)
            u = np.array([0.0, 0.0, u[2]])
            new = compose(self.pose, u)
        self.pose = new
        return u

    # ------------------------------------------------------------------ the step

    def step(self, command: Command | None = None) -> list[Record]:
        """Make the next control cycle and return its records.

        Parameters
        ----------
        command : Command or None
            Overrides the behaviour for this cycle (None: follow the behaviour). Ignored
            for the first cycle (``t = 0``), which does not move.

        Returns
        -------
        list of Record
            In this order: ``initial_pose`` (first cycle, when the start is known), one
            ``context`` record with every value that changed, ``compass``, ``landmarks``,
            ``range_points`` (camera or laser) when due, then ``odometry`` (odom frame),
            ``ground_truth`` (field frame) and an ``event`` record for each crash, kidnap
            or kick restart that took effect, all stamped with the cycle's time.

        Raises
        ------
        RuntimeError
            When called after the last cycle (see :attr:`done`).
        """
        if self.done:
            raise RuntimeError("the scenario is over: no cycles left")
        sc = self.scenario
        self.k += 1
        self.t = t = self.k / sc.rate_hz
        records: list[Record] = []
        context: dict[str, ContextScalar] = {}
        if self.k == 0:
            if sc.start.known:
                cov = None
                if sc.start.std is not None:
                    cov = np.diag(np.square(np.asarray(sc.start.std, dtype=np.float64)))
                records.append(InitialPoseRecord(t, Pose.from_array(self.pose), cov))
            context.update(sc.context.initial)
        n_events = len(self.events)
        for action in self.queue.due(t):
            self._apply(action, context)
        if self.k > 0:
            u = self._move(command or Command())
            self.odom_pose = self.odometer.advance(u)
            self.others.step(self.dt, self.pose[:2])
        centres, radii = self.others.xy, self.others.radii
        ctx = sc.context
        if ctx.nearest_robot and len(centres) and self._due(ctx.nearest_robot_rate_hz):
            d = float(np.min(np.hypot(centres[:, 0] - self.pose[0], centres[:, 1] - self.pose[1])))
            res = ctx.nearest_robot_resolution_m
            value = round(round(d / res) * res, 6)
            if value != self.last_nearest:
                context["nearest_robot_m"] = value
                self.last_nearest = value
        if context:
            records.append(ContextRecord(t, dict(context)))
        s = sc.sensors
        if self.compass is not None and s.compass is not None and self._due(s.compass.rate_hz):
            reading = self.compass.observe(self.pose, centres)
            self.last_compass = reading
            strength = reading.field_strength if s.compass.field_strength else None
            records.append(CompassRecord(t, reading.heading, strength))
        if (
            self.landmarks is not None and s.landmarks is not None
            and self._due(s.landmarks.rate_hz)
        ):
            records.append(LandmarksRecord(t, self.landmarks.observe(self.pose, centres, radii)))
        if self.camera is not None and s.camera is not None and self._due(s.camera.rate_hz):
            frame = self.camera.observe(self.pose, centres, radii)
            self.last_camera = frame
            points = read_only(np.ascontiguousarray(frame.points, dtype=np.float64))
            records.append(RangePointsRecord(t, points))
        if self.laser is not None and s.laser is not None and self._due(s.laser.rate_hz):
            scan = self.laser.observe(self.pose, centres, radii)
            self.last_laser = scan
            points = read_only(np.ascontiguousarray(scan.points, dtype=np.float64))
            records.append(RangePointsRecord(t, points))
        records.append(OdometryRecord(t, Pose.from_array(self.odom_pose)))
        records.append(GroundTruthRecord(t, Pose.from_array(self.pose)))
        for ev in self.events[n_events:]:
            if ev.kind in ("crash", "kidnap", "kick_restart"):
                records.append(EventRecord(t, ev.kind, {"flagged": ev.flagged}))
        return records
