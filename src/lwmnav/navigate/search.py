"""Goal search: turn in place, look for the goal with the navigator's own model, head for it.

From one image a model cannot place a goal that lies outside its camera's view, and in
closed loop the goal is outside the 90° view at most of a planner's control steps. ImageNav
agents learn to look around first. :class:`GoalSearch` does it explicitly around any
navigator whose model can read how far the goal is from a view (``goal_distance(image)``:
the planner's best exp(−C), the distance head of BC and NoMaD):

1. At the start of a task, and again when the navigator's reading has not improved on its
   best for ``patience`` answers (at most ``searches`` times a task), it turns in place in
   steps of the camera's field of view until it has looked all round (4 views at 90°),
   scoring each view with the navigator's model.
2. It turns to the view that read nearest and hands back to the navigator.

A turn is one waypoint ``TURN_REACH_M`` away at the new heading (the benchmark's controller
turns in place towards a waypoint far off its heading, then creeps onto it). The headings are
measured by the odometry (:meth:`sense_odometry`) where the robot gives it, else taken as
commanded. It needs numpy alone, like the navigator it wraps may.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from lwmnav.actions import wrap_heading
from lwmnav.navigate.api import Answer, Navigator, Wrapper

#: how far ahead the waypoint of a turn lies: beyond the controller's 0.1 m waypoint tolerance
TURN_REACH_M = 0.15
PATIENCE = 10
SEARCHES = 2


def turn(heading: float) -> np.ndarray:
    """The waypoint of a turn in place to ``heading`` (rad, robot frame)."""
    return np.array([[TURN_REACH_M * math.cos(heading), TURN_REACH_M * math.sin(heading), heading]])


class GoalSearch(Wrapper):
    """``navigator`` with goal search (module docstring). ``searches_done`` and ``turns`` count
    since the last :meth:`reset`."""

    def __init__(self, navigator: Navigator, fov_deg: float = 90.0, patience: int = PATIENCE, searches: int = SEARCHES):
        if not callable(getattr(navigator, "goal_distance", None)):
            raise ValueError(f"goal search scores views with the navigator's own model (`goal_distance(image)`); "
                             f"a {type(navigator).__name__} has none")
        if not 10.0 <= fov_deg <= 180.0:
            raise ValueError(f"fov_deg must be in [10, 180]. Got {fov_deg}")
        if patience < 1 or searches < 1:
            raise ValueError(f"patience and searches must be ≥ 1. Got {patience}, {searches}")
        super().__init__(navigator)
        self.views = int(math.ceil(360.0 / fov_deg - 1e-9))
        self.step = 2 * math.pi / self.views
        self.patience = int(patience)
        self.searches = int(searches)
        self._yaw: float | None = None
        self.reset_state()

    def reset_state(self) -> None:
        self.searches_done = 0
        self.turns = 0
        self._scan: list[tuple[float, float]] | None = []  # (heading, reading) of the search under way; [] = start one
        self._commanded = 0.0  # heading since the search began, as commanded (no odometry)
        self._origin: float | None = None
        self._best = math.inf
        self._stale = 0

    def sense_odometry(self, pose: Sequence[float]) -> None:
        self._yaw = float(np.asarray(pose, dtype=np.float64).reshape(-1)[2])
        super().sense_odometry(pose)

    def reset(self, goal_image: np.ndarray) -> None:
        super().reset(goal_image)
        self.reset_state()

    def next_goal(self, goal_image: np.ndarray) -> None:
        super().next_goal(goal_image)
        self.reset_state()

    def _heading(self) -> float:
        """The robot's heading since the search began (odometry, else as commanded)."""
        if self._yaw is None or self._origin is None:
            return self._commanded
        return wrap_heading(self._yaw - self._origin)

    def _search(self, image: np.ndarray) -> Answer | None:
        """The next answer of the search under way, or None once it has turned to its best view."""
        if not self._scan:
            self._origin = self._yaw
            self._commanded = 0.0
            self.searches_done += 1
        reading = float(self.navigator.goal_distance(image))
        self._scan.append((self._heading(), reading))
        if len(self._scan) < self.views:
            self._commanded += self.step
            self.turns += 1
            return Answer(turn(self.step), False, reading)
        heading, best = min(self._scan, key=lambda hr: hr[1])
        self._scan = None
        self._best, self._stale = best, 0
        offset = wrap_heading(heading - self._heading())
        if abs(offset) < self.step / 2:
            return None  # already facing the best view
        self.turns += 1
        return Answer(turn(offset), False, best)

    def act(self, image: np.ndarray) -> Answer:
        if self._scan is not None:
            answer = self._search(image)
            if answer is not None:
                return answer
        answer = super().act(image)
        reading = getattr(self.navigator, "last_goal_distance", None)  # read in the same pass where it can be
        if reading is None:
            reading = float(self.navigator.goal_distance(image))
        if reading < self._best:
            self._best, self._stale = reading, 0
        else:
            self._stale += 1
        if not answer.stop and self._stale >= self.patience and self.searches_done < self.searches:
            self._scan = []  # look around again from the next view
        return answer


__all__ = ["GoalSearch", "PATIENCE", "SEARCHES", "TURN_REACH_M", "turn"]
