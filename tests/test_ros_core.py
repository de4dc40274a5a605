"""The ROS nodes' logic without ROS (issue #36, item 3): image message conversion, the
watchdogs and the rate, the navigator node's control step and the waypoint controller. The
closed loop through a real ROS master is tests/test_ros.py."""

from __future__ import annotations

import io
import math
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from lwmnav.navigate.api import Answer, Navigator
from lwmnav.navigate.reflex import BumperReflex
from lwmnav.ros.controller import ControllerParams, WaypointController
from lwmnav.ros.convert import (
    ImageRejected,
    fields_from_image,
    image_from_compressed,
    image_from_fields,
    path_poses,
    waypoint_from_message,
    waypoint_message,
)
from lwmnav.ros.core import NavigateParams, NavigatorLoop
from lwmnav.ros.watchdog import Freshness, Pacer, ReasonLog

RGB = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)


# --- conversion ---------------------------------------------------------------------------

@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "RGB8"])
def test_colour_encodings_give_rgb(encoding):
    name = encoding.lower()
    pixels = RGB[:, :, ::-1] if name.startswith("bgr") else RGB
    if name.endswith("a8"):
        pixels = np.concatenate([pixels, np.full((5, 7, 1), 9, np.uint8)], axis=2)
    channels = pixels.shape[2]
    np.testing.assert_array_equal(image_from_fields(encoding, 5, 7, 7 * channels, pixels.tobytes()), RGB)


def test_mono8_repeats_its_channel_and_padded_rows_are_cut():
    grey = RGB[:, :, 0]
    padded = np.concatenate([grey, np.zeros((5, 3), np.uint8)], axis=1)  # a driver's row padding: step 10 > width 7
    out = image_from_fields("mono8", 5, 7, 10, padded.tobytes())
    np.testing.assert_array_equal(out, np.repeat(grey[:, :, None], 3, axis=2))


@pytest.mark.parametrize("fields, says", [
    (("16UC1", 5, 7, 14, bytes(70)), "encoding '16UC1' is not supported; supported: rgb8, bgr8, rgba8, bgra8, mono8"),
    (("rgb8", 5, 7, 21, bytes(50)), "data holds 50 bytes, step x height = 105"),
    (("rgb8", 5, 7, 20, bytes(100)), "step 20 bytes is shorter than a row (7 px x 3 bytes = 21)"),
    (("rgb8", 0, 7, 21, b""), "both sides must be ≥ 1"),
])
def test_bad_raw_images_are_rejected_with_the_reason(fields, says):
    with pytest.raises(ImageRejected) as err:
        image_from_fields(*fields)
    assert says in str(err.value)


@pytest.mark.parametrize("fmt", ["PNG", "JPEG"])
def test_compressed_images_decode(fmt):
    buffer = io.BytesIO()
    Image.fromarray(RGB).save(buffer, format=fmt, quality=100)
    out = image_from_compressed("rgb8; jpeg compressed bgr8", buffer.getvalue())
    assert out.shape == (5, 7, 3) and out.dtype == np.uint8
    if fmt == "PNG":
        np.testing.assert_array_equal(out, RGB)


def test_bad_compressed_images_are_rejected_with_the_reason():
    buffer = io.BytesIO()
    Image.fromarray(RGB).save(buffer, format="GIF")
    with pytest.raises(ImageRejected, match="compressed image is GIF; supported: JPEG, PNG"):
        image_from_compressed("gif", buffer.getvalue())
    with pytest.raises(ImageRejected, match=r"format 'jpeg', 5 bytes\) could not be decoded"):
        image_from_compressed("jpeg", b"\xff\xd8abc")
    with pytest.raises(ImageRejected, match="has no data"):
        image_from_compressed("jpeg", b"")


def test_fields_round_trip_and_waypoint_layouts():
    np.testing.assert_array_equal(image_from_fields(*fields_from_image(RGB)), RGB)
    waypoints = np.array([[0.2, 0.1, 0.3], [0.5, -0.2, -1.0]])
    data = waypoint_message(waypoints, 1)
    assert data == pytest.approx([0.5, -0.2, math.cos(-1.0), math.sin(-1.0)])
    assert waypoint_message(waypoints, 5) == data  # past the end: the last one
    assert waypoint_from_message(data) == pytest.approx((0.5, -0.2, -1.0))
    assert waypoint_from_message([1.0, 2.0]) == (1.0, 2.0, None)  # NoMaD's 2-value waypoint
    with pytest.raises(ValueError, match="2 or 4 finite numbers"):
        waypoint_from_message([1.0, float("nan")])
    (x, y, qz, qw), _ = path_poses(waypoints)
    assert (x, y) == (0.2, 0.1) and 2 * math.atan2(qz, qw) == pytest.approx(0.3)


# --- watchdogs and rate -----------------------------------------------------------------

