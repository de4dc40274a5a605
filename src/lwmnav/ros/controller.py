"""The waypoint controller without ROS: the latest waypoint in, (v, ω) out, at the robot's rate.

It is the benchmark's controller law (``docs/design.md`` §7, :func:`lwmnav.eval.controller.drive`)
with the same defaults as ``lwmnav eval nav``: turn towards the waypoint at ``heading_gain`` ×
the heading error (at most ``max_angular``), turn in place while the error exceeds
``turn_in_place_deg``, otherwise drive at ``max_linear`` × cos(error), slowing down onto the
waypoint (``speed_gain`` × its distance). NoMaD's ``pd_controller`` plays the same part in its
deployment; this one also keeps the speeds the benchmark measured the navigators with.

A waypoint is in the robot frame of the camera image it answers, and the robot moves on until
the next one (a navigator answers at 4 Hz, the controller runs faster), so between waypoints
the controller moves the target by the motion it has itself commanded (dead reckoning on its
own commands; the next waypoint corrects what the wheels did otherwise).

It commands zero velocity, with the reason, when the navigator said it reached the goal
(until it says otherwise: a new goal), when no waypoint has come yet or the last one is older
than ``waypoint_timeout_s`` (the navigator stopped, died or lost its camera), and when the
robot is at the waypoint (the navigator's STOP and hold answers are a waypoint on the robot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from lwmnav.ros.watchdog import Freshness


@dataclass(frozen=True)
class ControllerParams:
    """The controller's limits and gains (``configs/ros/navigate.yaml``, ``controller:``)."""

    max_linear: float = 0.5  # m/s, the benchmark's max_speed_mps
    max_angular: float = 1.5  # rad/s, the benchmark's max_turn_rate
    heading_gain: float = 2.0  # rad/s per rad of heading error
    speed_gain: float = 1.5  # m/s per m to the waypoint
    turn_in_place_deg: float = 60.0
    tolerance_m: float = 0.1  # the waypoint counts as reached within this distance
    waypoint_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("max_linear", "max_angular", "heading_gain", "speed_gain", "tolerance_m", "waypoint_timeout_s"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"controller parameter {name} must be a finite number > 0. Got {value!r}")
        if not 0 < self.turn_in_place_deg <= 180:
            raise ValueError(f"controller parameter turn_in_place_deg must be in (0, 180]. Got {self.turn_in_place_deg!r}")


class Command(NamedTuple):
    """One velocity command. ``reason`` says why it is zero (None while driving); ``fault``
    marks the reasons that are a failure upstream (no or stale waypoints), not a plain stop."""

    linear: float
    angular: float
    reason: str | None = None
    fault: bool = False


class WaypointController:
    """:meth:`on_waypoint` and :meth:`on_reached_goal` as messages come; :meth:`command` at the control rate."""

    #: longest interval (s) the dead reckoning integrates over: a late tick must not fling the target
    MAX_TICK_S = 0.5

    def __init__(self, params: ControllerParams | None = None):
        self.params = params or ControllerParams()
        self.waypoints = Freshness("waypoint", self.params.waypoint_timeout_s)
        self.target: tuple[float, float] | None = None
        self.reached_goal = False
        self._last_command: tuple[float, float, float] | None = None  # (time, v, ω)

    def on_waypoint(self, x: float, y: float, now: float) -> None:
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"waypoint ({x}, {y}) is not finite")
        self.target = (float(x), float(y))
        self.waypoints.mark(now)
        self._last_command = None  # the new waypoint is in the robot's current frame

    def on_reached_goal(self, reached: bool) -> None:
        self.reached_goal = bool(reached)

    def _follow_own_motion(self, now: float) -> None:
        if self._last_command is None or self.target is None:
            return
        then, v, w = self._last_command
        dt = min(max(0.0, now - then), self.MAX_TICK_S)
        turn = w * dt
        # the robot drove v·dt along its mean heading of the interval and turned by ω·dt
        dx, dy = v * dt * math.cos(turn / 2), v * dt * math.sin(turn / 2)
        px, py = self.target[0] - dx, self.target[1] - dy
        c, s = math.cos(-turn), math.sin(-turn)
        self.target = (c * px - s * py, s * px + c * py)

    def command(self, now: float) -> Command:
        self._follow_own_motion(now)
        p = self.params
        stop = None
        fault = False
        if self.reached_goal:
            stop = "reached goal"
        elif (stale := self.waypoints.stale(now)) is not None:
            stop, fault = stale, True
        elif math.hypot(*self.target) < p.tolerance_m:
            stop = "at the waypoint"
        if stop is not None:
            self._last_command = (now, 0.0, 0.0)
            return Command(0.0, 0.0, stop, fault)
        x, y = self.target
        error = math.atan2(y, x)
        angular = max(-p.max_angular, min(p.max_angular, p.heading_gain * error))
        if abs(error) > math.radians(p.turn_in_place_deg):
            linear = 0.0
        else:
            linear = min(p.max_linear * math.cos(error), p.speed_gain * math.hypot(x, y))
        self._last_command = (now, linear, angular)
        return Command(linear, angular)


__all__ = ["Command", "ControllerParams", "WaypointController"]
