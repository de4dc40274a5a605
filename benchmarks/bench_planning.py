"""Planning cost of the world models side by side: ms per plan of 64 candidates × H.

One observation and one goal image, the 64 candidate sequences, everything a plan needs
included (image encodings; DINO-WM's 16-step rollout of every candidate; NWM's diffusion
sampling of a frame per candidate and scored step, then the frame distance). Random weights:
the cost does not depend on training. The ratio column compares each planner with the first.

    .venv/bin/python benchmarks/bench_planning.py [--runs 20] [--nwm-runs 3]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from common import machine_line, plan_ms

from lwmnav.config import from_dict, load_yaml
from lwmnav.models.baselines.dino_wm import DinoWM, DinoWMConfig
from lwmnav.models.baselines.nwm import NWM, NWMConfig
from lwmnav.models.world_model import WorldModel, WorldModelConfig

ROOT = Path(__file__).resolve().parents[1]
PLANNERS = {
    "LWM tiny-p": ("tiny-p", WorldModelConfig, WorldModel),
    "LWM tiny": ("tiny", WorldModelConfig, WorldModel),
    "DINO-WM tiny": ("dino-wm-tiny", DinoWMConfig, DinoWM),
    "NWM-small": ("nwm-tiny", NWMConfig, NWM),
}


def build(preset: str, cfg_cls, model_cls):
    cfg = from_dict(cfg_cls, load_yaml(ROOT / "configs" / "wm" / f"{preset}.yaml")["model"])
    return model_cls(cfg).eval(), cfg


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=20, help="timed plans per planner")
    p.add_argument("--nwm-runs", type=int, default=3, help="timed plans for NWM (seconds each)")
    args = p.parse_args()
    torch.manual_seed(0)
    rows = []
    for name, (preset, cfg_cls, model_cls) in PLANNERS.items():
        model, cfg = build(preset, cfg_cls, model_cls)
        runs = args.nwm_runs if model_cls is NWM else args.runs
        params = sum(q.numel() for q in model.parameters()) / 1e6
        rows.append((name, preset, params, runs, plan_ms(model, cfg.horizon, int(model.image_size), runs)))
    print(f"machine : {machine_line()}")
    print("plan    : 1 observation + 1 goal, 64 candidates x H = 16, all encodings included, median of the runs")
    print()
    print("| planner | preset | params (M) | runs | ms per plan | ratio vs LWM tiny-p |")
    print("|---|---|---|---|---|---|")
    for name, preset, params, runs, ms in rows:
        print(f"| {name} | configs/wm/{preset}.yaml | {params:.2f} | {runs} | {ms:.1f} | {ms / rows[0][4]:.1f} |")


if __name__ == "__main__":
    main()
