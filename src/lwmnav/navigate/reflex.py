"""A bumper reflex around any navigator: on contact, turn clear of the obstacle, then go on.

Learned navigators end most failed episodes pinned against a wall (issue #21): once touching
it, the view is a close-up of the wall, the event head does not tell which candidates leave
it (in closed loop it ranks a view's candidates almost against the simulator's geometry,
``docs/results/bumper-reflex/README.md``), and the navigator keeps pushing.
A robot with a bumper knows when it touches something and on which side, as RECON's and
BADGR's robots detect their collisions and a Roomba turns away from what it hits.

:class:`BumperReflex` wraps a navigator. After a control step that ends with the bumper
pressed (:meth:`Navigator.sense_contact`), its next answer is an escape instead of the
navigator's: one waypoint ``escape_m`` away along the heading ``escape_deg`` off the touching
sector's bearing, on the side nearer to where the navigator itself wanted to go (its answer
for the same view, which it still computes, so its own state stays current). The robot's
controller turns in place towards it and drives off along the obstacle. Every other step is
the navigator's own.

A STOP of the navigator is passed on as it is: arrival beats an escape.

It needs numpy alone, so that a robot runs it around :class:`lwmnav.navigate.onnx.OnnxNavigator`
as the benchmark runs it around any :class:`lwmnav.navigate.api.Navigator`::

    nav = BumperReflex(OnnxNavigator("lwm.onnx"))
    nav.reset(goal_image)
    while not (answer := nav.act(camera())).stop:
        follow(answer.waypoints[:2])
        nav.sense_contact(bumper())      # the touching sector's bearing (rad, left positive) or None
"""

from __future__ import annotations

import math
import numpy as np

from lwmnav.actions import wrap_heading
from lwmnav.navigate.api import Answer, Navigator, Wrapper


#: the default escape: this far off the touching sector's bearing, this far along it
#: (docs/results/bumper-reflex/README.md sweeps both)
ESCAPE_DEG = 110.0
ESCAPE_M = 0.4


def intended_heading(waypoints: np.ndarray, reach_m: float = 0.3) -> float:
    """Heading (rad, robot frame) towards the first waypoint at least ``reach_m`` away (the
    last one if none is), 0 if every waypoint sits on the robot."""
    xy = np.asarray(waypoints, dtype=np.float64)[:, :2]
    far = np.flatnonzero(np.hypot(xy[:, 0], xy[:, 1]) >= reach_m)
    x, y = xy[far[0]] if len(far) else xy[-1]
    return math.atan2(y, x) if (x or y) else 0.0


def escape_heading(bumper: float, intended: float, escape_deg: float) -> float:
    """Of the two headings ``escape_deg`` either side of the touching bearing, the one nearer
    the intended heading (rad, robot frame)."""
    off = math.radians(escape_deg)
    options = (wrap_heading(bumper + off), wrap_heading(bumper - off))
    return min(options, key=lambda a: abs(wrap_heading(a - intended)))


class BumperReflex(Wrapper):
    """``navigator`` with a bumper reflex (module docstring). ``escapes`` counts the escape
    answers since the last :meth:`reset`; a pending escape survives :meth:`next_goal` (route mode). It forwards :meth:`bind`, the bumper and the
    odometry to the navigator where that has them, and is privileged where the navigator is."""

    def __init__(self, navigator: Navigator, escape_deg: float = ESCAPE_DEG, escape_m: float = ESCAPE_M):
        if not 90.0 <= escape_deg <= 180.0:
            raise ValueError(f"escape_deg must be in [90, 180] (away from the obstacle). Got {escape_deg}")
        if escape_m <= 0:
            raise ValueError(f"escape_m must be > 0. Got {escape_m}")
        super().__init__(navigator)
        self.escape_deg = escape_deg
        self.escape_m = escape_m
        self._bumper: float | None = None
        self.escapes = 0

    def sense_contact(self, bumper: float | None) -> None:
        self._bumper = bumper
        super().sense_contact(bumper)

    def reset(self, goal_image: np.ndarray) -> None:
        self._bumper = None
        self.escapes = 0
        super().reset(goal_image)

    def act(self, image: np.ndarray) -> Answer:
        answer = super().act(image)
        if self._bumper is None or answer.stop:
            return answer
        heading = escape_heading(self._bumper, intended_heading(answer.waypoints), self.escape_deg)
        self._bumper = None
        self.escapes += 1
        escape = np.array([[self.escape_m * math.cos(heading), self.escape_m * math.sin(heading), heading]])
        return Answer(escape, False, answer.goal_distance_m)


__all__ = ["ESCAPE_DEG", "ESCAPE_M", "BumperReflex", "escape_heading", "intended_heading"]
