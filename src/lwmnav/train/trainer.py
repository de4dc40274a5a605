"""The one training loop every model shares (world models, policies, baselines).

Setup (seed, distributed, data, model, optimiser), then the loop (step, log, checkpoint),
nothing hidden in callbacks. Started with ``torchrun --nproc_per_node N`` it runs DDP (gloo
on CPU, nccl on GPUs); started plainly it runs one process. Checkpoints hold the model
(safetensors), optimiser, schedule and sampler position, so ``resume`` continues at the same
step, learning rate and batch.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Literal

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from lwmnav.config import ConfigError, field, save_config
from lwmnav.data.loader import loader_start_method
from lwmnav.io import atomic_directory, atomic_path

CHECKPOINT_DIR = "checkpoint"
MODEL_FILE = "model.safetensors"


@dataclass
class TrainConfig:
    """Optimisation and bookkeeping, shared by every `lwmnav train …`."""

    out: str = field("", help="run folder: checkpoints, TensorBoard logs, config, artefacts")
    epochs: int = field(10, help="passes over the training samples")
    max_steps: int = field(0, help="stop after this many optimiser steps (0: run all epochs)")
    max_minutes: float = field(0.0, help="stop (with a checkpoint) after this much wall time (0: no limit)")
    batch_size: int = field(16, help="samples per optimiser step, over all processes")
    lr: float = field(3e-4, help="peak learning rate")
    min_lr_ratio: float = field(0.05, help="final learning rate as a fraction of the peak (cosine decay)")
    warmup_fraction: float = field(0.1, help="fraction of the steps with linear warm-up (paper: 5 of 50 epochs)")
    optimizer: Literal["adam", "adamw"] = field("adamw", help="optimiser")
    weight_decay: float = field(0.01, help="decoupled weight decay (adamw)")
    grad_clip: float = field(1.0, help="clip the gradient norm to this (0: off)")
    workers: int = field(2, help="data loader worker processes per training process")
    amp: bool = field(True, help="bf16 autocast on GPU (ignored on CPU, where it is slower)")
    seed: int = field(0, help="seed of initialisation, sample order and sample randomness")
    log_every: int = field(10, help="steps between TensorBoard scalars")
    eval_every: int = field(0, help="steps between evaluations, when the run has one (0: only at the end)")
    checkpoint_every: int = field(500, help="steps between checkpoints (one is always written at the end)")
    resume: bool = field(False, help="continue from the run folder's checkpoint")

    def __post_init__(self) -> None:
        if self.epochs < 1 and self.max_steps < 1:
            raise ConfigError(f"`epochs` or `max_steps` must be ≥ 1. Got {self.epochs}, {self.max_steps}")
        if self.batch_size < 1:
            raise ConfigError(f"`batch_size` must be ≥ 1. Got {self.batch_size}")
        if self.lr <= 0:
            raise ConfigError(f"`lr` must be > 0. Got {self.lr}")
        if not 0 <= self.warmup_fraction < 1:
            raise ConfigError(f"`warmup_fraction` must be in [0, 1). Got {self.warmup_fraction}")


def check_run_paths(dataset: str, out: str) -> None:
    """What every `lwmnav train …` run needs named: its dataset (``data.dataset``) and run folder (``train.out``)."""
    if not dataset:
        raise ConfigError("`data.dataset` must name a dataset folder. Got ''")
    if not out:
        raise ConfigError("`train.out` must name a run folder. Got ''")


# ---------------------------------------------------------------------------------------
# Distributed setup


@dataclass
class Distributed:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed() -> Distributed:
    """One process, or DDP when launched by torchrun (WORLD_SIZE > 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return Distributed(device=torch.device("cuda" if torch.cuda.is_available() else "cpu"))
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if torch.cuda.is_available():
        torch.cuda.set_device(local_rank)
        device = torch.device("cuda", local_rank)
        backend = "nccl"
    else:
        device, backend = torch.device("cpu"), "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    return Distributed(rank, world, local_rank, device)


class EpochSampler(torch.utils.data.Sampler):
    """A fixed-seed permutation per epoch, sharded over ranks, startable mid-epoch.

    It yields ``(epoch, index)`` so the dataset draws its per-item randomness from the
    epoch even inside persistent loader workers.
    """

    def __init__(self, size: int, seed: int, rank: int, world: int, shuffle: bool = True):
        self.size, self.seed, self.rank, self.world, self.shuffle = size, seed, rank, world, shuffle
        self.per_rank = size // world
        if self.per_rank == 0:
            raise ValueError(f"{size} samples cannot be shared by {world} processes")
        self.epoch, self.offset = 0, 0

    def set_position(self, epoch: int, offset: int) -> None:
        self.epoch, self.offset = epoch, offset

    def __len__(self) -> int:
        return self.per_rank - self.offset

    def __iter__(self) -> Iterator[tuple[int, int]]:
        order = np.random.default_rng([self.seed, self.epoch]).permutation(self.size) if self.shuffle else np.arange(self.size)
        mine = order[self.rank : self.per_rank * self.world : self.world]
        for i in mine[self.offset :]:
            yield (self.epoch, int(i))


# ---------------------------------------------------------------------------------------
# The loop


def lr_factor(step: int, total: int, warmup: int, min_ratio: float) -> float:
    if warmup and step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


LossFn = Callable[[nn.Module, dict[str, torch.Tensor]], tuple[torch.Tensor, dict[str, float]]]


def _to(batch: Any, device: torch.device) -> Any:
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, dict):
        return {k: _to(v, device) for k, v in batch.items()}
    return batch


