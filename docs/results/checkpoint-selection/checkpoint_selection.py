"""Checkpoint selection by closed-loop SR (a lever of issue #21, docs/results/checkpoint-selection/README.md).

Retrains the demo's world model from its resolved config with `--train.snapshot-every 100`
(the same seed and config give the same weights: its step 1 300 equals the demo's model and
its step 1 000 the demo's `checkpoint.prev/`), then runs the planner with the bumper reflex
from several snapshots on validation worlds that no benchmark uses (held-out worlds 50–59,
100 episodes) and on the standard episodes (seed 0). Selection pays only if the snapshot that
wins on the validation worlds also wins on the benchmark.

    .venv/bin/python docs/results/checkpoint-selection/checkpoint_selection.py --demo runs/demo --out docs/results/checkpoint-selection/checkpoints

The step-1 000 rows on seed 1 and on worlds 10–49 (`checkpoints/step1000-*/`) came
before this script, from a copy of the demo's run folder holding `checkpoint.prev/`'s weights
(the step-1 000 snapshot, bit for bit):

    mkdir runs/scratch/wm-prev && cp runs/demo/wm/{candidates.safetensors,config.yaml,summary.json,tokenizer.safetensors,vocabulary.json,world_model.yaml} runs/scratch/wm-prev/
    cp runs/demo/wm/checkpoint.prev/model.safetensors runs/scratch/wm-prev/
    lwmnav eval nav --image-size 64 --max-steps 60 --episodes 100 --worlds 10 --seed 1 --maps 0 \
        --navigators "LWM planner (step 1000) + reflex=reflex:planner:runs/scratch/wm-prev" --out docs/results/checkpoint-selection/checkpoints/step1000-seed1
    lwmnav eval nav --image-size 64 --max-steps 60 --episodes 200 --worlds 40 --first-world 10 --seed 0 --maps 0 \
        --navigators "LWM planner (step 1000) + reflex=reflex:planner:runs/scratch/wm-prev" --out docs/results/checkpoint-selection/checkpoints/step1000-worlds10-49
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import torch
from safetensors.torch import load_file

from lwmnav.navigate.reflex import BumperReflex
from lwmnav.eval.benchmark import NavConfig, run_eval_nav
from lwmnav.navigate.learned import PlannerNavigator
from lwmnav.eval.wm_metrics import load_scorer
from lwmnav.io import atomic_write_json
from lwmnav.runs import RunDir
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig


def planners(run: RunDir, steps: list[int]) -> dict[str, BumperReflex]:
    snapshots = run.snapshots()
    missing = [s for s in steps if s not in snapshots]
    if missing:
        raise SystemExit(f"{run.path}: no snapshot of step(s) {missing}; it has {sorted(snapshots)}")
    navigators = {}
    for step in steps:
        model, _ = load_scorer(run.path, "float32")
        model.load_state_dict(load_file(str(snapshots[step])))
        navigators[f"step {step} + reflex"] = BumperReflex(PlannerNavigator(model, run.candidates(), "cpu", run.crop_aspect))
    return navigators


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--demo", default="runs/demo")
    ap.add_argument("--run", default="runs/contacts/wm-snapshots", help="the retrained world model with its snapshots")
    ap.add_argument("--steps", default="700,1000,1300")
    ap.add_argument("--out", default="runs/checkpoints")
    args = ap.parse_args()
    t0 = time.time()
    torch.set_num_threads(1)
    if not (Path(args.run) / "model.safetensors").is_file():
        subprocess.run([sys.executable, "-m", "lwmnav.cli", "train", "wm", "--config", f"{args.demo}/wm/config.yaml",
                        "--train.out", args.run, "--train.snapshot-every", "100"], check=True)
    run, steps = RunDir(args.run), [int(s) for s in args.steps.split(",")]
    sets = {"validation worlds 50–59": dict(first_world=50, seed=0), "standard, seed 0": dict(first_world=0, seed=0)}
    result = {"run": args.run, "steps": steps, "sets": {}}
    for name, where in sets.items():
        folder = Path(args.out) / ("validation" if where["first_world"] else "seed0")
        cfg = NavConfig(worlds=10, maps=0, out=str(folder), progress=True, **where, episodes=EpisodeConfig(count=100), success=SuccessConfig(max_steps=60), camera=CameraConfig(image_size=64))
        nav = run_eval_nav(cfg, planners(run, steps))
        result["sets"][name] = {n: nav["metrics"][n]["sr"] for n in nav["navigators"]}
    result["seconds"] = time.time() - t0
    atomic_write_json(Path(args.out) / "checkpoints.json", result)
    print(json.dumps(result, indent=1, ensure_ascii=False))


if __name__ == "__main__":
    main()
