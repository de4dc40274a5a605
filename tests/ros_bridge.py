"""The simulator as a ROS robot, for tests/test_ros.py: run with the ROS environment's python,
``python tests/ros_bridge.py CONFIG.json``.

It publishes the embedded simulator's camera (``sensor_msgs/Image`` rgb8) and applies
``/cmd_vel`` (``geometry_msgs/Twist``) to the simulated robot in real time, and records what
it hears (every ``cmd_vel``, ``reached_goal``, waypoint and path message) and the robot's
distance to the goal into the config's ``out`` JSON when it ends.

``mode``:

* ``script``: a learned navigator drives (through the navigator and controller nodes); the
  bridge walks through the test's phases as it sees them happen: drive (until the robot has
  been commanded to move), corrupt (two image messages the node must reject: an unsupported
  encoding and data of the wrong size), stale (no camera for ``stale_s``), resume (until
  ``reached_goal`` and ``hold_s`` more), handover (a new goal image on ``goal_topic``, until
  ``reached_goal`` goes false and ``hold_s`` more).
* ``oracle``: the bridge knows the goal pose and answers its own camera with the simulator's
  oracle (:class:`lwmnav.navigate.privileged.OracleNavigator`) through
  :class:`lwmnav.ros.core.NavigatorLoop`, publishing ``/waypoint`` and ``reached_goal`` as the
  navigator node does; the controller node drives. It ends ``hold_s`` after ``reached_goal``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import rospy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Path as PathMsg
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Bool, Float32MultiArray

from lwmnav.navigate.privileged import OracleNavigator
from lwmnav.ros.convert import fields_from_image
from lwmnav.ros.core import NavigateParams, NavigatorLoop
from lwmnav.sim import EpisodeConfig, Renderer, Robot, generate_world, sample_episode

TICK_S = 0.05  # the simulated robot integrates /cmd_vel in ticks of this length
CAMERA_EVERY = 2  # a camera image every this many ticks (10 Hz)
CMD_TIMEOUT_S = 0.5  # the robot's own safety: an older /cmd_vel is zero


def image_message(image: np.ndarray) -> Image:
    f = fields_from_image(image)
    msg = Image(encoding=f.encoding, height=f.height, width=f.width, step=f.step, data=f.data)
    msg.header.stamp = rospy.Time.now()
    return msg


def compressed_message(image: np.ndarray) -> CompressedImage:
    import io

    from PIL import Image as PILImage

    buffer = io.BytesIO()
    PILImage.fromarray(image).save(buffer, format="JPEG", quality=90)
    msg = CompressedImage(format="jpeg", data=buffer.getvalue())
    msg.header.stamp = rospy.Time.now()
    return msg


def main(config_path: str) -> None:
    cfg = json.loads(Path(config_path).read_text())
    rospy.init_node(cfg.get("name", "sim_bridge"), disable_signals=False)
    world = generate_world(int(cfg["world_seed"]))
    episode = sample_episode(world, int(cfg.get("episode", 0)), EpisodeConfig(min_m=cfg["min_m"], max_m=cfg["max_m"],
                                                                              start_heading="departure"))
    robot = Robot(world, episode.start)
    renderer = Renderer(world, int(cfg.get("image_size", 64)))
    goal_image = renderer.render(episode.goal)
    if cfg.get("goal_file"):
        from PIL import Image as PILImage

        PILImage.fromarray(goal_image).save(cfg["goal_file"])
    t0 = time.monotonic()

    def clock() -> float:
        return time.monotonic() - t0

    record: dict = {"cmd_vel": [], "reached_goal": [], "waypoints": [], "paths": 0, "events": [], "poses": [],
                    "goal": episode.goal.tolist(), "start": episode.start.tolist(), "shortest_path_m": episode.shortest_path_m}
    last_cmd = [0.0, 0.0, -math.inf]

    def on_cmd(msg: Twist) -> None:
        last_cmd[:] = [msg.linear.x, msg.angular.z, clock()]
        record["cmd_vel"].append([clock(), msg.linear.x, msg.angular.z])

    rospy.Subscriber(cfg["cmd_vel_topic"], Twist, on_cmd, queue_size=10)
    rospy.Subscriber(cfg["reached_goal_topic"], Bool, lambda m: record["reached_goal"].append([clock(), bool(m.data)]), queue_size=10)
    rospy.Subscriber(cfg["waypoint_topic"], Float32MultiArray, lambda m: record["waypoints"].append([clock(), list(m.data)]), queue_size=10)
    if cfg.get("path_topic"):
        rospy.Subscriber(cfg["path_topic"], PathMsg, lambda m: record.__setitem__("paths", record["paths"] + 1), queue_size=10)
    camera = rospy.Publisher(cfg["camera_topic"], Image, queue_size=1)
    # the same view as a JPEG on image_transport's compressed topic, for a second navigator node
    compressed = rospy.Publisher(cfg["compressed_topic"], CompressedImage, queue_size=1) if cfg.get("compressed_topic") else None
    record["extra_waypoints"] = {}
    for name in cfg.get("record_waypoints", []):
        record["extra_waypoints"][name] = []
        rospy.Subscriber(name, Float32MultiArray, lambda m, name=name: record["extra_waypoints"][name].append(list(m.data)),
                         queue_size=10)
    goal_pub = rospy.Publisher(cfg["goal_topic"], Image, queue_size=1, latch=True) if cfg.get("goal_topic") else None

    oracle = None
    if cfg["mode"] == "oracle":
        navigator = OracleNavigator()
        navigator.bind(world, episode, lambda: robot.pose)
        oracle = NavigatorLoop(navigator, NavigateParams())
        oracle.on_goal(goal_image)
        waypoint_pub = rospy.Publisher(cfg["waypoint_topic"], Float32MultiArray, queue_size=1)
        reached_pub = rospy.Publisher(cfg["reached_goal_topic"], Bool, queue_size=1, latch=True)
        oracle_every = round(0.25 / TICK_S)

    def event(name: str) -> None:
        record["events"].append([clock(), name])
        rospy.loginfo(f"bridge: {name}")

    phase, since, corrupt_sent = "drive", 0.0, 0
    event(phase)
    deadline = float(cfg.get("timeout_s", 30.0))
    tick = 0
    next_tick = time.monotonic()
    while not rospy.is_shutdown() and clock() < deadline:
        now = clock()
        v, w, seen = last_cmd
        if now - seen > CMD_TIMEOUT_S:
            v = w = 0.0
        robot.step(v, w, TICK_S)
        distance = math.hypot(robot.x - episode.goal[0], robot.y - episode.goal[1])
        if tick % CAMERA_EVERY == 0:
            record["poses"].append([now, robot.x, robot.y, robot.yaw, distance])
            view = renderer.render(robot.pose)
            if phase == "stale":
                pass
            elif phase == "corrupt" and corrupt_sent < 2 and tick % (4 * CAMERA_EVERY) == 0:
                bad = image_message(view)
                if corrupt_sent == 0:
                    bad.encoding = "16UC1"  # a depth image on the colour topic
                else:
                    bad.data = bad.data[: len(bad.data) // 2]  # a truncated message
                camera.publish(bad)
                corrupt_sent += 1
                event(f"corrupt image {corrupt_sent} sent ({'encoding 16UC1' if corrupt_sent == 1 else 'half its data'})")
            else:
                camera.publish(image_message(view))
            if compressed is not None and phase != "stale":
                compressed.publish(compressed_message(view))
        if oracle is not None and tick % oracle_every == 0:
            oracle.on_camera(lambda view=view: view, time.monotonic())
            out = oracle.step(time.monotonic())
            waypoint_pub.publish(Float32MultiArray(data=out.waypoint))
            reached_pub.publish(Bool(data=out.reached_goal))
        reached = bool(record["reached_goal"]) and record["reached_goal"][-1][1]
        moved = sum(1 for _, a, b in record["cmd_vel"] if abs(a) + abs(b) > 1e-6)
        if phase == "drive" and cfg["mode"] == "script" and moved >= 5:
            phase, since = "corrupt", now
            event(phase)
        elif phase == "corrupt" and corrupt_sent >= 2 and now - since > 1.0:
            phase, since = "stale", now
            event(phase)
        elif phase == "stale" and now - since > float(cfg["stale_s"]):
            phase, since = "resume", now
            event(phase)
        elif phase in ("resume", "drive") and reached:
            phase, since = "arrived", now
            event(phase)
        elif phase == "arrived" and now - since > float(cfg["hold_s"]):
            if goal_pub is None:
                break
            goal_pub.publish(image_message(renderer.render(episode.start)))
            phase, since = "handover", now
            event(phase)
        elif phase == "handover" and not reached and now - since > float(cfg["hold_s"]):
            break
        tick += 1
        next_tick += TICK_S
        time.sleep(max(0.0, next_tick - time.monotonic()))
    event("end" if clock() < deadline else "timeout")
    record["final_distance_m"] = math.hypot(robot.x - episode.goal[0], robot.y - episode.goal[1])
    record["topics"] = dict(rospy.get_published_topics())
    Path(cfg["out"]).write_text(json.dumps(record))


if __name__ == "__main__":
    main(sys.argv[1])
