"""Topological navigation's costs (issue #24): one full control step of the TopologicalNavigator
(windowed localisation + the LWM planner as local navigator) against the planner's step
alone, and a global re-localisation over a map of N nodes.

The map is built from a traversal of a held-out simulator world rendered at 64×64 (the
views a robot records), with nodes every metre; the world model is the tiny-p preset at
random init (timings do not depend on the weights) or a trained run (``--run``). Targets: a
full step ≤ 100 ms median on 2 cores, a global re-localisation over 500 nodes ≤ 1 s.

    .venv/bin/python benchmarks/bench_topomap.py [--run runs/demo/wm] [--nodes 500] [--threads N]

Takes about a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from common import machine_line

from lwmnav.actions import CandidateSet
from lwmnav.eval.benchmark import camera_image
from lwmnav.navigate.learned import PlannerNavigator
from lwmnav.sim import Renderer
from lwmnav.sim.explore import ExploreConfig, explore
from lwmnav.sim.layout import generate_world, held_out_world_seed
from lwmnav.sim.render import Camera
from lwmnav.topomap.build import TopoMapConfig, Traversal, build_map
from lwmnav.topomap.navigator import TopologicalNavigator, TopoNavConfig
from lwmnav.topomap.scoring import WorldModelPlaceScorer, node_image

STEP_TARGET_MS = 100.0
GLOBAL_TARGET_S = 1.0


def model_and_candidates(run: str | None):
    if run:
        from lwmnav.runs import RunDir
        from lwmnav.train.wm import load_world_model

        return load_world_model(run), RunDir(run).candidates().sequences, f"run {run}"
    from bench_nav_step import candidate_arcs, preset

    from lwmnav.models.world_model import WorldModel

    torch.manual_seed(0)
    cfg = preset("tiny-p").model
    return WorldModel(cfg).eval(), candidate_arcs(64, cfg.horizon), "tiny-p preset, random init"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", default=None, help="a trained world-model run (default: tiny-p at random init)")
    parser.add_argument("--nodes", type=int, default=500, help="map size for the global re-localisation")
    parser.add_argument("--steps", type=int, default=40, help="timed control steps")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    model, candidates, what = model_and_candidates(args.run)
    size = int(model.image_size)
    world = generate_world(held_out_world_seed(0))
    renderer = Renderer(world, 64, Camera())
    rng = np.random.default_rng(0)
    run = explore(world, rng, args.nodes * 1.0 + 5, config=ExploreConfig(bump_share=0.0, perturb_share=0.0))
    views = np.stack([camera_image(renderer.render(p), 95) for p in run.keyframes])
    scorer = WorldModelPlaceScorer(model, candidates)
    trav = Traversal("bench", np.stack([node_image(v, size, None) for v in views]), np.arange(len(views)), run.keyframes)
    t0 = time.perf_counter()
    topomap = build_map([trav], scorer, TopoMapConfig())
    build_s = time.perf_counter() - t0
    planner = PlannerNavigator(model, CandidateSet(candidates))
    nav = TopologicalNavigator(planner, scorer, TopoNavConfig(), topomap)
    goal = views[-1]
    nav.reset(goal)
    planner_alone = PlannerNavigator(model, CandidateSet(candidates))
    planner_alone.reset(goal)
    # Walk the traversal's own views: the windowed search follows, as on a robot driving the route.
    order = np.linspace(5, len(views) - 10, args.steps + 1).astype(int)
    nav.act(views[order[0]])  # the first step searches the whole map
    step_ms, planner_ms, window = [], [], []
    for k in order[1:]:
        a = time.perf_counter()
        nav.act(views[k])
        step_ms.append(1000 * (time.perf_counter() - a))
        window.append(nav.history[-1].searched)
        a = time.perf_counter()
        planner_alone.act(views[k])
        planner_ms.append(1000 * (time.perf_counter() - a))
    global_s = []
    for k in order[:5]:
        a = time.perf_counter()
        nav.localiser.locate(views[k])  # the whole map
        global_s.append(time.perf_counter() - a)
    step, alone, glob = statistics.median(step_ms), statistics.median(planner_ms), statistics.median(global_s)
    print(f"machine: {machine_line()}")
    print(f"model: {what}; map: {len(topomap)} nodes, {topomap.shortcut_count // 2} shortcut pairs, built in {build_s:.1f} s; "
          f"place scores on {scorer.candidates.shape[0]} candidates × {scorer.candidates.shape[1]} steps")
    print()
    print("| measure | median | target | ratio to target |")
    print("|---|---|---|---|")
    print(f"| LWM planner step alone (ms) | {alone:.1f} | – | – |")
    print(f"| topological step: windowed localisation ({statistics.median(window):.0f} nodes) + planner (ms) | {step:.1f} | "
          f"≤ {STEP_TARGET_MS:.0f} | {step / STEP_TARGET_MS:.2f} |")
    print(f"| global re-localisation over {len(topomap)} nodes (s) | {glob:.2f} | ≤ {GLOBAL_TARGET_S:.0f} | "
          f"{glob / GLOBAL_TARGET_S:.2f} |")
    print(f"\ntopological step / planner step: {step / alone:.2f}×")


if __name__ == "__main__":
    main()
