"""The ROS 1 nodes in closed loop through a real ROS master (issue #36, item 2).

A ``rosmaster`` on a free localhost port; the navigator and controller nodes started by
roslaunch from ``src/lwmnav/ros/launch/navigate.launch``; the simulator as the robot
(``tests/ros_bridge.py``: camera out, ``/cmd_vel`` in). The navigator is a tiny world model
this module trains and exports, with an arrival rule that says STOP after a fixed number of
answers, so that the run reaches the navigator's own STOP at a known point: the tiny model
does not navigate, this run checks the plumbing. An oracle run beside it (the bridge answers
its camera with the simulator's oracle, the controller node drives) shows that controller and
bridge bring the robot to the goal.

It needs the ROS environment of ``make ros-deps`` (Debian bookworm's ROS 1 and ``.venv-ros``;
``LWMNAV_ROS_PYTHON`` names another python that sees rospy and lwmnav) and is skipped, saying
so, without it. CI (``.ci/run``) installs it and sets ``LWMNAV_REQUIRE_ROS=1``, which turns the
skip into a failure.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
import xmlrpc.client
from pathlib import Path

import pytest
import yaml
from tiny import WM_FLAGS

from lwmnav.arrival import ArrivalRule, write_rule
from lwmnav.cli import main
from lwmnav.data.synthetic import write_synthetic_dataset

ROOT = Path(__file__).resolve().parents[1]
ROS_PYTHON = Path(os.environ.get("LWMNAV_ROS_PYTHON", ROOT / ".venv-ros" / "bin" / "python"))
LAUNCH = ROOT / "src" / "lwmnav" / "ros" / "launch" / "navigate.launch"
PARAMS = ROOT / "configs" / "ros" / "navigate.yaml"
#: the tiny navigator's STOP: after this many answers (its signal is always under the threshold)
STOP_AFTER = 14
CAMERA_TIMEOUT_S = 1.0
STALE_S = 2.5
HOLD_S = 1.0
#: a second navigator node reads the same camera as JPEG (sensor_msgs/CompressedImage)
COMPRESSED_CAMERA = "/sim/camera/image_raw/compressed"


#: what the ROS environment must import: rospy and roslaunch for the nodes, the simulator's
#: packages for the bridge (lwmnav.sim loads OpenGL only at its first render)
IMPORT_CHECK = """
import importlib.util
import rospy, roslaunch, rosmaster, onnxruntime, scipy, lwmnav.sim, lwmnav.ros.ros1
assert importlib.util.find_spec("miniworld"), "no module named miniworld"
"""


def ros_problem() -> str | None:
    if not ROS_PYTHON.is_file():
        return f"no ROS environment at {ROS_PYTHON}: run `make ros-deps` (Debian bookworm's ROS 1 packages and .venv-ros)"
    check = subprocess.run([str(ROS_PYTHON), "-c", IMPORT_CHECK], check=False, capture_output=True, text=True, timeout=60,
                           env=ros_env(0, Path("/tmp")))
    if check.returncode != 0:
        return f"{ROS_PYTHON} cannot import the ROS nodes' modules (run `make ros-deps`): {check.stderr.strip().splitlines()[-1]}"
    return None


def ros_env(port: int, home: Path) -> dict[str, str]:
    return {
        "PATH": f"{ROS_PYTHON.parent}:/usr/bin:/bin", "HOME": str(home), "ROS_HOME": str(home), "ROS_LOG_DIR": str(home / "log"),
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_HOSTNAME": "127.0.0.1", "PYTHONUNBUFFERED": "1",
        "ROS_PACKAGE_PATH": str(ROOT / "src" / "lwmnav" / "ros"), "PYTHONPATH": str(ROOT / "src"), "OMP_NUM_THREADS": "1",
    }


PROBLEM = ros_problem()
#: CI sets it (.ci/run): there a missing ROS environment is a failure, not a skip
REQUIRED = os.environ.get("LWMNAV_REQUIRE_ROS") == "1"
pytestmark = [pytest.mark.skipif(PROBLEM is not None and not REQUIRED, reason=PROBLEM or ""), pytest.mark.usefixtures("one_thread")]


def test_the_ros_environment_imports():
    assert PROBLEM is None, PROBLEM


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """Every process the test starts, each in its own process group, all ended at teardown."""

    def __init__(self, env: dict[str, str], logs: Path):
        self.env, self.logs, self.started = env, logs, []

    def start(self, name: str, *argv: str) -> subprocess.Popen:
        out = open(self.logs / f"{name}.log", "w")  # noqa: SIM115 -- closed with the process at teardown
        proc = subprocess.Popen([str(a) for a in argv], stdout=out, stderr=subprocess.STDOUT, env=self.env, cwd=ROOT,
                                start_new_session=True)
        self.started.append((proc, out))
        return proc

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text()

    def stop(self) -> None:
        for sig, wait in ((signal.SIGINT, 5.0), (signal.SIGKILL, 2.0)):
            for proc, _ in self.started:
                if proc.poll() is None:
                    os.killpg(proc.pid, sig)
            deadline = time.monotonic() + wait
            for proc, _ in self.started:
                try:
                    proc.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for _, out in self.started:
            out.close()


def wait_for_master(uri: str, proc: subprocess.Popen, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"rosmaster exited with {proc.returncode}")
        try:
            xmlrpc.client.ServerProxy(uri).getPid("/test")
            return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"rosmaster at {uri} did not answer in {timeout_s} s")


def train_tiny_navigator(root: Path) -> Path:
    """A tiny world model trained for a few steps on a synthetic dataset, exported with an
    arrival rule whose threshold every answer is under: STOP after STOP_AFTER answers."""
    data = write_synthetic_dataset(root / "ds", num_trajectories=8, length=30, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data)]) == 0
    wm = root / "wm"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(wm),
                 "--train.max-steps", "2", *WM_FLAGS]) == 0
    write_rule(wm, ArrivalRule("still_compatibility", 1e9, STOP_AFTER, {"why": "tests/test_ros.py: STOP after a fixed count"}))
    out = root / "tiny.onnx"
    assert main(["export", "onnx", "--run", str(wm), "--out", str(out), "--parity-samples", "2"]) == 0
    return out


@pytest.fixture(scope="module")
def closed_loop(one_thread, tmp_path_factory):
    """Both runs at once on one master: the learned navigator's (topics under /sim) and the
    oracle's (under /oracle). The model is trained while the master, the bridges and the
    oracle's run start (training takes one core, the ROS processes the other)."""
    home = tmp_path_factory.mktemp("ros-home")
    port = free_port()
    procs = Processes(ros_env(port, home), home)
    params = yaml.safe_load(PARAMS.read_text())
    params["navigate"].update(camera_topic="/sim/camera/image_raw", goal_topic="/sim/goal/image_raw",
                              camera_timeout_s=CAMERA_TIMEOUT_S)
    (home / "params.yaml").write_text(yaml.safe_dump(params))
    topics = {key: params["navigate"][key] for key in ("waypoint_topic", "path_topic", "reached_goal_topic", "camera_topic",
                                                        "goal_topic")}
    script = {"name": "sim_bridge", "mode": "script", "world_seed": 1_000_000, "min_m": 1.5, "max_m": 3.0,
              "cmd_vel_topic": params["controller"]["cmd_vel_topic"], **topics, "goal_file": str(home / "goal.png"),
              "stale_s": STALE_S, "hold_s": HOLD_S, "timeout_s": 60.0, "out": str(home / "script.json"),
              "compressed_topic": COMPRESSED_CAMERA, "record_waypoints": ["/compressed/waypoint"]}
    oracle = {"name": "oracle_bridge", "mode": "oracle", "world_seed": 1_000_001, "min_m": 1.5, "max_m": 3.0,
              "cmd_vel_topic": "/oracle/cmd_vel", "waypoint_topic": "/oracle/waypoint", "reached_goal_topic": "/oracle/reached_goal",
              "camera_topic": "/oracle/camera/image_raw", "hold_s": HOLD_S, "timeout_s": 60.0, "out": str(home / "oracle.json")}
    for cfg in (script, oracle):
        (home / f"{cfg['mode']}.config.json").write_text(json.dumps(cfg))
    t0 = time.monotonic()
    try:
        master = procs.start("rosmaster", "rosmaster", "--core", "-p", str(port))
        wait_for_master(f"http://127.0.0.1:{port}", master)
        # the bridge first: it writes the goal image the navigator node reads at start-up
        bridge = procs.start("script_bridge", ROS_PYTHON, ROOT / "tests" / "ros_bridge.py", home / "script.config.json")
        oracle_bridge = procs.start("oracle_bridge", ROS_PYTHON, ROOT / "tests" / "ros_bridge.py", home / "oracle.config.json")
        procs.start("oracle_controller", ROS_PYTHON.parent / "lwmnav-ros-controller", "__name:=oracle_controller",
                    "_waypoint_topic:=/oracle/waypoint", "_reached_goal_topic:=/oracle/reached_goal", "_cmd_vel_topic:=/oracle/cmd_vel")
        tiny_navigator = train_tiny_navigator(tmp_path_factory.mktemp("ros-model"))
        deadline = time.monotonic() + 20
        while not (home / "goal.png").is_file() and time.monotonic() < deadline and bridge.poll() is None:
            time.sleep(0.05)
        launch = procs.start("roslaunch", "roslaunch", LAUNCH, f"model:={tiny_navigator}", f"goal_image:={home / 'goal.png'}",
                             f"params:={home / 'params.yaml'}")
        procs.start("compressed_navigate", ROS_PYTHON.parent / "lwmnav-ros-navigate", "__name:=compressed_navigate",
                    f"_model:={tiny_navigator}", f"_goal_image:={home / 'goal.png'}", f"_camera_topic:={COMPRESSED_CAMERA}",
                    "_waypoint_topic:=/compressed/waypoint", "_path_topic:=/compressed/path",
                    "_reached_goal_topic:=/compressed/reached_goal")
        # nodes that fail at start-up: no model file, and a file that is not ONNX
        (home / "corrupt.onnx").write_bytes(b"\x08\x01garbage" * 100)
        missing = procs.start("missing_model", ROS_PYTHON.parent / "lwmnav-ros-navigate", "__name:=missing_model",
                              f"_model:={home / 'absent.onnx'}")
        corrupt = procs.start("corrupt_model", ROS_PYTHON.parent / "lwmnav-ros-navigate", "__name:=corrupt_model",
                              f"_model:={home / 'corrupt.onnx'}")
        for proc in (bridge, oracle_bridge, missing, corrupt):
            proc.wait(90)
        launch_alive = launch.poll() is None
        wall = time.monotonic() - t0
        runs = {name: json.loads((home / f"{name}.json").read_text()) for name in ("script", "oracle")}
    finally:
        procs.stop()
    yield {"runs": runs, "procs": procs, "launch_alive": launch_alive, "wall_s": wall, "topics": topics,
           "exit": {"missing": missing.returncode, "corrupt": corrupt.returncode}}


