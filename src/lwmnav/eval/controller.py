"""The benchmark's robot side (design.md §7): the controller that drives the robot towards a
navigator's waypoints for one control step, its wheel odometry, and the check of whether an
answer heads into an obstacle. :mod:`lwmnav.eval.benchmark` runs the episodes with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from lwmnav.actions import to_robot_frame, to_world_frame
from lwmnav.config import ConfigError, field
from lwmnav.sim.episodes import arc_length, points_along
from lwmnav.sim.layout import World
from lwmnav.sim.robot import Robot, wrap_angle


@dataclass
class ControllerConfig:
    """The benchmark's robot: how it drives through a navigator's waypoints (``eval nav``'s
    ``controller`` section).

    Attributes:
        execute_waypoints: waypoints of each answer the robot drives through.
        dt_s: controller tick.
        max_step_time_s: longest a control step drives before the navigator is asked again.
        max_speed_mps / max_turn_rate: the robot's limits.
        heading_gain: ω = gain · heading error (rad/s per rad), clipped to the turn rate.
        speed_gain: v ≤ gain · distance to the last executed waypoint (slows down onto it).
        turn_in_place_deg: heading error above which the robot stops and turns in place.
        waypoint_tolerance_m: a waypoint counts as reached within this distance.
        slide_on_contact: on contact, slide along the obstacle and drive on (Habitat's
            ``allow_sliding``, the old robot); false (default): the motion ends at the
            contact, the bumper reports it, and the control step ends.
        odometry_noise: the wheel odometry's error (:class:`WheelOdometry`).
    """

    execute_waypoints: int = field(2, help="waypoints of each answer the robot drives through")
    dt_s: float = field(0.1, help="controller tick (s)")
    max_step_time_s: float = field(2.0, help="longest (s) a control step drives before the navigator is asked again")
    max_speed_mps: float = field(0.5, help="top speed (m/s)")
    max_turn_rate: float = field(1.5, help="top turn rate (rad/s)")
    heading_gain: float = field(2.0, help="turn rate per radian of heading error (1/s)")
    speed_gain: float = field(1.5, help="speed per metre to the last executed waypoint (1/s)")
    turn_in_place_deg: float = field(60.0, help="heading error (deg) above which the robot turns in place")
    waypoint_tolerance_m: float = field(0.1, help="a waypoint counts as reached within this distance (m)")
    slide_on_contact: bool = field(False, help="on contact slide along the obstacle and drive on (Habitat's allow_sliding, the old robot); false: the motion ends at the contact")
    odometry_noise: float = field(0.05, help="wheel odometry's error, passed to navigators that remember (`memory:`): each control step's translation and rotation get Gaussian noise of this share of the step's translation, the rotation also of its turn (0: exact)")

    def __post_init__(self) -> None:
        if self.execute_waypoints < 1:
            raise ConfigError(f"`execute_waypoints` must be ≥ 1. Got {self.execute_waypoints}")
        if not 0 < self.dt_s <= 0.5:
            raise ConfigError(f"`dt_s` must be in (0, 0.5]. Got {self.dt_s}")
        if self.max_step_time_s < self.dt_s:
            raise ConfigError(f"`max_step_time_s` must be ≥ `dt_s` ({self.dt_s}). Got {self.max_step_time_s}")
        for name in ("max_speed_mps", "max_turn_rate", "heading_gain", "speed_gain", "waypoint_tolerance_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"`{name}` must be > 0. Got {getattr(self, name)}")
        if not 0 <= self.odometry_noise <= 1:
            raise ConfigError(f"`odometry_noise` must be in [0, 1] (a share of each step's motion). Got {self.odometry_noise}")
        if not 0 < self.turn_in_place_deg <= 180:
            raise ConfigError(f"`turn_in_place_deg` must be in (0, 180]. Got {self.turn_in_place_deg}")


class DriveResult(NamedTuple):
    travelled_m: float
    contacts: int  # ticks that collided after one that did not
    in_contact: bool  # the last tick collided
    reached_goal: bool  # reach rule: within success_radius_m (the episode ends)
    reached_subgoal: bool = False
    closest_m: float = math.inf  # nearest the robot came to the goal during the step


def drive(robot: Robot, targets: np.ndarray, cfg: ControllerConfig, goal_xy: np.ndarray, in_contact: bool,
          reach_radius_m: float | None = None, subgoal_xy: np.ndarray | None = None, subgoal_radius_m: float = 0.0) -> DriveResult:
    """One control step: drive towards ``targets`` [n, 2] (world frame) one after the other.

    It ends when the last target is reached, after ``max_step_time_s``, within
    ``reach_radius_m`` of the goal (the reach rule; None: never), within ``subgoal_radius_m``
    of ``subgoal_xy`` (route mode), or on a collision when the robot stops on contact
    (``slide_on_contact`` false). ``in_contact`` says whether the previous step ended against
    an obstacle (pushing on against it is not a new contact).
    """
    ticks = int(math.ceil(cfg.max_step_time_s / cfg.dt_s - 1e-9))
    turn_threshold = math.radians(cfg.turn_in_place_deg)
    k = 0
    travelled, contacts, closest = 0.0, 0, math.inf
    for _ in range(ticks):
        while k < len(targets) and math.hypot(targets[k, 0] - robot.x, targets[k, 1] - robot.y) < cfg.waypoint_tolerance_m:
            k += 1
        if k >= len(targets):
            break
        dx, dy = targets[k, 0] - robot.x, targets[k, 1] - robot.y
        error = wrap_angle(math.atan2(dy, dx) - robot.yaw)
        omega = max(-cfg.max_turn_rate, min(cfg.max_turn_rate, cfg.heading_gain * error))
        if abs(error) > turn_threshold:
            v = 0.0  # turn in place
        else:
            v = cfg.max_speed_mps * math.cos(error)
            if k == len(targets) - 1:
                v = min(v, cfg.speed_gain * math.hypot(dx, dy))  # slow down onto the last one
        result = robot.step(v, omega, cfg.dt_s)
        travelled += result.distance_m
        if result.collided and not in_contact:
            contacts += 1
        in_contact = result.collided
        distance = math.hypot(goal_xy[0] - robot.x, goal_xy[1] - robot.y)
        closest = min(closest, distance)
        if reach_radius_m is not None and distance <= reach_radius_m:
            return DriveResult(travelled, contacts, in_contact, True, False, closest)
        if subgoal_xy is not None and math.hypot(subgoal_xy[0] - robot.x, subgoal_xy[1] - robot.y) <= subgoal_radius_m:
            return DriveResult(travelled, contacts, in_contact, False, True, closest)
        if in_contact and not cfg.slide_on_contact:
            break
    return DriveResult(travelled, contacts, in_contact, False, False, closest)


#: the simulated bumper's sectors over the robot's front half (left, centre, right, as on an
#: iRobot Create or a TurtleBot 2), read by :meth:`Navigator.sense_contact` after every step
BUMPER_SECTORS = 3

#: the odometry noise's random stream, beside the episode's (seed, world seed, index)
ODOMETRY_STREAM = 0x0D0

#: how much of each answer :func:`plan_blocked` checks: what the robot drives in a step or two
PLAN_CHECK_M = 1.0


class WheelOdometry:
    """The robot's pose in its odometry frame (the episode's start at the origin), as wheel
    odometry reports it: every control step's true motion (x, y, yaw in the frame it started
    from) with Gaussian noise of std ``noise`` times the step's translation on each axis and
    ``noise`` times its translation (m, read as rad) plus its turn on the yaw, so the error
    grows with the distance driven. Sliding along a wall counts as the motion it is."""

    def __init__(self, start_pose: Sequence[float], noise: float, rng: np.random.Generator):
        self.pose = np.zeros(3)
        self._last = np.asarray(start_pose, dtype=np.float64)
        self._noise = noise
        self._rng = rng

    def update(self, true_pose: Sequence[float]) -> None:
        now = np.asarray(true_pose, dtype=np.float64)
        step = to_robot_frame(self._last[:2], float(self._last[2]), now[None, :2], now[None, 2])[0]
        if self._noise:
            moved = math.hypot(step[0], step[1])
            step = step + self._noise * np.array([moved, moved, moved + abs(step[2])]) * self._rng.standard_normal(3)
        self.pose = to_world_frame(self.pose[:2], float(self.pose[2]), step[None])[0]
        self._last = now


def plan_blocked(world: World, pose: Sequence[float], waypoints: np.ndarray, radius: float,
                 check_m: float = PLAN_CHECK_M, spacing_m: float = 0.05) -> bool:
    """Whether the robot, driving the polyline from its position through ``waypoints`` (robot
    frame), would come within ``radius`` of a wall or landmark in the first ``check_m``.

    The simulator's ground truth, read by the benchmark only: it tells a plan that heads into
    an obstacle (the goal lies beyond a wall) from one that finds the way round.
    """
    xy = to_world_frame(np.asarray(pose[:2], dtype=np.float64), float(pose[2]), np.asarray(waypoints, dtype=np.float64))[:, :2]
    points = np.vstack([np.asarray(pose[:2], dtype=np.float64)[None], xy])
    length = min(float(arc_length(points)[-1]), check_m)
    if length <= 0:
        return False
    s = np.linspace(spacing_m, length, max(1, int(math.ceil(length / spacing_m))))
    return any(world.clearance(float(x), float(y)) < radius for x, y in points_along(points, s))


__all__ = ["BUMPER_SECTORS", "DriveResult", "ODOMETRY_STREAM", "PLAN_CHECK_M", "WheelOdometry", "drive",
           "plan_blocked"]
