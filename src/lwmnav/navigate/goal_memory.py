"""A goal remembered by odometry: where the planner last saw the goal, carried along by the
robot's wheel odometry while the goal is outside the camera's view.

From one image the world model cannot place a goal that is out of the view. In closed loop
(issue #21, ``docs/results/goal-memory/README.md``) the goal is more than 45° off the heading at 65 % of
the planner's steps, and there the plan's bearing does not follow the goal's (correlation
−0.15 to 0.10). The memory carries the last estimate from the view past that point.
Measured, it does not pay: the view's own estimates near the goal are poor (its bearing
correlates with the true one at 0.17–0.24 even inside the view), so what it remembers is too.

:class:`GoalMemory` keeps the planner's last estimate of the goal in the odometry frame. While
that remembered goal lies within ±``gate_deg`` of the heading the view can confirm it, so the
planner's own estimate is used and replaces it. Outside the gate, for at most ``steps`` control
steps in a row, the memory answers: the planner drives the candidate that comes closest to it
(:class:`lwmnav.navigate.api.PlannerNavigator`, contact risk included). The memory is
dropped when it is reached (within ``arrive_m``) without the task ending, after ``steps``
answers and on every :meth:`reset` (a new goal image). Without odometry it never answers.

It needs numpy alone; the robot passes its odometry before every answer::

    memory.sense_odometry(odom())    # (x, y, yaw) in the odometry frame (any fixed origin)
    remembered = memory.recall()     # the goal (x, y) in the robot frame, or None: plan from the view
    if remembered is None:
        memory.observe(estimate)     # the planner's goal (x, y) in the robot frame
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lwmnav.actions import to_robot_frame, to_world_frame

#: defaults of the memory (docs/results/goal-memory/README.md compares others)
GATE_DEG = 30.0
MEMORY_STEPS = 20
ARRIVE_M = 0.3


@dataclass
class GoalMemory:
    """The remembered goal (module docstring). ``recalls`` counts the answers from memory
    since the last :meth:`reset`."""

    gate_deg: float = GATE_DEG
    steps: int = MEMORY_STEPS
    arrive_m: float = ARRIVE_M
    recalls: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if not 0.0 < self.gate_deg < 180.0:
            raise ValueError(f"gate_deg must be in (0, 180) degrees. Got {self.gate_deg}")
        if self.steps < 1:
            raise ValueError(f"steps must be ≥ 1. Got {self.steps}")
        if self.arrive_m < 0:
            raise ValueError(f"arrive_m must be ≥ 0. Got {self.arrive_m}")
        self.reset()

    def reset(self) -> None:
        self._goal: np.ndarray | None = None  # (x, y) in the odometry frame
        self._odom: np.ndarray | None = None
        self._age = 0
        self.recalls = 0

    def sense_odometry(self, pose) -> None:
        """The robot's pose (x, y, yaw) in its odometry frame, before the next answer."""
        pose = np.asarray(pose, dtype=np.float64).reshape(-1)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"odometry must be a finite (x, y, yaw); got {pose.tolist()}")
        self._odom = pose

    def recall(self) -> np.ndarray | None:
        """The remembered goal (x, y) in the current robot frame when the memory answers this
        step (outside the gate), else None: the view decides."""
        if self._goal is None or self._odom is None:
            return None
        local = to_robot_frame(self._odom[:2], float(self._odom[2]), self._goal[None])[0, :2]
        if math.hypot(*local) < self.arrive_m or self._age >= self.steps:
            self._goal = None  # reached, or too long unseen: the memory was wrong or stale
            return None
        if abs(math.degrees(math.atan2(local[1], local[0]))) <= self.gate_deg:
            return None
        self._age += 1
        self.recalls += 1
        return local

    def observe(self, goal_xy) -> None:
        """The planner's goal estimate (x, y) in the current robot frame, from the view."""
        if self._odom is None:
            return
        local = np.asarray(goal_xy, dtype=np.float64).reshape(-1)[:2]
        self._goal = to_world_frame(self._odom[:2], float(self._odom[2]), np.array([[local[0], local[1], 0.0]]))[0, :2]
        self._age = 0


__all__ = ["ARRIVE_M", "GATE_DEG", "MEMORY_STEPS", "GoalMemory"]