def event_time(run: dict, prefix: str) -> float:
    times = [t for t, name in run["events"] if name.startswith(prefix)]
    assert times, f"the bridge never reached {prefix!r}: events {run['events']}"
    return times[0]


def commands_between(run: dict, start: float, end: float) -> list[tuple[float, float]]:
    return [(v, w) for t, v, w in run["cmd_vel"] if start <= t <= end]


def test_topics_carry_the_message_types(closed_loop):
    run, topics = closed_loop["runs"]["script"], closed_loop["topics"]
    assert [name for _, name in run["events"]][-1] == "end", run["events"]
    want = {topics["camera_topic"]: "sensor_msgs/Image", topics["waypoint_topic"]: "std_msgs/Float32MultiArray",
            topics["path_topic"]: "nav_msgs/Path", topics["reached_goal_topic"]: "std_msgs/Bool", "/cmd_vel": "geometry_msgs/Twist",
            topics["goal_topic"]: "sensor_msgs/Image"}
    assert {name: run["topics"].get(name) for name in want} == want
    assert run["paths"] > 10 and all(len(data) == 4 for _, data in run["waypoints"])  # NoMaD's [x, y, cos yaw, sin yaw]
    # the learned navigator drove the robot before the test's phases began
    assert any(abs(v) + abs(w) > 1e-6 for v, w in commands_between(run, 0, event_time(run, "corrupt")))
    assert closed_loop["launch_alive"], closed_loop["procs"].log("roslaunch")
    assert closed_loop["wall_s"] < 45, closed_loop["wall_s"]  # training, both runs at once and the start-ups (the budget is a minute)