def test_freshness_and_pacer():
    camera = Freshness("camera image", 1.0)
    assert camera.stale(0.0) == "no camera image yet"
    camera.mark(10.0)
    assert camera.stale(10.9) is None
    assert camera.stale(11.5) == "camera image stale: the last one is 1.50 s old (timeout 1 s)"
    pacer = Pacer(4.0)
    assert pacer.due(0.0) and not pacer.due(0.1) and pacer.wait_s(0.1) == pytest.approx(0.15)
    assert pacer.due(0.25) and pacer.due(0.5)
    assert pacer.due(2.0) and not pacer.due(2.1)  # late: the next one a period later, no burst of catch-up steps
    with pytest.raises(ValueError, match="rate must be a finite number of Hz > 0"):
        Pacer(0)


def test_reason_log_reports_a_reason_once_then_every_repeat():
    log = ReasonLog(repeat_s=5.0)
    said = [t for t in (0.0, 0.25, 0.5, 4.9, 5.1) if log.should_log(f"camera image stale: {t} s", t)]
    assert said == [0.0, 5.1]
    assert log.should_log("camera image rejected: bad", 5.2) and not log.should_log(None, 5.3)
    assert log.should_log("camera image rejected: bad", 5.4)  # it came back after a clear step
    assert log.should_log("reached goal", 6.0, repeat=False) and not log.should_log("reached goal", 20.0, repeat=False)
    each = ReasonLog(by_kind=False)
    assert [each.should_log(r, 0.0) for r in ("rejected: a", "rejected: a", "rejected: b")] == [True, False, True]


# --- the navigator node's step ------------------------------------------------------------

class Scripted(Navigator):
    """Answers from a list; STOP where the list says "stop"; records what it was given."""

    def __init__(self, answers):
        self.answers, self.seen, self.goals, self.handovers = list(answers), [], [], 0

    def reset(self, goal_image):
        self.goals.append(goal_image)

    def next_goal(self, goal_image):
        self.handovers += 1
        self.goals.append(goal_image)

    def act(self, image):
        self.seen.append(image)
        a = self.answers.pop(0)
        if a == "stop":
            return Answer.halt(0.1)
        if a == "fail":
            raise ValueError("an image the model cannot take")
        return Answer(np.array([[0.3, 0.0, 0.0], [0.6, 0.1, 0.2]]))


def frame(image=RGB):
    return lambda: image


def test_step_holds_with_a_reason_until_goal_and_camera_come():
    nav = Scripted(["go"])
    loop = NavigatorLoop(nav, NavigateParams(camera_timeout_s=1.0))
    out = loop.step(0.0)
    assert out.reason == "no goal image yet" and out.waypoint == [0.0, 0.0, 1.0, 0.0] and not out.reached_goal
    assert loop.on_goal(RGB) is None
    assert loop.step(0.1).reason == "no camera image yet"
    loop.on_camera(frame(), 0.2)
    out = loop.step(0.25)
    assert out.acted and out.reason is None and out.waypoint == pytest.approx([0.6, 0.1, math.cos(0.2), math.sin(0.2)])
    assert len(out.waypoints) == 2 and nav.seen[0] is RGB


def test_step_answers_each_camera_image_once_then_holds_when_stale():
    nav = Scripted(["go", "go"])
    loop = NavigatorLoop(nav, NavigateParams(camera_timeout_s=1.0))
    loop.on_goal(RGB)
    loop.on_camera(frame(), 0.0)
    first = loop.step(0.1)
    again = loop.step(0.35)  # no new image: the same answer, the navigator not asked twice
    assert first.acted and not again.acted and again.waypoint == first.waypoint and len(nav.seen) == 1
    assert again.repeat and not first.repeat  # the node does not send a repeat again
    stale = loop.step(1.2)
    assert stale.reason.startswith("camera image stale: the last one is 1.20 s old") and stale.waypoint == [0.0, 0.0, 1.0, 0.0]
    loop.on_camera(frame(), 1.3)
    assert loop.step(1.35).acted and len(nav.seen) == 2


def test_a_rejected_image_or_a_failing_navigator_holds_and_the_next_image_drives():
    nav = Scripted(["fail", "go", "go"])
    loop = NavigatorLoop(nav)
    loop.on_goal(RGB)
    reason = loop.on_camera(lambda: image_from_fields("16UC1", 5, 7, 14, bytes(70)), 0.0)
    assert reason.startswith("camera image rejected: encoding '16UC1' is not supported")  # said at once, for the log
    out = loop.step(0.1)
    assert out.reason == reason and out.waypoint == [0.0, 0.0, 1.0, 0.0] and nav.seen == []
    assert loop.step(0.2).reason == "no camera image yet"  # still holding: no good image has come
    assert loop.on_camera(frame(), 0.3) is None
    assert loop.step(0.35).reason == "navigator failed on this image: ValueError: an image the model cannot take"
    loop.on_camera(frame(), 0.5)
    assert loop.step(0.6).reason is None
    # a rejected message followed by a good one before the step: the step answers the good one
    loop.on_camera(lambda: image_from_fields("rgb8", 5, 7, 21, b"short"), 0.7)
    loop.on_camera(frame(), 0.75)
    assert loop.step(0.8).acted


