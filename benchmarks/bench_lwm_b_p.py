"""LWM-B-P training throughput: CroCo-v2 ViT-B/16 encoder + cross-view decoder goal prompting.

Samples/s of forward + backward + Adam on the `lwm-b-p` preset (paper sizes: width 384, H = 63,
6-layer predictor, 4-layer discriminator), batch 8, M = 16 candidate sequences per sample, one
goal per sample, random tensors (data loading excluded: see bench_loader.py). On a CUDA GPU it
runs at the paper's 224 px; without one it runs on the CPU at a small image size (default 32 px,
2×2 patches), which the table and a note say. Weights are random in the Base-decoder layout
unless --weights names an official CroCo_V2_ViTBase_*Decoder.pth (its decoder size is then used).

    .venv/bin/python benchmarks/bench_lwm_b_p.py [--device auto|cpu|cuda] [--image-size N]
        [--batch 8] [--m 16] [--steps 3] [--repeats 3] [--weights FILE] [--frozen]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from common import machine_line, median_rate

from lwmnav.config import from_dict, load_yaml, merge
from lwmnav.models.world_model import WorldModel
from lwmnav.train.wm import WMTrainRun

ROOT = Path(__file__).resolve().parents[1]
CPU_IMAGE_SIZE = 32  # 2×2 patches: a ViT-B + decoder step at 224 px takes minutes on a few cores


def lwm_b_p(image_size: int, batch: int, m: int, weights: str, frozen: bool) -> WMTrainRun:
    over = {
        "data": {"dataset": "-", "counterfactuals": m - 1, "goals_per_obs": 1},
        "model": {"encoder": {"image_size": image_size, "weights": weights, "frozen": frozen}},
        "train": {"out": "-", "batch_size": batch},
    }
    return from_dict(WMTrainRun, merge(load_yaml(ROOT / "configs" / "wm" / "lwm-b-p.yaml"), over))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    p.add_argument("--image-size", type=int, default=0, help="pixels (default: 224 on CUDA, 32 on the CPU)")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--m", type=int, default=16, help="candidate sequences per sample (1 + counterfactuals)")
    p.add_argument("--steps", type=int, default=3, help="training steps per timed repeat")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--weights", default="", help="official CroCo v2 ViT-B checkpoint (default: random weights)")
    p.add_argument("--frozen", action="store_true", help="freeze the encoder (the paper trains end to end)")
    args = p.parse_args()

    cuda = torch.cuda.is_available()
    if args.device == "cuda" and not cuda:
        raise SystemExit("--device cuda: no CUDA GPU is available")
    device = torch.device("cuda" if (args.device == "auto" and cuda) or args.device == "cuda" else "cpu")
    size = args.image_size or (224 if device.type == "cuda" else CPU_IMAGE_SIZE)
    run = lwm_b_p(size, args.batch, args.m, args.weights, args.frozen)

    torch.manual_seed(0)
    model = WorldModel(run.model, loss=run.loss).to(device).train()  # the training loss itself
    params = sum(q.numel() for q in model.parameters()) / 1e6
    trainable = sum(q.numel() for q in model.parameters() if q.requires_grad) / 1e6
    opt = torch.optim.Adam([q for q in model.parameters() if q.requires_grad], lr=run.train.lr)
    b, m, h = args.batch, args.m, run.model.horizon
    batch = {
        "obs": torch.randn(b, 3, size, size, device=device),
        "goal": torch.randn(b, 1, 3, size, size, device=device),
        "waypoints": torch.randn(b, m, h, 3, device=device),
        "mask": torch.ones(b, m, h, dtype=torch.bool, device=device),
        "goal_step": torch.randint(1, h + 1, (b, 1), device=device),
    }

    def step():
        loss, _ = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize()  # time the GPU's work, not the kernel launches

    rate = median_rate(step, args.steps, args.repeats, b)
    where = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"machine : {machine_line()}")
    print(f"device  : {where}")
    print(f"training: forward/backward/Adam on random tensors (no loader), fp32, median of {args.repeats} x {args.steps} steps")
    print()
    print("| preset | device | image | batch | M | H | decoder | encoder | params (M) | trainable (M) | train (samples/s) | step (ms) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    decoder = f"{model.cross_view.width}x{len(model.cross_view.dec_blocks)}"
    print(f"| lwm-b-p | {device.type} | {size} | {b} | {m} | {h} | {decoder} | {'frozen' if args.frozen else 'trained'} | "
          f"{params:.1f} | {trainable:.1f} | {rate:.2f} | {1000 * b / rate:.0f} |")
    if not cuda:
        print()
        print(f"note: no CUDA GPU was available; measured on the CPU at {size} px, not the paper's 224 px.")
    elif device.type == "cpu":
        print()
        print(f"note: a CUDA GPU is available but --device cpu was asked; measured on the CPU at {size} px.")


if __name__ == "__main__":
    main()
