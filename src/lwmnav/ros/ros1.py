"""The ROS 1 (rospy) adapter: the navigator node and the controller node (``docs/guides/ros.md``).

The only module of lwmnav that imports rospy; what the nodes decide is in the ROS-free
:mod:`lwmnav.ros.core`, :mod:`lwmnav.ros.controller`, :mod:`lwmnav.ros.convert` and
:mod:`lwmnav.ros.watchdog`. Here: parameters, subscriptions, publishers, the loop and the log.

``lwmnav-ros-navigate`` (node ``navigate``) runs an exported navigator through the torch-free
ONNX runtime, with the bumper reflex when ``~bumper_topic`` is set:

* in: ``~camera_topic`` (``sensor_msgs/Image``, or ``CompressedImage`` for a topic ending in
  ``/compressed``), the goal (``~goal_image``, a file, and/or ``~goal_topic``, a
  ``sensor_msgs/Image`` that replaces the goal while running), ``~bumper_topic``
  (``std_msgs/Float32``: the touching sector's bearing in rad, left positive; NaN when clear);
* out at ``~rate_hz``: ``~waypoint_topic`` (NoMaD's ``/waypoint``, ``std_msgs/Float32MultiArray``
  [x, y, cos yaw, sin yaw]), ``~path_topic`` (``nav_msgs/Path``, every waypoint of the answer,
  for RViz), ``~reached_goal_topic`` (``std_msgs/Bool``, the navigator's own STOP).

``lwmnav-ros-controller`` (node ``controller``) turns ``/waypoint`` and the reached-goal flag
into ``~cmd_vel_topic`` (``geometry_msgs/Twist``) at its own ``~rate_hz``.

Both use the computer's monotonic clock for their watchdogs (the age of an input is how long
ago it arrived here, whatever the message stamps or ``/use_sim_time`` say).
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from typing import Any

import rospy
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Path
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Bool, Float32, Float32MultiArray

from lwmnav.ros.controller import ControllerParams, WaypointController
from lwmnav.ros.convert import (
    image_from_compressed,
    image_from_fields,
    path_poses,
    waypoint_from_message,
)
from lwmnav.ros.core import NavigateParams, NavigatorLoop, StepOutput
from lwmnav.ros.watchdog import Pacer, ReasonLog

#: the topics of NoMaD's deployment (its topic_names.py), so that its users find theirs
DEFAULT_TOPICS = {
    "camera_topic": "/usb_cam/image_raw",
    "goal_topic": "",
    "bumper_topic": "",
    "waypoint_topic": "/waypoint",
    "path_topic": "/lwmnav/path",
    "reached_goal_topic": "/topoplan/reached_goal",
    "cmd_vel_topic": "/cmd_vel",
}
#: longest sleep of a node's loop, so that it notices a shutdown soon
MAX_SLEEP_S = 0.05


def private_params(cls: Any) -> Any:
    """A parameters dataclass from the node's private parameters (``~name``), each field's
    default where it is not set, cast to the default's type."""
    values = {}
    for f in dataclasses.fields(cls):
        value = rospy.get_param("~" + f.name, f.default)
        values[f.name] = type(f.default)(value)
    return cls(**values)


def topic(name: str) -> str:
    return str(rospy.get_param("~" + name, DEFAULT_TOPICS[name]))


def camera_message_type(name: str) -> type:
    """CompressedImage for a topic ending in ``/compressed`` (image_transport's name for it), else Image."""
    return CompressedImage if name.rstrip("/").endswith("/compressed") else Image


def decoder(msg: Any):
    """The conversion of an image message to uint8 RGB, for :meth:`NavigatorLoop.on_camera`."""
    if isinstance(msg, CompressedImage):
        return lambda: image_from_compressed(msg.format, msg.data)
    return lambda: image_from_fields(msg.encoding, msg.height, msg.width, msg.step, msg.data, msg.is_bigendian)


