"""Where the goal is when the planner answers, and where the world model and its encoder put it
(issue #21, docs/results/goal-bearing/README.md).

The demo's LWM planner with the bumper reflex drives the standard episodes (seed 0); at every
control step the goal's true position in the robot frame (the simulator's, evaluation only)
is set beside the plan's goal pose (candidate i* at step j*) and the pose-pretrained
encoder's own estimate for the same two images. Reported per class of true distance, with the
goal inside the 90° view (within ±45° of the heading) and outside it: how often each class
occurs, the median position error, the correlation of the estimated bearing with the true
one, and how often the estimate puts the goal on the right side (goals > 10° off the heading).
Writes goal_bearing.json beside this script and prints the table.

    python docs/results/goal-bearing/goal_bearing.py [--demo runs/demo] [--episodes 100]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch

from lwmnav.eval.benchmark import EvalNavConfig, nav_episodes, run_episode
from lwmnav.navigate.specs import build_navigator
from lwmnav.navigate.learned import prepare_image
from lwmnav.io import atomic_write_json
from lwmnav.sim.render import Renderer
from lwmnav.models.registry import load_pose_pretrainer
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig

HERE = Path(__file__).parent
DISTANCES = ((0.0, 1.0), (1.0, 2.0), (2.0, 9.0))


class Recorder:
    """Wraps the planner's act: the true goal, the plan's goal pose and the encoder's, per step."""

    def __init__(self, planner, encoder, pose_fn):
        self.planner, self.encoder, self.pose_fn = planner, encoder, pose_fn
        self.rows: list[tuple[list[float], list[float], list[float]]] = []
        self.goal = None
        self.episode = None
        act, reset = planner.act, planner.reset

        def recording_reset(goal_image):
            self.goal = prepare_image(goal_image, encoder.image_size)[None]
            reset(goal_image)

        def recording_act(image):
            x, y, yaw = self.pose_fn()
            gx, gy = self.episode.goal[0] - x, self.episode.goal[1] - y
            c, s = math.cos(yaw), math.sin(yaw)
            waypoints = act(image)
            with torch.no_grad():
                estimate = encoder(prepare_image(image, encoder.image_size)[None], self.goal)[0, :2]
            self.rows.append(([c * gx + s * gy, -s * gx + c * gy], planner.last_plan.goal_pose[:2].tolist(), estimate.tolist()))
            return waypoints

        planner.reset, planner.act = recording_reset, recording_act


def summarise(true: np.ndarray, estimate: np.ndarray) -> dict:
    bearing = np.degrees(np.arctan2(true[:, 1], true[:, 0]))
    guess = np.degrees(np.arctan2(estimate[:, 1], estimate[:, 0]))
    dist = np.hypot(true[:, 0], true[:, 1])
    error = np.hypot(*(true - estimate).T)
    out = {}
    for view, inside in (("in_view", np.abs(bearing) < 45), ("out_of_view", np.abs(bearing) >= 45)):
        for lo, hi in DISTANCES:
            m = inside & (dist >= lo) & (dist < hi)
            side = m & (np.abs(bearing) > 10)
            out[f"{view} {lo:g}-{hi:g} m"] = {
                "steps": int(m.sum()),
                "median_pe_m": float(np.median(error[m])) if m.any() else None,
                "bearing_correlation": float(np.corrcoef(bearing[m], guess[m])[0, 1]) if m.sum() > 2 else None,
                "right_side": float(np.mean(np.sign(guess[side]) == np.sign(bearing[side]))) if side.any() else None,
            }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demo", default="runs/demo")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", default=str(HERE / "goal_bearing.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.perf_counter()
    _, nav = build_navigator(f"reflex:planner:{args.demo}/wm")
    encoder = load_pose_pretrainer(f"{args.demo}/encoder")
    cfg = EvalNavConfig(worlds=10, maps=0, episodes=EpisodeConfig(count=args.episodes, seed=0), camera=CameraConfig(image_size=64), success=SuccessConfig(max_steps=60))
    pose = {}
    recorder = Recorder(nav.navigator, encoder, lambda: pose["fn"]())
    bind = nav.bind

    def recording_bind(world, episode, pose_fn):
        pose["fn"], recorder.episode = pose_fn, episode
        bind(world, episode, pose_fn)

    nav.bind = recording_bind
    successes = 0
    for k, (world, episode) in enumerate(nav_episodes(cfg)):
        successes += run_episode(nav, world, episode, cfg, Renderer(world, cfg.camera.image_size, cfg.camera.camera), "planner", k).success
    true, plan, enc = (np.array([row[i] for row in recorder.rows]) for i in range(3))
    bearing = np.degrees(np.arctan2(true[:, 1], true[:, 0]))
    result = {
        "command": f"python docs/results/goal-bearing/goal_bearing.py --demo {args.demo} --episodes {args.episodes}",
        "episodes": args.episodes, "planner_successes": int(successes), "steps": len(true),
        "goal_out_of_view_share": float(np.mean(np.abs(bearing) >= 45)),
        "world_model": summarise(true, plan), "encoder": summarise(true, enc),
        "seconds": time.perf_counter() - start,
    }
    atomic_write_json(Path(args.out), result)
    print(f"{successes}/{args.episodes} successes, {len(true)} control steps, goal out of the 90° view at "
          f"{100 * result['goal_out_of_view_share']:.0f} % of them ({result['seconds']:.0f} s)")
    print("| goal | steps | world model: median PE (m) / bearing corr. / right side | encoder: the same |")
    print("|---|---|---|---|")
    for key, wm in result["world_model"].items():
        e = result["encoder"][key]
        fmt = lambda m: " / ".join("—" if v is None else f"{v:.2f}" for v in (m["median_pe_m"], m["bearing_correlation"], m["right_side"]))
        print(f"| {key} | {wm['steps']} | {fmt(wm)} | {fmt(e)} |")


if __name__ == "__main__":
    main()
