"""The benchmark's robot side (design.md §7): the controller that drives the robot towards a
navigator's waypoints for one control step, its wheel odometry, and the check of whether an
answer heads into an obstacle. :mod:`lwmnav.eval.benchmark` runs the episodes with them.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import numpy as np

from lwmnav.actions import to_robot_frame, to_world_frame
from lwmnav.sim.episodes import arc_length, points_along
from lwmnav.sim.layout import World
from lwmnav.sim.robot import Robot, wrap_angle


class DriveResult(NamedTuple):
    travelled_m: float
    contacts: int  # ticks that collided after one that did not
    in_contact: bool  # the last tick collided
    reached_goal: bool  # reach rule: within success_radius_m (the episode ends)
    reached_subgoal: bool = False
    closest_m: float = math.inf  # nearest the robot came to the goal during the step


def drive(robot: Robot, targets: np.ndarray, cfg: Any, goal_xy: np.ndarray, in_contact: bool,
           subgoal_xy: np.ndarray | None = None) -> DriveResult:
    """One control step: drive towards ``targets`` [n, 2] (world frame) one after the other.

    It ends when the last target is reached, after ``max_step_time_s``, under the reach rule
    when the robot is within ``success_radius_m`` of the goal, within ``subgoal_radius_m`` of
    ``subgoal_xy`` (route mode), or on a collision when the robot stops on contact
    (``slide_on_contact`` false). ``in_contact`` says whether the previous step ended against
    an obstacle (pushing on against it is not a new contact).
    """
    ticks = int(math.ceil(cfg.max_step_time_s / cfg.dt_s - 1e-9))
    turn_threshold = math.radians(cfg.turn_in_place_deg)
    ends_on_reach = cfg.success_rule == "reach"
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
        if ends_on_reach and distance <= cfg.success_radius_m:
            return DriveResult(travelled, contacts, in_contact, True, False, closest)
        if subgoal_xy is not None and math.hypot(subgoal_xy[0] - robot.x, subgoal_xy[1] - robot.y) <= cfg.subgoal_radius_m:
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