def read_goal_file(path: str):
    """uint8 RGB of an image file; an OSError or ValueError names the file."""
    import numpy as np
    from PIL import Image as PILImage

    try:
        with PILImage.open(path) as im:
            return np.array(im.convert("RGB"), dtype=np.uint8)
    except FileNotFoundError:
        raise FileNotFoundError(f"goal image {path}: no such file") from None
    except (OSError, ValueError, SyntaxError) as exc:
        raise ValueError(f"goal image {path}: not a readable image ({exc})") from None


class NavigateNode:
    """The navigator node's publishers and subscriptions around one :class:`NavigatorLoop`."""

    def __init__(self, loop: NavigatorLoop, frame_id: str):
        self.loop = loop
        self.frame_id = frame_id
        self.lock = threading.Lock()  # rospy calls back from its own threads
        self.log = ReasonLog()
        self.rejections = ReasonLog(by_kind=False)
        self.waypoint_pub = rospy.Publisher(topic("waypoint_topic"), Float32MultiArray, queue_size=1)
        self.path_pub = rospy.Publisher(topic("path_topic"), Path, queue_size=1)
        self.reached_pub = rospy.Publisher(topic("reached_goal_topic"), Bool, queue_size=1, latch=True)
        camera = topic("camera_topic")
        rospy.Subscriber(camera, camera_message_type(camera), self.on_camera, queue_size=1, buff_size=2 ** 24)
        if topic("goal_topic"):
            rospy.Subscriber(topic("goal_topic"), Image, self.on_goal, queue_size=1, buff_size=2 ** 24)
        if topic("bumper_topic"):
            rospy.Subscriber(topic("bumper_topic"), Float32, self.on_bumper, queue_size=1)
        self.reached = None

    def on_camera(self, msg: Any) -> None:
        now = time.monotonic()
        with self.lock:
            rejected = self.loop.on_camera(decoder(msg), now)
            report = rejected is not None and self.rejections.should_log(rejected, now)
        if report:
            rospy.logwarn(f"navigate: {rejected} (topic {topic('camera_topic')})")

    def on_goal(self, msg: Any) -> None:
        with self.lock:
            refused = self.loop.on_goal(decoder(msg))
        if refused:
            rospy.logwarn(f"navigate: {refused}; keeping the goal it had")
        else:
            rospy.loginfo(f"navigate: new goal image from {topic('goal_topic')}")

    def on_bumper(self, msg: Any) -> None:
        with self.lock:
            self.loop.on_bumper(float(msg.data), time.monotonic())

    def publish(self, out: StepOutput) -> None:
        # A repeated output (no new camera image since the last step) is not sent again: the
        # controller keeps moving its target by its own motion, which a resent waypoint, in the
        # frame of the old image, would undo.
        if not out.repeat:
            self.publish_answer(out)
        if out.reached_goal != self.reached:  # latched: a late subscriber still hears the last state
            self.reached_pub.publish(Bool(data=out.reached_goal))
            self.reached = out.reached_goal
            if out.reached_goal:
                rospy.loginfo(f"navigate: reached the goal (the navigator's STOP after {self.loop.answers} answers); "
                              "holding until a new goal image")

    def publish_answer(self, out: StepOutput) -> None:
        self.waypoint_pub.publish(Float32MultiArray(data=out.waypoint))
        path = Path()
        path.header.stamp = rospy.Time.now()
        path.header.frame_id = self.frame_id
        for x, y, qz, qw in path_poses(out.waypoints):
            pose = PoseStamped()
            pose.header = path.header
            pose.pose.position.x, pose.pose.position.y = x, y
            pose.pose.orientation.z, pose.pose.orientation.w = qz, qw
            path.poses.append(pose)
        self.path_pub.publish(path)

    def spin(self) -> None:
        pacer = Pacer(self.loop.params.rate_hz)
        while not rospy.is_shutdown():
            now = time.monotonic()
            if pacer.due(now):
                with self.lock:
                    out = self.loop.step(now)
                self.publish(out)
                if self.log.should_log(out.reason, now):
                    rospy.logwarn(f"navigate: holding still: {out.reason}")
            time.sleep(min(pacer.wait_s(time.monotonic()), MAX_SLEEP_S))