def test_a_compressed_camera_topic_is_read_as_jpeg(closed_loop):
    run = closed_loop["runs"]["script"]
    assert run["topics"][COMPRESSED_CAMERA] == "sensor_msgs/CompressedImage"
    answers = [data for data in run["extra_waypoints"]["/compressed/waypoint"] if data != [0.0, 0.0, 1.0, 0.0]]
    assert len(answers) >= 3, closed_loop["procs"].log("compressed_navigate")  # the navigator's own waypoints, not holds
    assert "(planner graph) at 4 Hz on /sim/camera/image_raw/compressed" in closed_loop["procs"].log("compressed_navigate")


def test_a_corrupt_image_is_logged_and_not_fatal(closed_loop):
    run, log = closed_loop["runs"]["script"], closed_loop["procs"].log("roslaunch")
    # each is logged as it arrives (the step after it holds only when no good image came in between)
    assert "navigate: camera image rejected: encoding '16UC1' is not supported" in log
    assert "navigate: camera image rejected: rgb8 image 64x64, step 192: data holds 6144 bytes, step x height = 12288" in log
    # the node went on: it answered the camera after the corrupt images and reached its STOP
    assert event_time(run, "arrived") > event_time(run, "stale")


def test_cmd_vel_goes_to_zero_on_a_stale_camera(closed_loop):
    run, log = closed_loop["runs"]["script"], closed_loop["procs"].log("roslaunch")
    stale = event_time(run, "stale")
    # the node holds CAMERA_TIMEOUT_S after the last image, the controller follows within its next ticks
    held = commands_between(run, stale + CAMERA_TIMEOUT_S + 0.5, stale + STALE_S)
    assert len(held) >= 5 and all(v == 0.0 and w == 0.0 for v, w in held), held
    assert "holding still: camera image stale: the last one is" in log