def test_stop_latches_reached_goal_until_a_new_goal_hands_over():
    nav = Scripted(["go", "stop", "go"])
    loop = NavigatorLoop(nav)
    loop.on_goal(RGB)
    for t, want in ((0.0, False), (0.25, True)):
        loop.on_camera(frame(), t)
        assert loop.step(t + 0.1).reached_goal is want
    loop.on_camera(frame(), 0.5)
    held = loop.step(0.6)
    assert held.reached_goal and held.waypoint == [0.0, 0.0, 1.0, 0.0] and len(nav.seen) == 2  # no more answers after STOP
    assert loop.on_goal(np.zeros((4, 4, 3), np.uint8)) is None and nav.handovers == 1
    loop.on_camera(frame(), 0.7)
    out = loop.step(0.75)
    assert not out.reached_goal and out.acted
    assert loop.on_goal(np.zeros((4, 4), np.uint8)).startswith("goal image rejected: goal image must be uint8 [H, W, 3]")


def test_bumper_reaches_the_reflex_while_fresh():
    nav = BumperReflex(Scripted(["go", "go", "go"]))
    loop = NavigatorLoop(nav, NavigateParams(bumper_timeout_s=0.5))
    loop.on_goal(RGB)
    loop.on_bumper(0.0, 0.0)
    loop.on_camera(frame(), 0.0)
    escape = loop.step(0.1)
    assert nav.escapes == 1 and len(escape.waypoints) == 1 and abs(math.degrees(escape.waypoints[0, 2])) == pytest.approx(110)
    loop.on_bumper(float("nan"), 0.2)  # clear
    loop.on_camera(frame(), 0.3)
    assert len(loop.step(0.35).waypoints) == 2 and nav.escapes == 1
    loop.on_bumper(0.5, 0.4)
    loop.on_camera(frame(), 1.5)
    assert len(loop.step(1.5).waypoints) == 2 and nav.escapes == 1  # a reading 1.1 s old counts as clear


# --- the controller -----------------------------------------------------------------------

def test_controller_law_limits_and_stops():
    ctrl = WaypointController(ControllerParams())
    assert ctrl.command(0.0) == (0.0, 0.0, "no waypoint yet", True)
    ctrl.on_waypoint(1.0, 0.0, 0.0)
    v, w, reason, _ = ctrl.command(0.0)
    assert (v, w, reason) == (0.5, 0.0, None)  # straight ahead at top speed
    ctrl.on_waypoint(0.0, 1.0, 0.1)
    v, w, _, _ = ctrl.command(0.1)
    assert v == 0.0 and w == 1.5  # 90° off: turn in place at the top turn rate
    ctrl.on_waypoint(0.2, 0.0, 0.2)
    assert ctrl.command(0.2).linear == pytest.approx(0.3)  # slows down onto it: 1.5 x 0.2 m
    ctrl.on_waypoint(0.05, 0.0, 0.3)
    assert ctrl.command(0.3) == (0.0, 0.0, "at the waypoint", False)
    stale = ctrl.command(1.5)
    assert stale.linear == 0.0 and stale.fault and stale.reason.startswith("waypoint stale: the last one is 1.20 s old")
    ctrl.on_waypoint(1.0, 0.0, 2.0)
    ctrl.on_reached_goal(True)
    assert ctrl.command(2.0) == (0.0, 0.0, "reached goal", False)
    ctrl.on_reached_goal(False)
    assert ctrl.command(2.0).linear == 0.5
    with pytest.raises(ValueError, match="max_linear must be a finite number > 0"):
        ControllerParams(max_linear=0)


def test_controller_follows_its_own_motion_between_waypoints():
    ctrl = WaypointController(ControllerParams())
    ctrl.on_waypoint(1.0, 0.0, 0.0)
    for k in range(10):  # 1 s at 10 Hz towards a point 1 m ahead
        ctrl.command(0.1 * k)
    assert ctrl.target[0] == pytest.approx(0.55, abs=0.01)  # 9 ticks of 0.05 m driven off the target
    ctrl.on_waypoint(1.0, 0.0, 1.0)
    assert ctrl.target == (1.0, 0.0)  # a new waypoint is in the robot's current frame


def test_ros_free_modules_import_without_torch_or_rospy():
    script = """
import sys, importlib.abc
class Hidden(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "rospy", "rclpy"):
            raise ImportError(name + " is hidden")
sys.meta_path.insert(0, Hidden())
import lwmnav.ros, lwmnav.ros.convert, lwmnav.ros.watchdog, lwmnav.ros.core, lwmnav.ros.controller
import lwmnav.navigate.onnx, lwmnav.navigate.reflex
assert not any(m.split(".")[0] in ("torch", "rospy") for m in sys.modules)
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", script], check=False, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
