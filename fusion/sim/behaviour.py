"""Motion of the simulated robot (its behaviours) and of the other robots.

The robot is a unicycle: each cycle its behaviour gives a forward speed ``v`` (m/s) and a
turn rate ``w`` (rad/s), limited in magnitude and acceleration by the scenario's ``robot``
section, and the true base-frame increment over ``dt`` is the exact arc
``(v dt cos(w dt / 2) * sinc, v dt sin(w dt / 2) * sinc, w dt)``. The other robots move in
straight lines between random free targets at constant speed, waiting when the next step
would bring them into contact with another robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from fusion.geometry import wrap_angle
from fusion.sim.raycast import FreeSpace
from fusion.sim.scenario import (
    OtherRobotsSpec,
    RandomPlayBehaviour,
    RobotSpec,
    WaypointsBehaviour,
)
from fusion.types import FloatArray

__all__ = ["DEFAULT_TURN_RATE_DPS", "Command", "Controller", "OtherRobots", "arc_increment"]

_ARRIVE_M = 0.05
_ALIGN_RAD = math.radians(2.0)
_SLOW_M = 0.4
_BLOCKED_S = 2.0

DEFAULT_TURN_RATE_DPS = 60.0
"""Turn rate of the closed loop's look-around behaviour, degrees per second, counter-clockwise.