def test_cmd_vel_goes_to_zero_on_reached_goal_and_a_new_goal_restarts(closed_loop):
    run, log = closed_loop["runs"]["script"], closed_loop["procs"].log("roslaunch")
    flags = [flag for _, flag in run["reached_goal"]]
    assert flags[0] is False and True in flags and flags[-1] is False  # STOP, then the handover's new goal
    reached = next(t for t, flag in run["reached_goal"] if flag)
    after = commands_between(run, reached + 0.3, event_time(run, "handover"))
    assert len(after) >= 5 and all(v == 0.0 and w == 0.0 for v, w in after), after
    assert f"reached the goal (the navigator's STOP after {STOP_AFTER} answers)" in log
    assert "new goal image from /sim/goal/image_raw" in log


def test_the_oracle_loop_reaches_the_goal(closed_loop):
    run = closed_loop["runs"]["oracle"]
    assert [name for _, name in run["events"]][-1] == "end", run["events"]
    start = run["poses"][0][-1]
    assert start >= 1.0 and run["final_distance_m"] <= 0.6, (start, run["final_distance_m"])
    reached = next(t for t, flag in run["reached_goal"] if flag)
    assert all(v == 0.0 and w == 0.0 for v, w in commands_between(run, reached + 0.3, 1e9))


def test_a_missing_or_corrupt_model_ends_the_node_at_start_up_with_the_reason(closed_loop):
    procs = closed_loop["procs"]
    assert closed_loop["exit"] == {"missing": 1, "corrupt": 1}
    assert "navigate: cannot start:" in procs.log("missing_model") and "absent.onnx: no such ONNX file" in procs.log("missing_model")
    assert "corrupt.onnx: not a readable ONNX model" in procs.log("corrupt_model")


def test_the_launch_file_parses_with_its_parameters(closed_loop):
    script = (f"import roslaunch.config as c; cfg = c.load_config_default([({str(LAUNCH)!r}, ['model:=m.onnx'])], None); "
              "print(sorted((n.name, n.package, n.type) for n in cfg.nodes)); "
              "print(cfg.params['/navigate/model'].value, cfg.params['/controller/max_linear'].value)")
    done = subprocess.run([str(ROS_PYTHON), "-c", script], check=False, capture_output=True, text=True, timeout=60,
                          env=ros_env(0, Path("/tmp")))
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["[('controller', 'lwmnav', 'lwmnav_controller'), ('navigate', 'lwmnav', 'lwmnav_navigate')]",
                                           "m.onnx 0.5"]
