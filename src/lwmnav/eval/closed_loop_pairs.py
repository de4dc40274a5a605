"""`lwmnav data closed-loop`: closed-loop pose pairs (:mod:`lwmnav.data.closed_loop`) from the
rollouts of ``eval nav`` in training worlds.

Each record's path is the pose after every control step; the navigator read the view at each of
them. This renders that view again (the same world, renderer and JPEG camera as the benchmark:
the same bytes) and the episode's goal image, and writes each state within ``max_goal_m`` of
the goal as a pair with the goal's true pose in the state's robot frame. Rollouts in the
benchmark's held-out worlds are refused: what a model trains on never comes from them.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lwmnav.actions import to_robot_frame
from lwmnav.config import ConfigError, field, from_dict, to_dict
from lwmnav.data.closed_loop import KIND, PAIRS_FILE
from lwmnav.data.trajectory import encode_jpeg
from lwmnav.eval.benchmark import EvalNavConfig, read_nav_json
from lwmnav.io import atomic_directory, atomic_write_json
from lwmnav.progress import progress_bar
from lwmnav.sim.layout import generate_world
from lwmnav.sim.render import Renderer


@dataclass
class ClosedLoopPairsConfig:
    nav: str = field("", help="nav.json (or nav.json.gz) of `eval nav` rollouts in training worlds (--held-out false)")
    out: str = field("", help="folder to write (pairs.json, states/, goals/); replaced only once complete")
    navigator: str = field("", help="the row whose rollouts give the states (default: the file's only row)")
    every: int = field(1, help="every this-many-th visited state of a rollout")
    max_goal_m: float = field(3.5, help="keep states within this distance (m) of the goal: the dataset's pairs reach ~3.2 m (16 keyframes)")
    progress: bool = field(True, help="show a progress bar")

    def __post_init__(self) -> None:
        if not self.nav or not self.out:
            raise ConfigError("`nav` and `out` must be given (--nav NAV_JSON --out FOLDER)")
        if self.every < 1:
            raise ConfigError(f"`every` must be ≥ 1. Got {self.every}")
        if self.max_goal_m <= 0:
            raise ConfigError(f"`max_goal_m` must be > 0. Got {self.max_goal_m}")


def rollouts_config(result: dict[str, Any], path: str) -> EvalNavConfig:
    """The benchmark config the rollouts ran under (its worlds, camera), refusing held-out worlds."""
    saved = result.get("config")
    if not isinstance(saved, dict):
        raise ConfigError(f"{path}: no `config`; pairs are made from the nav.json `eval nav` writes")
    cfg = from_dict(EvalNavConfig, saved)
    if cfg.held_out:
        raise ConfigError(f"{path}: these rollouts ran in the benchmark's held-out worlds; closed-loop pairs come from training "
                          "worlds only (eval nav --held-out false), so no model trains on the worlds it is scored in")
    return cfg


def write_closed_loop_pairs(cfg: ClosedLoopPairsConfig) -> dict[str, Any]:
    started = time.perf_counter()
    result = read_nav_json(cfg.nav)
    nav_cfg = rollouts_config(result, cfg.nav)
    rows = list(result.get("navigators") or [])
    navigator = cfg.navigator or (rows[0] if len(rows) == 1 else "")
    if navigator not in rows:
        raise ConfigError(f"{cfg.nav}: `navigator` must name one of its rows {rows}. Got {cfg.navigator!r}")
    records = [r for r in result["records"] if r["navigator"] == navigator]
    by_world: dict[int, list[dict]] = defaultdict(list)
    for r in records:
        by_world[int(r["world_seed"])].append(r)
    quality = nav_cfg.camera.jpeg_quality or 95
    pairs: list[dict[str, Any]] = []
    bar = progress_bar(total=len(records), desc="closed-loop pairs", unit="rollout", disable=not cfg.progress)
    with atomic_directory(Path(cfg.out)) as tmp:
        (tmp / "states").mkdir()
        (tmp / "goals").mkdir()
        for seed in sorted(by_world):
            renderer = Renderer(generate_world(seed, nav_cfg.world), nav_cfg.camera.image_size, nav_cfg.camera.camera)
            for r in by_world[seed]:
                goal = np.asarray(r["goal"], dtype=np.float64)
                path = np.asarray(r["path"], dtype=np.float64)[:: cfg.every]
                local = np.stack([to_robot_frame(p[:2], float(p[2]), goal[None, :2], goal[None, 2:3])[0] for p in path])
                keep = np.flatnonzero(np.hypot(local[:, 0], local[:, 1]) <= cfg.max_goal_m)
                if len(keep):
                    goal_file = f"goals/{int(r['episode']):04d}.jpg"
                    (tmp / goal_file).write_bytes(encode_jpeg(renderer.render(goal), quality))
                for s in keep:
                    state_file = f"states/{len(pairs):06d}.jpg"
                    (tmp / state_file).write_bytes(encode_jpeg(renderer.render(path[s]), quality))
                    pairs.append({"image": state_file, "goal": goal_file, "pose": [round(float(v), 5) for v in local[s]],
                                  "distance_m": round(float(np.hypot(*local[s, :2])), 4), "world_seed": seed,
                                  "episode": int(r["episode"]), "step": int(s * cfg.every)})
                bar.update(1)
        bar.close()
        if not pairs:
            raise ConfigError(f"{cfg.nav}: no visited state of row {navigator!r} came within max_goal_m {cfg.max_goal_m:g} m of its goal")
        summary = {"kind": KIND, "source": str(cfg.nav), "navigator": navigator, "config": to_dict(cfg),
                   "worlds": sorted(by_world), "rollouts": len(records), "pairs": pairs}
        atomic_write_json(tmp / PAIRS_FILE, summary)
    seconds = time.perf_counter() - started
    distances = np.array([p["distance_m"] for p in pairs])
    print(f"{cfg.out}: {len(pairs)} closed-loop pairs from {len(records)} rollouts of {navigator!r} in training worlds "
          f"{sorted(by_world)} (goal within {cfg.max_goal_m:g} m; median {np.median(distances):.2f} m) in {seconds:.0f} s")
    return {"pairs": len(pairs), "rollouts": len(records), "seconds": seconds, "out": cfg.out}


__all__ = ["ClosedLoopPairsConfig", "rollouts_config", "write_closed_loop_pairs"]