def load_trained(run_dir: str | Path, config_file: str, config_cls: type, model_cls: type, what: str, device: str = "cpu") -> nn.Module:
    """A trained model from its run folder: ``config_file`` (the model's dataclass) + safetensors weights."""
    from lwmnav.config import from_dict, load_yaml

    cfg_path = Path(run_dir) / config_file
    if not cfg_path.is_file():
        raise FileNotFoundError(f"{cfg_path}: not {what} run folder (no {config_file})")
    model = model_cls(from_dict(config_cls, load_yaml(cfg_path)))
    load_weights(model, Path(run_dir) / MODEL_FILE)
    return model.to(device).eval()


def run_crop_aspect(run_dir: str | Path) -> float | None:
    """The centre-crop aspect a run trained with (``data.crop_aspect`` of its config.yaml), or None."""
    from lwmnav.config import load_yaml

    path = Path(run_dir) / "config.yaml"
    data = load_yaml(path).get("data", {}) if path.is_file() else {}
    crop = data.get("crop_aspect") if isinstance(data, dict) else None
    return float(crop) if crop else None


def save_weights(model: nn.Module, path: Path) -> None:
    from safetensors.torch import save_file

    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(Path(path)) as tmp:
        save_file(state, str(tmp))


def load_weights(model: nn.Module, path: Path) -> None:
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no model weights")
    missing, unexpected = model.load_state_dict(load_file(str(path)), strict=False)
    if missing or unexpected:
        raise ValueError(f"{path}: weights do not match the model: missing {missing[:5]}, unexpected {unexpected[:5]}")


