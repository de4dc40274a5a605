"""The ROS navigator node's control step (issue #36): image message in → waypoints out, against
the bare navigator, in one run.

Rows, each on a camera image of ``--camera`` pixels from the simulator (a held-out world's
view, so that JPEG sizes are a real camera's, not noise's):

* ``OnnxNavigator.act`` (the baseline): the exported navigator on the RGB array;
* ``node step, sensor_msgs/Image bgr8``: what the node does for each camera message and
  control step, ROS aside: :func:`lwmnav.ros.convert.image_from_fields` on the message's
  bytes, :meth:`lwmnav.ros.core.NavigatorLoop.step` (the watchdog, the navigator, the
  ``/waypoint`` data) and the ``nav_msgs/Path`` poses;
* ``node step, CompressedImage JPEG``: the same with the JPEG decode of a compressed topic.

Each ``--model`` gets the three rows (the float32 export and its ``--quantize int8`` one, say).

The navigator's arrival rule is switched off for the timing (a STOP latches the node, which
then answers no more images; the rule itself is one comparison per step). The process is
pinned to one core with ``--threads`` 1 onnxruntime thread (the node's default).

    .venv/bin/python benchmarks/bench_ros_step.py --model lwm.onnx [--model lwm-int8.onnx] [--camera 640x480] [--runs 100]
"""

from __future__ import annotations

import argparse
import io
import os
import time

import numpy as np
from common import alternate_ms, machine_line
from PIL import Image

from lwmnav.navigate.onnx import OnnxNavigator
from lwmnav.ros.convert import image_from_compressed, image_from_fields, path_poses
from lwmnav.ros.core import NavigatorLoop
from lwmnav.sim import (
    EpisodeConfig,
    Renderer,
    generate_world,
    held_out_world_seed,
    sample_episode,
)


def camera_views(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A held-out world's start view and goal view at ``size`` (width, height)."""
    world = generate_world(held_out_world_seed(0))
    episode = sample_episode(world, 0, EpisodeConfig(min_m=1.5, max_m=3.0))
    renderer = Renderer(world, size)
    return renderer.render(episode.start), renderer.render(episode.goal)


def node_step(loop: NavigatorLoop, decode) -> None:
    """One camera message and one control step, on the loop's own clock at the node's 4 Hz (every step answers a fresh image)."""
    now = loop.camera.last + 0.25 if loop.camera.last is not None else 0.0
    loop.on_camera(decode, now)
    out = loop.step(now)
    assert out.acted and out.reason is None, out.reason
    path_poses(out.waypoints)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, action="append",
                   help="an ONNX file from `lwmnav export onnx` (repeat for more: each gets the three rows; the first's act is the baseline)")
    p.add_argument("--camera", default="640x480", help="camera image WIDTHxHEIGHT")
    p.add_argument("--runs", type=int, default=100, help="timed calls of each row")
    p.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads")
    p.add_argument("--core", type=int, default=0, help="the CPU core to pin the process to (-1: no pinning)")
    args = p.parse_args()
    if args.core >= 0:
        os.sched_setaffinity(0, {args.core})
    width, height = (int(v) for v in args.camera.lower().split("x"))
    view, goal = camera_views((width, height))
    bgr = np.ascontiguousarray(view[:, :, ::-1]).tobytes()
    buffer = io.BytesIO()
    Image.fromarray(view).save(buffer, format="JPEG", quality=90)
    jpeg = buffer.getvalue()

    rows, models = [], []
    for path in args.model:
        nav = OnnxNavigator(path, intra_op_threads=args.threads)
        nav.arrival = None  # see the module docstring: a STOP would latch the node
        nav.reset(goal)
        loop = NavigatorLoop(nav)
        loop.on_goal(goal)
        tag = f"{path} ({nav.precision})"
        models.append((path, nav.info))
        rows += [
            (f"OnnxNavigator.act, {tag}, {width}x{height} RGB array", lambda nav=nav: nav.act(view)),
            (f"node step, {tag}, sensor_msgs/Image bgr8 {width}x{height}",
             lambda loop=loop: node_step(loop, lambda: image_from_fields("bgr8", height, width, 3 * width, bgr))),
            (f"node step, {tag}, CompressedImage JPEG {width}x{height} ({len(jpeg) / 1024:.0f} KiB)",
             lambda loop=loop: node_step(loop, lambda: image_from_compressed("jpeg", jpeg))),
        ]
    t0 = time.perf_counter()
    times = alternate_ms([call for _, call in rows], args.runs)
    base = times[0]
    pinned = f"pinned to core {args.core}" if args.core >= 0 else "not pinned"
    print(f"machine : {machine_line()}, onnxruntime {__import__('onnxruntime').__version__}, {args.threads} intra-op thread(s), {pinned}")
    for path, info in models:
        candidates = "" if info.candidates is None else f", {len(info.candidates)} candidates x H {info.candidates.shape[1]}"
        print(f"model   : {path}: {info.kind} graph ({info.model}), image {info.image_size}{candidates}, {info.precision}")
    print(f"timing  : median of {args.runs} calls of each row in turn ({time.perf_counter() - t0:.0f} s)")
    print()
    print("| what | median (ms) | ratio vs the first OnnxNavigator.act |")
    print("|---|---|---|")
    for (name, _), ms in zip(rows, times):
        print(f"| {name} | {ms:.2f} | {ms / base:.2f}x |")


if __name__ == "__main__":
    main()
