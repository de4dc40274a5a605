"""Loader throughput vs a training step: is data loading the bottleneck?

Measures samples/s of the world-model sample loader alone (decode, crop/resize, normalise,
16 candidate sequences per sample) with 0, 1 and 2 workers, decoding every frame (a first
epoch, the frame cache off), then with every frame of half A in the in-memory frame cache
(``lwmnav.data.loader.frame_cache``, what later epochs see), and of a training step
(forward + backward + Adam) of a reference model on the same batch size. Prints a table with
the machine, the config, medians over repeats and the ratio loader / step (> 1: the loader
keeps up).

    .venv/bin/python benchmarks/bench_loader.py                 # synthetic dataset
    .venv/bin/python benchmarks/bench_loader.py --dataset DIR   # e.g. a `lwmnav sim generate` output
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
from common import machine_line, median_rate

from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import ImageConfig, frame_cache, load_image, loader_start_method
from lwmnav.data.samples import WorldModelSamples
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.train.trainer import EpochSampler


def loader_rate(samples, batch_size: int, workers: int, batches: int, repeats: int) -> float:
    # the loader the trainer builds
    loader = torch.utils.data.DataLoader(samples, batch_size=batch_size, sampler=EpochSampler(len(samples), 0, 0, 1), num_workers=workers,
                                         drop_last=True, multiprocessing_context=loader_start_method() if workers else None)
    it = iter(loader)
    next(it)  # worker start-up is not throughput
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(batches):
            try:
                next(it)
            except StopIteration:
                it = iter(loader)
                next(it)
        rates.append(batches * batch_size / (time.perf_counter() - t0))
    return statistics.median(rates)


def reference_model(image: int) -> torch.nn.Module:
    """A small ViT encoding observation and goal (the shape of the CPU world-model presets)."""
    from timm.models.vision_transformer import VisionTransformer

    return VisionTransformer(img_size=image, patch_size=8, embed_dim=192, depth=4, num_heads=3, num_classes=1, global_pool="avg")


def step_rate(image: int, batch_size: int, steps: int, repeats: int) -> float:
    torch.manual_seed(0)
    model = reference_model(image)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    obs = torch.randn(batch_size, 3, image, image)
    goal = torch.randn(batch_size, 3, image, image)

    def step():
        loss = (model(obs) - model(goal)).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return median_rate(step, steps, repeats, batch_size)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", type=Path, default=None, help="dataset folder (default: a synthetic one)")
    p.add_argument("--image", type=int, default=64, help="network input size (square)")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--batches", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--counterfactuals", type=int, default=15)
    args = p.parse_args()

    tmp = None
    if args.dataset is None:
        tmp = tempfile.TemporaryDirectory()
        args.dataset = write_synthetic_dataset(Path(tmp.name) / "synthetic", num_trajectories=24, length=120, image_size=(96, 96))
        source = "synthetic 24 traj x 120 frames, 96x96 JPEG"
    else:
        source = str(args.dataset)
    ds = NavDataset(args.dataset)
    image = ImageConfig(size=(args.image, args.image))
    samples = WorldModelSamples(ds.labeled("train_a"), image, horizon=63, counterfactuals=args.counterfactuals)
    rows = []
    budget, frame_cache.max_bytes = frame_cache.max_bytes, 0  # decode every frame, as a first epoch does
    for workers in (0, 1, 2):
        rows.append((f"loader, {workers} worker(s)", loader_rate(samples, args.batch_size, workers, args.batches, args.repeats)))
    frame_cache.max_bytes = budget
    for traj in ds.labeled("train_a"):
        for t in range(len(traj)):
            load_image(traj.image_path(t), image)
    cached = f"loader, 0 worker(s), {frame_cache.bytes / 2**20:.0f} MB cached"
    rows.append((cached, loader_rate(samples, args.batch_size, 0, args.batches, args.repeats)))
    step = step_rate(args.image, args.batch_size, max(3, args.batches // 4), args.repeats)

    print(f"machine : {machine_line()}")
    print(f"config  : dataset {source}; input {args.image}x{args.image}; batch {args.batch_size}; "
          f"1 obs + 1 goal image, {args.counterfactuals + 1} sequences x 63 waypoints per sample; "
          f"median of {args.repeats} x {args.batches} batches")
    print("step    : reference model = ViT patch 8, width 192, depth 4, obs+goal forward/backward/Adam")
    print()
    print(f"| {'what':<34} | {'samples/s':>10} | {'ratio vs step':>13} |")
    print(f"|{'-' * 36}|{'-' * 12}|{'-' * 15}|")
    for name, rate in rows:
        print(f"| {name:<34} | {rate:>10.1f} | {rate / step:>13.2f} |")
    print(f"| {'training step':<34} | {step:>10.1f} | {1.0:>13.2f} |")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