def navigate_main(argv: list[str] | None = None) -> int:
    """``lwmnav-ros-navigate``: the navigator node. A missing or unreadable model or goal file
    ends it at start-up with the reason (exit status 1); nothing later does."""
    from lwmnav.navigate.onnx import OnnxNavigator
    from lwmnav.navigate.reflex import ESCAPE_DEG, ESCAPE_M, BumperReflex

    rospy.init_node("navigate", argv=argv)
    model = str(rospy.get_param("~model", ""))
    goal_file = str(rospy.get_param("~goal_image", ""))
    try:
        if not model:
            raise ValueError("the parameter ~model (an ONNX file from `lwmnav export onnx`) is not set")
        params = private_params(NavigateParams)
        threads = int(rospy.get_param("~threads", 1))
        navigator = OnnxNavigator(model, intra_op_threads=threads)
        kind = navigator.info.kind
        if topic("bumper_topic"):
            navigator = BumperReflex(navigator, float(rospy.get_param("~escape_deg", ESCAPE_DEG)),
                                     float(rospy.get_param("~escape_m", ESCAPE_M)))
        goal = read_goal_file(goal_file) if goal_file else None
    except (OSError, ValueError) as exc:  # DeployError is a ValueError
        rospy.logfatal(f"navigate: cannot start: {exc}")
        return 1
    loop = NavigatorLoop(navigator, params)
    if goal is not None and (refused := loop.on_goal(goal)):
        rospy.logfatal(f"navigate: cannot start: {goal_file}: {refused}")
        return 1
    if goal is None and not topic("goal_topic"):
        rospy.logwarn("navigate: neither ~goal_image nor ~goal_topic is set: the robot will hold still")
    node = NavigateNode(loop, str(rospy.get_param("~frame_id", "base_link")))
    reflex = f", bumper reflex on {topic('bumper_topic')}" if topic("bumper_topic") else ""
    rospy.loginfo(f"navigate: {model} ({kind} graph{reflex}) at {params.rate_hz:g} Hz on {topic('camera_topic')}")
    node.spin()
    return 0


def controller_main(argv: list[str] | None = None) -> int:
    """``lwmnav-ros-controller``: ``/waypoint`` and the reached-goal flag → ``/cmd_vel``."""
    rospy.init_node("controller", argv=argv)
    try:
        controller = WaypointController(private_params(ControllerParams))
        pacer = Pacer(float(rospy.get_param("~rate_hz", 10.0)))
    except ValueError as exc:
        rospy.logfatal(f"controller: cannot start: {exc}")
        return 1
    lock = threading.Lock()
    log = ReasonLog()

    def on_waypoint(msg: Any) -> None:
        try:
            x, y, _ = waypoint_from_message(msg.data)
        except ValueError as exc:
            rospy.logwarn_throttle(5.0, f"controller: ignoring a waypoint: {exc}")
            return
        with lock:
            controller.on_waypoint(x, y, time.monotonic())

    def on_reached(msg: Any) -> None:
        with lock:
            controller.on_reached_goal(bool(msg.data))

    cmd_pub = rospy.Publisher(topic("cmd_vel_topic"), Twist, queue_size=1)
    rospy.Subscriber(topic("waypoint_topic"), Float32MultiArray, on_waypoint, queue_size=1)
    rospy.Subscriber(topic("reached_goal_topic"), Bool, on_reached, queue_size=1)
    rospy.on_shutdown(lambda: cmd_pub.publish(Twist()))  # leave the robot standing
    while not rospy.is_shutdown():
        now = time.monotonic()
        if pacer.due(now):
            with lock:
                command = controller.command(now)
            twist = Twist()
            twist.linear.x, twist.angular.z = command.linear, command.angular
            cmd_pub.publish(twist)
            if log.should_log(command.reason, now, repeat=command.fault):
                (rospy.logwarn if command.fault else rospy.loginfo)(f"controller: zero velocity: {command.reason}")
        time.sleep(min(pacer.wait_s(time.monotonic()), MAX_SLEEP_S))
    return 0


def run_navigate() -> None:
    sys.exit(navigate_main())


def run_controller() -> None:
    sys.exit(controller_main())

