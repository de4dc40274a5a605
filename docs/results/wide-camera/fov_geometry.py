"""How often the goal is in view, for a 90°, 120° and 150° camera (issue #21's wide
field-of-view lever, measured by geometry alone: no model is run).

The goal is *in view* from a pose when nothing stands on the line to it (walls, landmark
footprints) and its bearing lies within half the camera's horizontal field of view. Two
readings on the standard benchmark's episodes:
- along each episode's shortest path, facing along it (every 0.2 m, as a path follower);
- with ``--nav-json`` (a ``nav.json`` or ``nav.json.gz``), at every pose a navigator of a saved
  closed-loop run reached (the pose after each control step): how often a real navigator, once off its line, still has
  the goal it could see in view.

    .venv/bin/python docs/results/wide-camera/fov_geometry.py --nav-json docs/results/policies-closed-loop/demo-m30/nav/nav.json.gz \
        --out docs/results/wide-camera/fov_geometry.json
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from lwmnav.eval.benchmark import NavConfig, nav_episodes, read_nav_json
from lwmnav.io import atomic_write_json
from lwmnav.sim.episodes import arc_length, points_along
from lwmnav.sim.episodes import EpisodeConfig


def in_view(world, x: float, y: float, yaw: float, goal: np.ndarray, half_fov: float) -> bool:
    bearing = math.atan2(goal[1] - y, goal[0] - x) - yaw
    bearing = math.remainder(bearing, 2 * math.pi)
    return abs(bearing) <= half_fov and world.line_of_sight((x, y), goal[:2])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--worlds", type=int, default=10)
    ap.add_argument("--first-world", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fovs", default="90,120,150", help="horizontal fields of view (deg), comma-separated")
    ap.add_argument("--nav-json", default="", help="a saved eval nav run whose navigators' poses are read")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    started = time.perf_counter()
    cfg = NavConfig(worlds=args.worlds, first_world=args.first_world, out="/tmp/unused", episodes=EpisodeConfig(count=args.episodes, seed=args.seed))
    episodes = nav_episodes(cfg, render_goals=False)
    fovs = [float(f) for f in args.fovs.split(",")]
    rows = {}
    for fov in fovs:
        half = math.radians(fov) / 2
        at_start, along = [], []
        for world, ep in episodes:
            at_start.append(in_view(world, *ep.start, ep.goal, half))
            path = np.vstack([ep.start[:2], ep.shortest_path[1:-1], ep.goal[:2]])
            length = float(arc_length(path)[-1])
            s = np.arange(0.0, max(length - 0.5, 0.0), 0.2)  # up to the success radius
            points = points_along(path, s)
            ahead = points_along(path, np.minimum(s + 0.5, length))
            seen = [in_view(world, px, py, math.atan2(ay - py, ax - px), ep.goal, half)
                    for (px, py), (ax, ay) in zip(points, ahead)]
            along.append(float(np.mean(seen)) if seen else 1.0)
        rows[f"{fov:g}"] = {"goal_in_view_at_start": float(np.mean(at_start)), "goal_in_view_along_path": float(np.mean(along))}
    sight = float(np.mean([w.line_of_sight(e.start[:2], e.goal[:2]) for w, e in episodes]))
    result = {"episodes": len(episodes), "worlds": args.worlds, "first_world": args.first_world, "seed": args.seed,
              "goal_in_line_of_sight_at_start": sight, "by_fov_deg": rows}
    if args.nav_json:
        result["closed_loop"] = closed_loop_views(args.nav_json, fovs)
    result["seconds"] = time.perf_counter() - started
    print(f"{len(episodes)} episodes; goal in line of sight at the start (any heading): {100 * sight:.0f} %")
    print("| horizontal FOV | goal in view at the start | goal in view along the shortest path |")
    print("|---|---|---|")
    for fov, r in rows.items():
        print(f"| {fov}° | {100 * r['goal_in_view_at_start']:.0f} % | {100 * r['goal_in_view_along_path']:.0f} % |")
    for name, r in result.get("closed_loop", {}).items():
        print(f"{name}: {r['poses']} poses, goal in line of sight from {100 * r['goal_in_sight']:.0f} %; of those, in view: "
              + ", ".join(f"{fov}° {100 * v:.0f} %" for fov, v in r["in_view_given_sight"].items()))
    if args.out:
        atomic_write_json(args.out, result)


def closed_loop_views(nav_json: str, fovs: list[float]) -> dict:
    """Per navigator of a saved run: the share of its poses with the goal in line of sight,
    and of those the share with the goal within each field of view."""
    from lwmnav.sim.layout import generate_world

    run = read_nav_json(nav_json)
    worlds = {}
    out = {}
    for name in run["navigators"]:
        sight, view = 0, {f"{fov:g}": 0 for fov in fovs}
        poses = 0
        for r in run["records"]:
            if r["navigator"] != name:
                continue
            world = worlds.setdefault(r["world_seed"], generate_world(r["world_seed"]))
            goal = np.asarray(r["goal"])
            for x, y, yaw in r["path"]:
                poses += 1
                if not world.line_of_sight((x, y), goal[:2]):
                    continue
                sight += 1
                for fov in fovs:
                    view[f"{fov:g}"] += in_view(world, x, y, yaw, goal, math.radians(fov) / 2)
        out[name] = {"poses": poses, "goal_in_sight": sight / max(poses, 1),
                     "in_view_given_sight": {k: v / max(sight, 1) for k, v in view.items()}}
    return out


if __name__ == "__main__":
    main()
