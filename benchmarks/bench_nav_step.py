"""One closed-loop control step of the LWM planner: render → encode observation and goal →
score 64 candidates × H → waypoints, for the CPU world-model presets.

A PlannerNavigator (random init: the timing does not depend on the weights) drives a
closed-loop episode in a held-out world with `lwmnav eval nav`'s runner; every control step's
`act` time is what the runner records (image preparation, both image encodings, the 64 × H
candidate scores, the best plan). The render column re-renders the view at each step's pose
(64×64, JPEG round trip, as the runner does). Target: step ≤ 250 ms, a 4 Hz robot loop.

    .venv/bin/python benchmarks/bench_nav_step.py [--presets tiny-p tiny] [--steps 60] [--threads N]

Takes well under a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import io
import os
import tempfile
import time
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import torch
from common import machine_line
from PIL import Image

from lwmnav.config import from_dict, load_yaml, merge
from lwmnav.eval.benchmark import NavConfig, nav_episodes, run_episode
from lwmnav.navigate.learned import PlannerNavigator
from lwmnav.models.world_model import WorldModel
from lwmnav.sim import Renderer
from lwmnav.train.wm import WMTrainRun
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig

ROOT = Path(__file__).resolve().parents[1]
TARGET_MS = 250.0
CANDIDATES = 64


def preset(name: str) -> WMTrainRun:
    return from_dict(WMTrainRun, merge(load_yaml(ROOT / "configs" / "wm" / f"{name}.yaml"), {"data": {"dataset": "-"}, "train": {"out": "-"}}))


def gl_renderer() -> str:
    from pyglet.gl import gl_info

    return f"{gl_info.get_renderer()}"


def candidate_arcs(count: int, horizon: int, spacing: float = 0.2) -> np.ndarray:
    """``count`` constant-curvature arcs, 0.2 m a step (what a fitted set looks like)."""
    s = spacing * np.arange(1, horizon + 1)
    seqs = np.zeros((count, horizon, 3))
    for i, kappa in enumerate(np.linspace(-1.5, 1.5, count)):
        theta = kappa * s
        x, y = (s, 0 * s) if abs(kappa) < 1e-9 else (np.sin(theta) / kappa, (1 - np.cos(theta)) / kappa)
        seqs[i] = np.stack([x, y, theta], axis=1)
    return seqs


def render_ms(renderer: Renderer, poses: list, quality: int) -> list[float]:
    times = []
    for pose in poses:
        t0 = time.perf_counter()
        view = renderer.render(pose)
        buf = io.BytesIO()
        Image.fromarray(view).save(buf, format="JPEG", quality=quality)
        np.array(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))
        times.append(1000 * (time.perf_counter() - t0))
    return times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--presets", nargs="+", default=["tiny-p", "tiny"])
    p.add_argument("--steps", type=int, default=60, help="control steps timed per preset")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as scratch:
        # A long episode in a held-out world (no success radius to stop it early).
        cfg = NavConfig(worlds=1, maps=0, progress=False, out=scratch, episodes=EpisodeConfig(count=1, min_m=8.0, max_m=15.0), camera=CameraConfig(image_size=64), success=SuccessConfig(max_steps=args.steps, reach_radius_m=1e-3))
        world, episode = nav_episodes(cfg)[0]
        renderer = Renderer(world, cfg.camera.image_size, cfg.camera.camera)
        rows = []
        for name in args.presets:
            run = preset(name)
            model = WorldModel(run.model).eval()
            nav = PlannerNavigator(model, candidate_arcs(CANDIDATES, run.model.horizon))
            nav.reset(episode.goal_image)
            for _ in range(3):  # warm-up
                nav.act(episode.goal_image)
            with redirect_stdout(io.StringIO()):
                record = run_episode(nav, world, episode, cfg, renderer, name)
            act = np.asarray(record.act_ms)
            render = np.asarray(render_ms(renderer, record.path[:-1], cfg.camera.jpeg_quality))
            total = act + render
            params = sum(q.numel() for q in model.parameters()) / 1e6
            rows.append((name, run, params, len(act), render, act, total))
    print(f"machine : {machine_line()}, GL {gl_renderer()}, load average {os.getloadavg()[0]:.2f} at the end")
    print(f"step    : render 64x64 view (+JPEG) -> PlannerNavigator.act: both encodings + {CANDIDATES} candidates x H scored "
          f"-> waypoints; closed loop in held-out world {world.seed}, random init")
    print(f"target  : <= {TARGET_MS:.0f} ms per control step (4 Hz loop)")
    print()
    print("| preset | prompting | image | H | params (M) | steps | render ms (median) | act ms (median) | act ms (p90) | "
          "step ms (median) | step ms (p90) | ≤ 250 ms (median / p90) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, run, params, n, render, act, total in rows:
        p90 = float(np.percentile(total, 90))
        print(f"| {name} | {run.model.goal_prompting} | {run.model.encoder.image_size} | {run.model.horizon} | {params:.2f} | {n} | "
              f"{np.median(render):.1f} | {np.median(act):.1f} | {np.percentile(act, 90):.1f} | "
              f"{np.median(total):.1f} | {p90:.1f} | {'yes' if np.median(total) <= TARGET_MS else 'no'} / "
              f"{'yes' if p90 <= TARGET_MS else 'no'} |")


if __name__ == "__main__":
    main()
