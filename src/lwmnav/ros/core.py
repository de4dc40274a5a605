"""The navigator node's control step without ROS: camera, goal and bumper in; waypoints and the
reached-goal flag out, at the node's rate.

:class:`NavigatorLoop` runs any :class:`lwmnav.navigate.api.Navigator` (on a robot the
torch-free :class:`lwmnav.navigate.onnx.OnnxNavigator`, in :class:`lwmnav.navigate.reflex.BumperReflex`
when the robot has a bumper). The adapter hands it messages as they come and calls
:meth:`NavigatorLoop.step` at ``rate_hz``; each step answers the newest camera image once:

* no goal image yet, no camera image yet, a camera older than ``camera_timeout_s``, an image
  that cannot be decoded (:class:`lwmnav.ros.convert.ImageRejected`), or a navigator that
  fails on it: the step **holds** (one waypoint on the robot, which the controller obeys with
  zero velocity) and says why in ``reason``, for the node to log. Nothing of it ends the node.
* the navigator's own arrival decision (``Answer.stop``, ``docs/design.md`` §7 "Arrival
  decisions"): ``reached_goal`` from then on, holding, until a new goal image comes.
* a new goal image while running (route mode's handover): the navigator's
  :meth:`~lwmnav.navigate.api.Navigator.next_goal`, which keeps what it remembers of the way.
* each camera message is decoded as it arrives (as NoMaD's node converts each one), and a
  rejected one is reported at once; the next step holds unless a good image came after it.
* no new camera image since the last step (the camera is slower than the node): the last
  answer again, without asking the navigator twice about one view (its arrival decision
  counts answers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple  # noqa: UP035 -- typing's Callable subscripts at run time on Python 3.8 (docs/guides/ros.md)

import numpy as np

from lwmnav.images import check_image
from lwmnav.navigate.api import HOLD, Navigator
from lwmnav.ros.convert import ImageRejected, waypoint_message
from lwmnav.ros.watchdog import Freshness


@dataclass(frozen=True)
class NavigateParams:
    """The navigator node's timing (``configs/ros/navigate.yaml``, ``navigate:``)."""

    rate_hz: float = 4.0  # NoMaD's navigate.py runs at 4 Hz too
    camera_timeout_s: float = 1.0  # a camera image older than this holds the robot
    waypoint_index: int = 1  # the answer's waypoint that goes on /waypoint (the controller drives towards it)
    bumper_timeout_s: float = 0.5  # a bumper reading older than this counts as clear

    def __post_init__(self) -> None:
        for name in ("rate_hz", "camera_timeout_s", "bumper_timeout_s"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"navigate parameter {name} must be a finite number > 0. Got {value!r}")
        if int(self.waypoint_index) < 0:
            raise ValueError(f"navigate parameter waypoint_index must be ≥ 0. Got {self.waypoint_index!r}")


class StepOutput(NamedTuple):
    """What one control step publishes. ``waypoints`` [K, 3] for the Path, ``waypoint`` the
    ``/waypoint`` data (NoMaD's [x, y, cos yaw, sin yaw]); ``reason`` says why the robot holds
    (None when it follows the navigator); ``acted`` whether the navigator answered a new image;
    ``repeat`` whether this is the previous step's output again (no new image came)."""

    waypoints: np.ndarray
    waypoint: list[float]
    reached_goal: bool
    reason: str | None
    acted: bool
    repeat: bool = False


Decode = Callable[[], np.ndarray]


class NavigatorLoop:
    """One navigator behind ROS-shaped inputs (module docstring)."""

    def __init__(self, navigator: Navigator, params: NavigateParams | None = None):
        self.navigator = navigator
        self.params = params or NavigateParams()
        self.camera = Freshness("camera image", self.params.camera_timeout_s)
        self.has_goal = False
        self.reached_goal = False
        self.answers = 0
        self._frame: np.ndarray | None = None  # the newest camera image no step has answered yet
        self._rejected: str | None = None  # why the newest camera message was rejected
        self._bumper: tuple[float | None, float] = (None, -math.inf)
        self._last = self._hold(None)

    def on_camera(self, decode: Decode, now: float) -> str | None:
        """A camera message arrived: ``decode()`` gives its uint8 RGB array or raises
        :class:`ImageRejected`. It is decoded at once (a rejected message must be reported
        even when a good one follows before the next step), and None or the rejection's
        reason is returned for the adapter to log. A rejected message does not count as a
        camera image for the watchdog, and the step after it holds unless a good one came."""
        try:
            image = decode()
        except ImageRejected as exc:
            self._frame, self._rejected = None, f"camera image rejected: {exc}"
            return self._rejected
        self._frame, self._rejected = image, None
        self.camera.mark(now)
        return None

    def on_goal(self, image: np.ndarray | Decode) -> str | None:
        """A goal image (an array, or a camera-style ``decode``): the first one starts the task,
        a later one hands over to it. Returns None, or why it was refused (the goal stays)."""
        try:
            goal = check_image(image() if callable(image) else image, "goal image")
            if self.has_goal:
                getattr(self.navigator, "next_goal", self.navigator.reset)(goal)
            else:
                self.navigator.reset(goal)
        except (ImageRejected, ValueError) as exc:
            return f"goal image rejected: {exc}"
        self.has_goal, self.reached_goal = True, False
        self._last = self._hold(None)
        return None

    def on_bumper(self, bearing: float | None, now: float) -> None:
        """The bumper: the touching sector's bearing (rad, left positive), or None / NaN when clear."""
        clear = bearing is None or not math.isfinite(bearing)
        self._bumper = (None if clear else float(bearing), float(now))

    def _hold(self, reason: str | None) -> StepOutput:
        return StepOutput(HOLD.copy(), waypoint_message(HOLD, 0), self.reached_goal, reason, False)

    def step(self, now: float) -> StepOutput:
        if not self.has_goal:
            return self._hold("no goal image yet")
        if self.reached_goal:
            return self._hold(None)
        # the newest message's own fault first: it says more than the watchdog
        if self._rejected is not None:
            self._last, self._rejected = self._hold(self._rejected), None
            return self._last
        stale = self.camera.stale(now)
        if stale is not None:
            self._frame = None
            return self._hold(stale)
        if self._frame is None:
            return self._last._replace(acted=False, repeat=True)
        image, self._frame = self._frame, None
        bearing, seen = self._bumper
        self.navigator.sense_contact(bearing if now - seen <= self.params.bumper_timeout_s else None)
        try:
            answer = self.navigator.act(image)
        except Exception as exc:  # noqa: BLE001 -- a navigator's failure on one image holds the robot; it must not end the node
            self._last = self._hold(f"navigator failed on this image: {type(exc).__name__}: {exc}")
            return self._last
        self.answers += 1
        if answer.stop:
            self.reached_goal = True
            self._last = self._hold(None)
            return self._last._replace(acted=True)
        self._last = StepOutput(answer.waypoints, waypoint_message(answer.waypoints, self.params.waypoint_index), False, None, True)
        return self._last


__all__ = ["NavigateParams", "NavigatorLoop", "StepOutput"]