At 60 deg/s a 90-degree camera sweeps the whole field in 6 s and the engine's 0.5 s
observation window spans 30 degrees of view. It did best of 30, 60 and 90 deg/s on 8 seeds
of a 10 Hz unknown-start match with an earlier engine; ``python -m bench sim`` prints the
closed loop against the open loop with the current one."""


@dataclass(frozen=True, slots=True)
class Command:
    """What the robot is asked to do this cycle (the hook for closed-loop simulation).

    Attributes
    ----------
    kind : {"behaviour", "stop", "turn"}
        ``behaviour``: follow the scenario's behaviour. ``stop``: brake to a standstill
        and hold. ``turn``: stand and turn in place at ``turn_rate_rps`` (to look around).
        The behaviour resumes where it was when the command returns to ``behaviour``.
    turn_rate_rps : float
        Turn rate for ``turn``, rad/s, counter-clockwise positive (limited by the robot).
    """

    kind: Literal["behaviour", "stop", "turn"] = "behaviour"
    turn_rate_rps: float = 1.0


def arc_increment(v: float, w: float, dt: float) -> FloatArray:
    """Base-frame increment (3,) of a unicycle moving at ``v`` m/s and ``w`` rad/s for
    ``dt`` seconds: metres, metres, radians (the exact arc)."""
    dth = w * dt
    half = 0.5 * dth
    sinc = math.sin(half) / half if abs(half) > 1e-9 else 1.0
    dist = v * dt * sinc
    return np.array([dist * math.cos(half), dist * math.sin(half), dth])


class Controller:
    """The robot's behaviour: a go-to-pose controller over waypoints or random targets.

    Parameters
    ----------
    behaviour : WaypointsBehaviour or RandomPlayBehaviour
    robot : RobotSpec
    free : FreeSpace
        Where targets may be drawn (random play) and what blocks the robot.
    rng : numpy.random.Generator
        The behaviour's own stream (random targets and pauses).
    """

    def __init__(
        self, behaviour: WaypointsBehaviour | RandomPlayBehaviour, robot: RobotSpec,
        free: FreeSpace, rng: np.random.Generator,
    ) -> None:
        self.behaviour = behaviour
        self.robot = robot
        self.free = free
        self.rng = rng
        self.vmax = min(behaviour.speed_mps or robot.max_speed_mps, robot.max_speed_mps)
        self.wmax = math.radians(robot.max_turn_dps)
        self.v = 0.0
        self.w = 0.0
        self.index = 0
        self.target: tuple[float, float] | None = None
        self.heading: float | None = None
        self.pause_left = 0.0
        self.blocked_s = 0.0
        self._pending_pause = 0.0
        if isinstance(behaviour, WaypointsBehaviour):
            self._set_waypoint(0)

    def _set_waypoint(self, i: int) -> None:
        assert isinstance(self.behaviour, WaypointsBehaviour)
        wp = self.behaviour.waypoints[i]
        self.index = i
        self.target = (wp.x, wp.y)
        self.heading = None if wp.heading_deg is None else math.radians(wp.heading_deg)
        self._pending_pause = wp.pause_s

    def _next_target(self, pose: FloatArray) -> None:
        b = self.behaviour
        self.blocked_s = 0.0
        if isinstance(b, WaypointsBehaviour):
            nxt = self.index + 1
            if nxt >= len(b.waypoints):
                if not b.loop:
                    self.target = None
                    return
                nxt = 0
            self._set_waypoint(nxt)
            return
        clearance = self.robot.radius_m + b.margin_m
        goal = self.free.sample(self.rng, clearance, start=pose[:2])
        self.target = None if goal is None else (float(goal[0]), float(goal[1]))
        self.heading = None
        lo, hi = b.pause_s
        self._pending_pause = float(self.rng.uniform(lo, hi)) if hi > 0 else 0.0

    def _limit(self, v: float, w: float, dt: float) -> tuple[float, float]:
        dv = self.robot.max_accel_mps2 * dt
        dw = math.radians(self.robot.max_turn_accel_dps2) * dt
        v = min(max(v, self.v - dv), self.v + dv)
        w = min(max(w, self.w - dw), self.w + dw)
        v = min(max(v, -self.vmax), self.vmax)
        w = min(max(w, -self.wmax), self.wmax)
        self.v, self.w = v, w
        return v, w

    def velocity(self, pose: FloatArray, dt: float, command: Command) -> tuple[float, float]:
        """Speeds for this cycle.

        Parameters
        ----------
        pose : ndarray, shape (3,)
            The robot's true pose, field frame (metres, radians).
        dt : float
            Cycle length, seconds.
        command : Command
            What the robot is asked to do.

        Returns
        -------
        v, w : float
            Forward speed (m/s) and turn rate (rad/s), within the robot's limits.
        """
        if command.kind == "stop":
            return self._limit(0.0, 0.0, dt)
        if command.kind == "turn":
            return self._limit(0.0, command.turn_rate_rps, dt)
        if self.pause_left > 0.0:
            self.pause_left -= dt
            return self._limit(0.0, 0.0, dt)
        if self.target is None:
            if isinstance(self.behaviour, RandomPlayBehaviour):
                self._next_target(pose)
            if self.target is None:
                return self._limit(0.0, 0.0, dt)
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        tx, ty = self.target
        dist = math.hypot(tx - x, ty - y)
        if dist < _ARRIVE_M:
            if self.heading is not None:
                err = wrap_angle(self.heading - th)
                if abs(err) > _ALIGN_RAD:
                    return self._limit(0.0, 3.0 * err, dt)
            self.pause_left = self._pending_pause
            self._next_target(pose)
            return self._limit(0.0, 0.0, dt)
        alpha = wrap_angle(math.atan2(ty - y, tx - x) - th)
        w = 3.0 * alpha
        v = 0.0 if abs(alpha) > math.radians(60.0) else self.vmax * math.cos(alpha)
        v = min(v, self.vmax * dist / _SLOW_M + 0.05, dist / dt)
        return self._limit(v, w, dt)

    def blocked(self, pose: FloatArray, dt: float) -> None:
        """Tell the behaviour the robot could not move this cycle; after a while it gives
        up its target (random play draws a new one; waypoints go on to the next)."""
        self.blocked_s += dt
        self.v = 0.0
        if self.blocked_s >= _BLOCKED_S:
            self._next_target(pose)

    def teleported(self, pose: FloatArray) -> None:
        """The robot was moved by an event: random play forgets its target."""
        self.v = self.w = 0.0
        if isinstance(self.behaviour, RandomPlayBehaviour):
            self.target = None


class OtherRobots:
    """The other robots on the field, moving in straight lines between random targets.

    Parameters
    ----------
    spec : OtherRobotsSpec
    free : FreeSpace
    robot_xy : ndarray, shape (2,)
        The simulated robot's start, field frame, metres (others start clear of it).
    robot_radius : float
        Its radius, metres.
    rng : numpy.random.Generator
        Their own stream.
    """

    def __init__(
        self, spec: OtherRobotsSpec, free: FreeSpace, robot_xy: FloatArray, robot_radius: float,
        rng: np.random.Generator,
    ) -> None:
        self.spec = spec
        self.free = free
        self.rng = rng
        self.robot_radius = robot_radius
        k = spec.count
        self.radii = np.full(k, spec.radius_m)
        clearance = spec.radius_m + spec.margin_m
        pos: list[FloatArray] = []
        for _ in range(k):
            for _try in range(200):
                p = free.sample(rng, clearance)
                if p is None:
                    continue
                others = [robot_xy, *pos]
                mins = [robot_radius + spec.radius_m + 0.5] + [2 * spec.radius_m + 0.1] * len(pos)
                if all(np.hypot(*(p - q)) >= m for q, m in zip(others, mins, strict=True)):
                    pos.append(p)
                    break
            else:
                raise ValueError(
                    f"cannot place {k} other robots of radius {spec.radius_m:g} m on this map"
                )
        self.xy = np.array(pos, dtype=np.float64).reshape(k, 2)
        self.targets = self.xy.copy()
        self.waited = np.zeros(k)
        for i in range(k):
            self._new_target(i)

    def _new_target(self, i: int) -> None:
        goal = self.free.sample(self.rng, self.spec.radius_m + self.spec.margin_m, self.xy[i])
        self.targets[i] = self.xy[i] if goal is None else goal
        self.waited[i] = 0.0

    def step(self, dt: float, robot_xy: FloatArray) -> None:
        """Move every robot for ``dt`` seconds; ``robot_xy`` (2,) is the simulated robot's
        true position (field frame, metres), which they keep clear of."""
        k = len(self.xy)
        if k == 0:
            return
        d = self.targets - self.xy
        dist = np.hypot(d[:, 0], d[:, 1])
        stepl = np.minimum(dist, self.spec.speed_mps * dt)
        unit = d / np.where(dist > 1e-9, dist, 1.0)[:, None]
        nxt = self.xy + unit * stepl[:, None]
        allc = np.vstack([nxt, robot_xy[None, :]])
        allr = np.concatenate([self.radii, [self.robot_radius]])
        gap = np.hypot(nxt[:, None, 0] - allc[None, :, 0], nxt[:, None, 1] - allc[None, :, 1])
        cur = np.hypot(
            self.xy[:, None, 0] - allc[None, :, 0], self.xy[:, None, 1] - allc[None, :, 1]
        )
        need = self.radii[:, None] + allr[None, :] + 0.02
        clash = (gap < need) & (gap < cur)
        clash[np.arange(k), np.arange(k)] = False
        moving = ~clash.any(axis=1)
        self.xy = np.where(moving[:, None], nxt, self.xy)
        self.waited = np.where(moving, self.waited, self.waited + dt)
        for i in np.flatnonzero((dist <= self.spec.speed_mps * dt) | (self.waited > 1.0)):
            self._new_target(int(i))
