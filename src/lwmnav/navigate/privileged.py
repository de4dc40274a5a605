"""Navigators that see nothing useful: the oracle (privileged: the simulator's ground truth)
and the blind ones, the benchmark's floors (``docs/design.md``, "Navigators").

* :class:`OracleNavigator` follows the shortest path and stops near the goal: it shows that
  the benchmark is solvable within its step budget.
* :class:`StillNavigator` never moves (the lower bound).
* :class:`AheadNavigator` drives straight ahead whatever it sees and, with ``stop_m``, says
  STOP once its wheel odometry has driven that far: a stop rule that uses no vision. With the
  bumper reflex (``reflex:ahead``) it wanders the world as a bump-and-turn robot does; its SR
  is the vision-free floor every learned navigator is compared against.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from lwmnav.actions import to_robot_frame
from lwmnav.images import check_image
from lwmnav.navigate.api import Answer, Navigator, PoseFn
from lwmnav.sim.episodes import Episode, points_along
from lwmnav.sim.layout import World

#: the oracle stops this close to the goal, well inside the benchmark's 1 m STOP radius
ORACLE_STOP_M = 0.5


class BlindNavigator(Navigator):
    """A baseline that checks its images and ignores them: every view gets ``ANSWER``."""

    ANSWER: np.ndarray

    def reset(self, goal_image: np.ndarray) -> None:
        check_image(goal_image, "goal_image")

    def act(self, image: np.ndarray) -> Answer:
        check_image(image)
        return Answer(self.ANSWER.copy())


class StillNavigator(BlindNavigator):
    """Never moves: answers every view with one zero waypoint (the lower bound)."""

    ANSWER = np.zeros((1, 3))


class AheadNavigator(BlindNavigator):
    """Drives straight ahead whatever it sees (two waypoints, 0.5 and 1 m ahead). With the
    bumper reflex (``reflex:ahead``) it wanders the world as a bump-and-turn robot does: the
    floor a navigator that looks at the goal has to beat.

    ``stop_m`` > 0: STOP once the odometry (:meth:`sense_odometry`) has added up that much
    travel since :meth:`reset`; the benchmark's floor stops after the median episode's
    shortest path. Without odometry it never stops.
    """

    ANSWER = np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]])

    def __init__(self, stop_m: float = 0.0):
        if not (stop_m >= 0 and math.isfinite(stop_m)):
            raise ValueError(f"stop_m must be a finite distance ≥ 0 (0: never stop). Got {stop_m}")
        self.stop_m = float(stop_m)
        self.travelled_m = 0.0
        self._last: np.ndarray | None = None

    def reset(self, goal_image: np.ndarray) -> None:
        super().reset(goal_image)
        self.travelled_m = 0.0
        self._last = None

    def sense_odometry(self, pose: Sequence[float]) -> None:
        now = np.asarray(pose, dtype=np.float64)[:2]
        if self._last is not None:
            self.travelled_m += float(np.linalg.norm(now - self._last))
        self._last = now

    def act(self, image: np.ndarray) -> Answer:
        answer = super().act(image)
        if self.stop_m and self.travelled_m >= self.stop_m:
            return Answer.halt()
        return answer


class OracleNavigator(Navigator):
    """Follows the navigation grid's shortest path to the goal (privileged: needs :meth:`bind`).

    One Dijkstra run from the goal cell per episode (steps near walls cost more, so the path
    keeps to the middle of doorways); each :meth:`act` reads the path from the robot's
    current cell, shortcuts it where the straight line keeps ``comfort_m`` of clearance, and
    returns ``waypoints`` points ``spacing_m`` apart along it. It succeeds on every sampled
    episode (the benchmark is solvable). Its SPL comes out at 1: the reference length is the
    8-connected grid path to the goal, a little longer than the shortcut path it drives, and
    it says STOP once within ``stop_m`` of the goal (half the benchmark's STOP radius).
    """

    privileged = True

    def __init__(self, robot_radius_m: float = 0.25, margin_m: float = 0.05, comfort_m: float = 0.3,
                 spacing_m: float = 0.2, waypoints: int = 8, stop_m: float = ORACLE_STOP_M):
        if spacing_m <= 0 or waypoints < 1 or stop_m < 0:
            raise ValueError(f"need spacing_m > 0, waypoints ≥ 1 and stop_m ≥ 0. Got {spacing_m}, {waypoints}, {stop_m}")
        self.stop_m = stop_m
        self.robot_radius_m = robot_radius_m
        self.margin_m = margin_m
        self.comfort_m = comfort_m
        self.spacing_m = spacing_m
        self.waypoints = waypoints
        self._pose: PoseFn | None = None

    def bind(self, world: World, episode: Episode, pose: PoseFn) -> None:
        self._grid = world.nav_grid(self.robot_radius_m, self.margin_m)
        goal_cell = self._grid.nearest_free_cell(*episode.goal[:2])  # the goal's own cell when it is free
        if goal_cell is None:
            raise ValueError(f"episode goal {tuple(round(float(v), 2) for v in episode.goal[:2])} is more than 1 m from any "
                             "free cell of the navigation grid: the oracle has no path to it")
        self._tree = self._grid.paths_from(goal_cell, comfort_m=self.comfort_m)
        self._goal = np.asarray(episode.goal[:2], dtype=np.float64)
        self._pose = pose

    def reset(self, goal_image: np.ndarray) -> None:
        check_image(goal_image, "goal_image")
        if self._pose is None:
            raise RuntimeError("OracleNavigator is privileged: the episode runner must call bind(world, episode, pose) first")

    def act(self, image: np.ndarray) -> Answer:
        check_image(image)
        if self._pose is None:
            raise RuntimeError("OracleNavigator is privileged: the episode runner must call bind(world, episode, pose) first")
        x, y, yaw = (float(v) for v in self._pose())
        distance = math.hypot(self._goal[0] - x, self._goal[1] - y)
        if distance <= self.stop_m:
            return Answer.halt(distance)
        grid = self._grid
        cell = grid.nearest_free_cell(x, y, max_m=1.5)
        if cell is None or not np.isfinite(self._tree.distance[cell]):
            points = np.array([[x, y], self._goal])  # off the grid: head straight for the goal
        else:
            path = self._tree.path_to(cell)[0][::-1]  # robot's cell → goal
            # Only the stretch the waypoints reach matters (plus room for shortcuts).
            steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
            reach = int(np.searchsorted(np.cumsum(steps), self.waypoints * self.spacing_m + 2.0)) + 1
            points = np.vstack([[x, y], path[1 : reach + 1]]) if len(path) > 1 else np.vstack([[x, y], path])
            points = grid.shortcut(points, min_clearance=grid.robot_radius + min(self.comfort_m, 0.2))
        xy = _resample(points, self.spacing_m, self.waypoints)
        delta = np.diff(np.vstack([[x, y], xy]), axis=0)
        heading = np.arctan2(delta[:, 1], delta[:, 0])
        for j in range(1, len(heading)):  # points piled up at the goal keep the last heading
            if not delta[j].any():
                heading[j] = heading[j - 1]
        return Answer(to_robot_frame(np.array([x, y]), yaw, xy, heading), False, distance)


def _resample(points: np.ndarray, spacing: float, count: int) -> np.ndarray:
    """``count`` points every ``spacing`` metres along a polyline from its first point (the
    last ones stay at its end)."""
    return points_along(points, spacing * np.arange(1, count + 1))


__all__ = ["AheadNavigator", "BlindNavigator", "ORACLE_STOP_M", "OracleNavigator", "StillNavigator"]