def train(
    cfg: TrainConfig,
    model: nn.Module,
    dataset: torch.utils.data.Dataset,
    loss_fn: LossFn,
    run_config: Any = None,
    progress_desc: str = "train",
    evaluate: Callable[[nn.Module], dict[str, float]] | None = None,
) -> dict[str, Any]:
    """Train ``model`` on ``dataset`` with ``loss_fn``; returns a summary (also in ``summary.json``).

    ``evaluate(model)`` (main process only) runs every ``eval_every`` steps and at the end;
    its numbers go to TensorBoard under ``eval/`` and to the summary's ``eval`` history.
    """
    from tqdm import tqdm

    ddp = setup_distributed()
    out = Path(cfg.out)
    torch.manual_seed(cfg.seed)
    model = model.to(ddp.device)
    if ddp.main:
        out.mkdir(parents=True, exist_ok=True)
        if run_config is not None:
            save_config(run_config, out / "config.yaml")

    per_rank_batch = cfg.batch_size // ddp.world
    if per_rank_batch * ddp.world != cfg.batch_size:
        raise ConfigError(f"`batch_size` ({cfg.batch_size}) must be divisible by the number of processes ({ddp.world})")
    sampler = EpochSampler(len(dataset), cfg.seed, ddp.rank, ddp.world)
    steps_per_epoch = sampler.per_rank // per_rank_batch
    if steps_per_epoch == 0:
        raise ConfigError(f"{len(dataset)} samples make no full batch of {cfg.batch_size}")
    total = cfg.max_steps if cfg.max_steps else cfg.epochs * steps_per_epoch
    warmup = int(cfg.warmup_fraction * total)

    params = [p for p in model.parameters() if p.requires_grad]
    if cfg.optimizer == "adamw":
        opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    else:
        opt = torch.optim.Adam(params, lr=cfg.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, total, warmup, cfg.min_lr_ratio))

    step = 0
    ckpt = out / CHECKPOINT_DIR
    if cfg.resume:
        if not (ckpt / "state.json").is_file():
            raise FileNotFoundError(f"{ckpt}: no checkpoint to resume from")
        load_weights(model, ckpt / MODEL_FILE)
        saved = torch.load(ckpt / "optimizer.pt", map_location=ddp.device, weights_only=True)
        opt.load_state_dict(saved["optimizer"])
        sched.load_state_dict(saved["scheduler"])
        step = json.loads((ckpt / "state.json").read_text())["step"]

    wrapped = model
    if ddp.world > 1:
        wrapped = nn.parallel.DistributedDataParallel(model, device_ids=[ddp.local_rank] if ddp.device.type == "cuda" else None)

    writer = None
    if ddp.main:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out / "tb"))

    def checkpoint() -> None:
        if not ddp.main:
            return
        with atomic_directory(ckpt) as tmp:
            save_weights(model, tmp / MODEL_FILE)
            torch.save({"optimizer": opt.state_dict(), "scheduler": sched.state_dict()}, tmp / "optimizer.pt")
            (tmp / "state.json").write_text(json.dumps({"step": step, "total_steps": total, "lr": sched.get_last_lr()[0]}))

    eval_history: list[dict[str, float]] = []
    if cfg.resume and (out / "eval_history.json").is_file():
        eval_history = [e for e in json.loads((out / "eval_history.json").read_text()) if e["step"] <= step]

    def run_evaluation() -> None:
        if evaluate is None or not ddp.main or (eval_history and eval_history[-1]["step"] == step):
            return
        model.eval()
        result = {"step": step, **evaluate(model)}
        model.train()
        eval_history.append(result)
        for k, v in result.items():
            if k != "step" and writer is not None:
                writer.add_scalar(f"eval/{k}", v, step)
        with atomic_path(out / "eval_history.json") as tmp:
            tmp.write_text(json.dumps(eval_history, indent=2))

    use_amp = cfg.amp and ddp.device.type == "cuda"
    if step == 0:
        run_evaluation()  # the starting point, for curves that begin where training began
    start, losses = time.perf_counter(), []
    interval: list[dict[str, float]] = []
    stopped_early = False
    bar = tqdm(total=total, initial=step, desc=progress_desc, unit="step", disable=not ddp.main, dynamic_ncols=True)
    model.train()
    while step < total and not stopped_early:
        epoch, offset = divmod(step, steps_per_epoch)
        sampler.set_position(epoch, offset * per_rank_batch)
        loader = torch.utils.data.DataLoader(
            dataset,
            batch_size=per_rank_batch,
            sampler=sampler,
            num_workers=cfg.workers,
            drop_last=True,
            persistent_workers=False,
            multiprocessing_context=loader_start_method() if cfg.workers else None,
        )
        for batch in loader:
            batch = _to(batch, ddp.device)
            with torch.autocast(ddp.device.type, dtype=torch.bfloat16, enabled=use_amp):
                loss, metrics = loss_fn(wrapped, batch)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip) if cfg.grad_clip else None
            opt.step()
            sched.step()
            step += 1
            losses.append(loss.item())
            bar.update(1)
            bar.set_postfix(loss=f"{losses[-1]:.4f}", lr=f"{sched.get_last_lr()[0]:.2e}", **{k: f"{v:.3g}" for k, v in metrics.items()})
            # TensorBoard gets the mean over the steps since the last log: one batch is noisy.
            interval.append({"loss": losses[-1], **({"grad_norm": float(grad_norm)} if grad_norm is not None else {}), **metrics})
            if writer is not None and step % cfg.log_every == 0:
                writer.add_scalar("train/lr", sched.get_last_lr()[0], step)
                for k in interval[-1]:
                    writer.add_scalar(f"train/{k}", float(np.mean([m[k] for m in interval if k in m])), step)
            if step % cfg.log_every == 0:
                interval = []
            if cfg.eval_every and step % cfg.eval_every == 0:
                run_evaluation()
            if step % cfg.checkpoint_every == 0:
                checkpoint()
            out_of_time = cfg.max_minutes and time.perf_counter() - start > 60 * cfg.max_minutes
            if ddp.world > 1 and cfg.max_minutes:
                flag = torch.tensor(float(bool(out_of_time)), device=ddp.device)
                dist.all_reduce(flag, op=dist.ReduceOp.MAX)  # every rank stops at the same step
                out_of_time = bool(flag.item())
            if step >= total or out_of_time:
                stopped_early = bool(out_of_time) and step < total
                break
    bar.close()
    checkpoint()
    seconds = time.perf_counter() - start
    run_evaluation()
    summary = {
        "steps": step,
        "total_steps": total,
        "stopped_early": stopped_early,
        "seconds": seconds,
        "samples_per_second": (len(losses) * cfg.batch_size / seconds) if seconds else 0.0,
        "final_loss": float(np.mean(losses[-20:])) if losses else None,
        "processes": ddp.world,
    }
    if eval_history:
        summary["eval"] = eval_history
    if ddp.main:
        save_weights(model, out / MODEL_FILE)
        with atomic_path(out / "summary.json") as tmp:
            tmp.write_text(json.dumps(summary, indent=2))
    if writer is not None:
        writer.close()
    if ddp.world > 1:
        dist.barrier()
    return summary
