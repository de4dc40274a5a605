"""The navigation API: what runs on a robot, simulated or real (torch-free).

A :class:`Navigator` takes the goal image once and answers every camera image::

    nav.reset(goal_image)                # uint8 [H, W, 3]: the picture of where to go
    while True:
        answer = nav.act(image)          # uint8 [H, W, 3] current view → Answer
        if answer.stop:                  # the navigator's own arrival decision: "I am here"
            break
        follow(answer.waypoints[:2])     # metric (x forward, y left, yaw) in the current robot frame

The :class:`Answer` carries an explicit STOP. The benchmark (``docs/design.md``, "The
benchmark's rules") ends an episode at the first STOP and counts it a success only when the
robot then stands within 1 m of the goal, as Habitat's ImageNav does; a navigator that cannot
tell when it has arrived drives through its goal.

Learned navigators (:mod:`lwmnav.navigate.learned`) see nothing but the images. Privileged
ones (:mod:`lwmnav.navigate.privileged`: the oracle that checks the benchmark is solvable)
also need the simulator's state: the episode runner calls the optional hook
:meth:`Navigator.bind` with the world, the episode and a function returning the robot's
current world pose before every episode. Its default does nothing, so a learned navigator
never overrides it and a real robot never calls it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, NamedTuple, Sequence

import numpy as np

from lwmnav.images import check_image

if TYPE_CHECKING:  # the simulator's types, for the privileged hook's annotations only
    from lwmnav.sim.episodes import Episode
    from lwmnav.sim.layout import World

PoseFn = Callable[[], Sequence[float]]

#: the waypoints of a STOP: one waypoint on the robot (the controller holds still)
HOLD = np.zeros((1, 3))


class Answer(NamedTuple):
    """A navigator's answer to one camera image.

    ``waypoints`` float [K, 3], K ≥ 1: metric (x forward, y left, yaw) in the robot frame of
    that image. ``stop``: the navigator says it has arrived (the robot stops and the task
    ends). ``goal_distance_m``: the navigator's own estimate of how far the goal is, the signal
    its arrival decision thresholds (None where it has none), kept for diagnosis.
    """

    waypoints: np.ndarray
    stop: bool = False
    goal_distance_m: float | None = None

    @classmethod
    def halt(cls, goal_distance_m: float | None = None) -> "Answer":
        """STOP, holding still."""
        return cls(HOLD.copy(), True, goal_distance_m)


def as_answer(answer: Any, who: str = "navigator") -> Answer:
    """An :class:`Answer` from what ``act`` returned: an Answer, or bare waypoints [K, 3] (a
    navigator written before STOP existed: it never stops). Waypoints must be finite [K, 3]."""
    if isinstance(answer, Answer):
        waypoints, stop, distance = answer
    else:
        waypoints, stop, distance = answer, False, None
    waypoints = np.asarray(waypoints, dtype=np.float64)
    if waypoints.ndim != 2 or waypoints.shape[1] != 3 or len(waypoints) < 1 or not np.isfinite(waypoints).all():
        raise ValueError(f"{who} returned waypoints of shape {list(waypoints.shape)}; expected finite [K, 3] with K ≥ 1")
    return Answer(waypoints, bool(stop), None if distance is None else float(distance))


class Navigator:
    """Image-goal navigation behind one interface, for the simulator and for a real robot.

    * :meth:`reset` starts a new task with the goal image (uint8 [H, W, 3]).
    * :meth:`act` takes the current camera image (uint8 [H, W, 3]) and returns an
      :class:`Answer`: waypoints to drive towards, and STOP when the navigator decides it has
      arrived. The caller drives towards the first few waypoints and calls :meth:`act` again.
    * :meth:`bind` (optional, simulator only) hands a privileged navigator the ground truth.
    * :meth:`sense_contact` (optional) passes on the robot's bumper after every control step:
      the bearing of the bumper sector that touches an obstacle, or None. Navigators that
      see only images ignore it (the default).
    * :meth:`sense_odometry` (optional) passes on the robot's odometry pose before every
      :meth:`act`; a planner with a goal memory uses it (the others ignore it).
    * :meth:`next_goal` (optional) hands over the next goal image within the same run (route
      mode's subgoals); by default it is :meth:`reset`, a navigator that keeps the robot's
      past views (a world model with ``context_frames``) keeps them.

    Subclasses implement :meth:`reset` and :meth:`act`; only privileged ones override
    :meth:`bind`.
    """

    #: True for navigators that need :meth:`bind` (they cannot run on a real robot).
    privileged: bool = False

    def bind(self, world: "World", episode: "Episode", pose: PoseFn) -> None:
        """Called by the simulator's episode runner before :meth:`reset` of every episode:
        the world, the episode (start, goal, shortest path) and ``pose()``, the robot's
        current world pose (x, y, yaw). Learned navigators ignore it (the default)."""

    def sense_contact(self, bumper: float | None) -> None:
        """The bumper after a control step: the touching sector's centre bearing (rad, robot
        frame, left positive) or None (:meth:`lwmnav.sim.Robot.bumper` in the simulator, the
        robot's bumper topic on a real one). Called before the next :meth:`act`."""

    def sense_odometry(self, pose: Sequence[float]) -> None:
        """The robot's pose (x, y, yaw) in its odometry frame (any fixed origin: wheel
        odometry, ``/odom`` on a ROS robot), before every :meth:`act`. Navigators without a
        goal memory ignore it (the default)."""

    def reset(self, goal_image: np.ndarray) -> None:
        raise NotImplementedError

    def next_goal(self, goal_image: np.ndarray) -> None:
        self.reset(goal_image)

    def act(self, image: np.ndarray) -> Answer:
        raise NotImplementedError


class Wrapper(Navigator):
    """A behaviour around another navigator (the bumper reflex, goal search, the no-vision
    ablation): it forwards the privileged hook, the bumper, the odometry and the goals, and is
    privileged where the navigator it wraps is."""

    def __init__(self, navigator: Navigator):
        self.navigator = navigator
        self.privileged = bool(getattr(navigator, "privileged", False))

    def bind(self, world: "World", episode: "Episode", pose: PoseFn) -> None:
        if hasattr(self.navigator, "bind"):
            self.navigator.bind(world, episode, pose)

    def sense_contact(self, bumper: float | None) -> None:
        if hasattr(self.navigator, "sense_contact"):
            self.navigator.sense_contact(bumper)

    def sense_odometry(self, pose: Sequence[float]) -> None:
        if hasattr(self.navigator, "sense_odometry"):
            self.navigator.sense_odometry(pose)

    def reset(self, goal_image: np.ndarray) -> None:
        self.navigator.reset(goal_image)

    def next_goal(self, goal_image: np.ndarray) -> None:
        getattr(self.navigator, "next_goal", self.navigator.reset)(goal_image)

    def act(self, image: np.ndarray) -> Answer:
        return as_answer(self.navigator.act(image), type(self.navigator).__name__)


class Blindfold(Wrapper):
    """The no-vision ablation: the wrapped navigator sees one fixed image (mid grey, the
    camera's size) instead of every camera image; the goal image stays. A learned navigator
    whose success comes from what it sees falls to the vision-free floor under it."""

    GREY = 128

    def act(self, image: np.ndarray) -> Answer:
        view = check_image(image)
        return super().act(np.full_like(view, self.GREY))


__all__ = ["Answer", "Blindfold", "HOLD", "Navigator", "PoseFn", "Wrapper", "as_answer", "check_image"]
