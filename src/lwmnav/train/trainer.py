"""The one training loop every model shares (world models, policies, baselines).

Setup (seed, distributed, data, model, optimiser), then the loop (step, log, checkpoint),
nothing hidden in callbacks. Started with ``torchrun --nproc_per_node N`` it runs DDP (gloo
on CPU, nccl on GPUs); started plainly it runs one process. Checkpoints hold the model
(safetensors), optimiser, schedule and sampler position, so ``resume`` continues at the same
step, learning rate and batch.

A run folder belongs to one run: training refuses a folder that holds one unless told to
continue it (``resume``, with the settings it started with) or to replace it
(``overwrite``). The last two checkpoints are kept (``checkpoint/``, ``checkpoint.prev/``),
so a checkpoint that does not load falls back to the one before. Any exception in the loop
writes a checkpoint before it propagates; unreadable frames are skipped up to a budget.

Over 600 lines because the loop and what it keeps consistent (run-folder ownership, the
ranks' agreement on stopping, the bad-frame budget) are read together; ``train`` itself is
about 200 lines, setup first and the loop after. The checkpoint files are
``lwmnav.train.checkpoints``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Literal, Protocol

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from lwmnav.config import ConfigError, field, load_yaml, save_config, to_dict
from lwmnav.data.loader import UnreadableFrameError, loader_start_method
from lwmnav.errors import LwmnavError
from lwmnav.io import atomic_path
from lwmnav.machine import head_commit
from lwmnav.models.registry import CheckpointError, save_weights  # noqa: F401 - CheckpointError: the trainer's API too
from lwmnav.train.checkpoints import (  # noqa: F401 - read_checkpoint and CheckpointWriteError: the trainer's API too
    CheckpointWriteError, Sitting, earlier_sittings_of, first_line, read_checkpoint, restore_checkpoint, write_checkpoint,
)
from lwmnav.train.run_folder import RunFolderError, run_lock, terminate_as_interrupt
from lwmnav.progress import progress_bar, warn
from lwmnav.runs import MODEL_FILE, OPTIMIZER_FILE, STATE_FILE, TRAINER_FILES, RunDir
# Settings a resumed run may change: they decide when to stop, log, save and evaluate, and how
# data is loaded, never what a step computes. Anything else differs from the run being resumed.
RESUMABLE_CHANGES = (
    "train.out", "train.max_minutes", "train.workers", "train.log_every", "train.eval_every", "train.checkpoint_every",
    "train.snapshot_every", "train.resume", "train.overwrite", "train.bad_frame_budget",
)
# The trainer's clock; tests replace it to reach a wall-time limit without waiting.
clock = time.perf_counter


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
    checkpoint_every: int = field(500, help="steps between checkpoints (the last two are kept; one is always written at the end)")
    snapshot_every: int = field(0, help="also keep the weights every this many steps, in snapshots/step-N.safetensors, for "
                                "choosing among them afterwards (docs/results/checkpoint-selection/checkpoint_selection.py does it by closed-loop SR; 0: none)")
    resume: bool = field(False, help="continue the run in `out` from its checkpoint; only max_minutes, workers, log_every, "
                         "eval_every, checkpoint_every, snapshot_every and bad_frame_budget may differ from the run's config.yaml")
    overwrite: bool = field(False, help="replace the run in `out` (its checkpoints, model, summary, logs) with a new one")
    bad_frame_budget: int = field(10, help="unreadable frames to skip (each with a warning) before training stops")

    def __post_init__(self) -> None:
        if self.epochs < 1 and self.max_steps < 1:
            raise ConfigError(f"`epochs` or `max_steps` must be ≥ 1. Got {self.epochs}, {self.max_steps}")
        if self.batch_size < 1:
            raise ConfigError(f"`batch_size` must be ≥ 1. Got {self.batch_size}")
        if self.lr <= 0:
            raise ConfigError(f"`lr` must be > 0. Got {self.lr}")
        if not 0 <= self.warmup_fraction < 1:
            raise ConfigError(f"`warmup_fraction` must be in [0, 1). Got {self.warmup_fraction}")
        for name in ("log_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"`train.{name}` must be ≥ 1 (steps). Got {getattr(self, name)}")
        for name in ("eval_every", "snapshot_every", "workers", "bad_frame_budget", "max_steps", "max_minutes"):
            if getattr(self, name) < 0:
                raise ConfigError(f"`train.{name}` must be ≥ 0. Got {getattr(self, name)}")
        if self.resume and self.overwrite:
            raise ConfigError("`train.resume` continues the run in `train.out` and `train.overwrite` replaces it: give one, not both")


def check_run_paths(dataset: str, out: str) -> None:
    """What every `lwmnav train …` run needs named: its dataset (``data.dataset``) and run folder (``train.out``)."""
    if not dataset:
        raise ConfigError("`data.dataset` must name a dataset folder. Got ''")
    if not out:
        raise ConfigError("`train.out` must name a run folder. Got ''")


# ---------------------------------------------------------------------------------------
# The run folder


def _flat(mapping: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def changed_settings(saved_config: Path, run_config: Any) -> list[str]:
    """``field: old → new`` for each setting of ``run_config`` that differs from the run's
    config.yaml and that resume cannot honour (see :data:`RESUMABLE_CHANGES`)."""
    if not saved_config.is_file():
        return []
    old = _flat(load_yaml(saved_config))
    new = _flat(to_dict(run_config))
    # A field absent from an older run's config.yaml did not exist when it started: not a change.
    return [f"{key}: {old[key]!r} → {new[key]!r}" for key in new
            if key in old and key not in RESUMABLE_CHANGES and old[key] != new[key]]


def check_run_dir(cfg: TrainConfig, run_config: Any = None) -> None:
    """Refuse to start a run that would replace one in ``cfg.out``, or to resume one with settings
    it did not start with. Training calls it; a command that writes into the run folder before
    training (model configs, action artefacts) calls it first."""
    out = RunDir(cfg.out)
    found = out.run_files()
    if found and not (cfg.resume or cfg.overwrite):
        raise RunFolderError(f"{out.path}: holds a run ({', '.join(found)}); pass --train.resume to continue it "
                             "or --train.overwrite to replace it")
    if cfg.resume and run_config is not None:
        changed = changed_settings(out.config_file, run_config)
        if changed:
            raise RunFolderError(f"{out.path}: --train.resume cannot honour changed settings: {'; '.join(changed)} "
                                 "(a resumed run may change only max_minutes, workers, log_every, eval_every, checkpoint_every, snapshot_every, "
                                 "bad_frame_budget; pass --train.overwrite to start a new run instead)")


def _clear_run(out: Path) -> None:
    removed = [name for name in TRAINER_FILES if (out / name).exists()]
    for name in removed:
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    if removed:
        print(f"{out}: overwriting the run there (removed {', '.join(removed)})", flush=True)
    stale = [p.name for p in RunDir(out).eval_files()]
    if stale:
        warn(f"{out}: kept {', '.join(stale)}, which evaluated the replaced model")


# ---------------------------------------------------------------------------------------
# Unreadable frames

BAD_FRAMES_KEY = "bad_frames"


class BadFrameSkipper(torch.utils.data.Dataset):
    """``dataset`` with items whose frames do not decode replaced by other items.

    The replacement is drawn from (seed, epoch, index, attempt), so a resumed run skips the same
    way as an uninterrupted one. Each item (a dict) reports the files it skipped under
    :data:`BAD_FRAMES_KEY`, which the training loop counts against the budget; a loader worker
    stops by itself once it has skipped more than the budget.
    """

    def __init__(self, dataset: torch.utils.data.Dataset, seed: int, budget: int):
        self.dataset, self.seed, self.budget = dataset, seed, budget
        self.skipped = 0  # in this process (a loader worker holds its own count)

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, key: tuple[int, int]) -> Any:
        epoch, index = key
        skipped: list[str] = []
        attempt, current = 0, key
        while True:
            try:
                item = self.dataset[current]
                break
            except UnreadableFrameError as exc:
                self.skipped += 1
                skipped.append(str(exc.path))
                if self.skipped > self.budget:
                    raise BadFrameBudgetError(bad_frame_budget_message(exc.path, self.budget)) from None
                warn(f"{exc.path}: unreadable frame, skipped (sample {index} of epoch {epoch} replaced)")
                attempt += 1
                draw = np.random.default_rng([self.seed, epoch, index, attempt]).integers(len(self))
                current = (epoch, int(draw))
        if isinstance(item, dict):
            item[BAD_FRAMES_KEY] = "\n".join(skipped)
        return item


class BadFrameBudgetError(LwmnavError):
    """More frames failed to decode than ``train.bad_frame_budget`` allows."""


def bad_frame_budget_message(path: Any, budget: int) -> str:
    return (f"{path}: unreadable frame, past the budget of {budget} skipped frames (--train.bad-frame-budget); "
            "`lwmnav data check` lists the dataset's unreadable frames")


def _project_error_from_worker(exc: BaseException) -> BaseException | None:
    """A project error raised in a loader worker arrives with the worker's traceback as its
    message; the error as raised (its last line), or None for anything else."""
    if not isinstance(exc, LwmnavError) or "Original Traceback" not in str(exc):
        return None
    last = str(exc).strip().splitlines()[-1]
    prefix = f"{type(exc).__name__}: "
    message = last.split(prefix, 1)[1] if prefix in last else last
    return type(exc)(message)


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
            raise ConfigError(f"{size} training samples cannot be shared by {world} processes")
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


class Objective(Protocol):
    """What the trainer trains against: ``loss(batch) → (loss, logged numbers)``. Every model
    family is one (its ``loss`` method, weighted by the loss config it was built with), so the
    trainer never knows which model it trains; GRPO is an objective of its own around the policy
    (:class:`lwmnav.train.grpo.GRPOObjective`)."""

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]: ...


class _LossOf(nn.Module):
    """The objective's loss as a module's forward, so that under DDP the forward runs through
    DistributedDataParallel (whose backward all-reduces the gradients) while the objective
    calls the plain model."""

    def __init__(self, model: nn.Module, objective: Objective):
        super().__init__()
        self.model = model  # registered: DDP syncs exactly these parameters
        self.objective = [objective]  # a list, so a model that is its own objective is not registered twice

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        return self.objective[0].loss(batch)


def _to(batch: Any, device: torch.device) -> Any:
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, dict):
        return {k: _to(v, device) for k, v in batch.items()}
    return batch


#: a model's (config dataclass, nn.Module class)


def train(
    cfg: TrainConfig,
    model: nn.Module,
    dataset: torch.utils.data.Dataset,
    run_config: Any = None,
    progress_desc: str = "train",
    evaluate: Callable[[nn.Module], dict[str, float]] | None = None,
    objective: Objective | None = None,
) -> dict[str, Any]:
    """Train ``model`` on ``dataset`` against ``objective.loss(batch)`` (the model's own
    :meth:`loss` when None); returns a summary (also in ``summary.json``). ``model``'s weights
    are what the run saves.

    ``evaluate(model)`` (main process only) runs every ``eval_every`` steps and at the end;
    its numbers go to TensorBoard under ``eval/`` and to the summary's ``eval`` history.
    """
    ddp = setup_distributed()
    with terminate_as_interrupt(), run_lock(Path(cfg.out), enabled=ddp.main):
        return _train(ddp, cfg, model, dataset, objective or model, run_config, progress_desc, evaluate)


def _train(ddp, cfg: TrainConfig, model: nn.Module, dataset: torch.utils.data.Dataset, objective: Objective, run_config: Any,
           progress_desc: str, evaluate: Callable[[nn.Module], dict[str, float]] | None) -> dict[str, Any]:
    out = Path(cfg.out)
    run_dir = RunDir(out)
    commit = head_commit() if ddp.main else ""  # the commit this process started on, as the demo records it
    _prepare_run_folder(ddp, cfg, run_config)
    torch.manual_seed(cfg.seed)
    model = model.to(ddp.device)
    per_rank_batch, sampler, steps_per_epoch, total, warmup = _schedule(ddp, cfg, len(dataset))
    params, opt, sched = _optimiser(cfg, model, total, warmup)

    step, bad_frames = 0, 0
    newest_unloadable = False
    earlier_sittings: list[dict[str, Any]] = []
    if cfg.resume:
        state, newest_unloadable = restore_checkpoint(out, model, opt, sched, ddp.device)
        step, bad_frames = int(state["step"]), int(state.get("bad_frames", 0))
        earlier_sittings = earlier_sittings_of(state)
    sitting = Sitting(first_step=step, commit=commit, processes=ddp.world)

    if not callable(getattr(objective, "loss", None)):
        raise TypeError(f"{type(objective).__name__} has no loss(batch) method: the trainer trains a model family's "
                        "loss or an objective's (design.md §2)")
    loss_of: nn.Module = _LossOf(model, objective)
    if ddp.world > 1:
        loss_of = nn.parallel.DistributedDataParallel(loss_of, device_ids=[ddp.local_rank] if ddp.device.type == "cuda" else None)
    writer = _summary_writer(run_dir) if ddp.main else None
    saved_step = step if cfg.resume else -1

    def checkpoint() -> None:
        nonlocal saved_step, newest_unloadable
        if ddp.main and saved_step != step:
            state = {"step": step, "total_steps": total, "lr": sched.get_last_lr()[0], "bad_frames": bad_frames,
                     "sittings": [*earlier_sittings, sitting.record(step, clock() - start)]}
            write_checkpoint(out, lambda folder: _write_state(folder, model, opt, sched, state), discard_newest=newest_unloadable)
            saved_step, newest_unloadable = step, False

    evaluations = _Evaluations(run_dir, evaluate if ddp.main else None, writer, step if cfg.resume else None)
    eval_history = evaluations.history

    def run_evaluation() -> None:
        evaluations.run(model, step)

    if cfg.max_minutes and ddp.main:
        warn(f"train.max_minutes {cfg.max_minutes:g} may end this run before its {total}-step schedule does "
             f"(warm-up to the peak lr {cfg.lr:g} over {warmup} steps, then cosine decay to {cfg.min_lr_ratio:g}x the peak at step "
             f"{total}); the end of the run says where it stopped")
    use_amp = cfg.amp and ddp.device.type == "cuda"
    if step == 0:
        run_evaluation()  # the starting point, for curves that begin where training began
    start, losses = clock(), []
    interval: list[dict[str, float]] = []
    stopped_early = False
    data = BadFrameSkipper(dataset, cfg.seed, cfg.bad_frame_budget)
    bar = progress_bar(total=total, initial=step, desc=progress_desc, unit="step", disable=not ddp.main)
    model.train()
    # The model, optimiser and step agree between steps; an exception in the middle of an
    # update (after opt.step, before step += 1) leaves nothing a checkpoint could record.
    consistent = True
    try:
        while step < total and not stopped_early:
            epoch, offset = divmod(step, steps_per_epoch)
            sampler.set_position(epoch, offset * per_rank_batch)
            loader = torch.utils.data.DataLoader(
                data, batch_size=per_rank_batch, sampler=sampler, num_workers=cfg.workers, drop_last=True, persistent_workers=False,
                multiprocessing_context=loader_start_method() if cfg.workers else None)
            for batch in loader:
                bad_frames = _count_bad_frames(batch, bad_frames, cfg.bad_frame_budget, writer, step)
                batch = _to(batch, ddp.device)
                with torch.autocast(ddp.device.type, dtype=torch.bfloat16, enabled=use_amp):
                    loss, metrics = loss_of(batch)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip) if cfg.grad_clip else None
                consistent = False
                opt.step()
                sched.step()
                step += 1
                consistent = True
                losses.append(loss.item())
                bar.set_postfix(loss=f"{losses[-1]:.4f}", lr=f"{sched.get_last_lr()[0]:.2e}", **{k: f"{v:.3g}" for k, v in metrics.items()})
                bar.update(1)
                interval.append({"loss": losses[-1], **({"grad_norm": float(grad_norm)} if grad_norm is not None else {}), **metrics})
                if step % cfg.log_every == 0:
                    _log_interval(writer, interval, step, sched.get_last_lr()[0])
                    interval = []
                if cfg.eval_every and step % cfg.eval_every == 0:
                    run_evaluation()
                if step % cfg.checkpoint_every == 0:
                    checkpoint()
                if cfg.snapshot_every and step % cfg.snapshot_every == 0 and ddp.main:
                    run_dir.snapshot_file(step).parent.mkdir(parents=True, exist_ok=True)
                    save_weights(model, run_dir.snapshot_file(step))
                out_of_time = _out_of_time(ddp, cfg, clock() - start)
                if step >= total or out_of_time:
                    stopped_early = bool(out_of_time) and step < total
                    break
    except BaseException as exc:
        bar.close()
        if consistent:
            try:
                checkpoint()  # the steps since the last checkpoint are not lost
            except Exception as save_error:  # noqa: BLE001 - the original error matters more
                warn(f"{run_dir.checkpoint_dir}: could not write a checkpoint after the error ({first_line(save_error)})")
        clean = _project_error_from_worker(exc)
        if clean is not None:
            raise clean from None
        raise
    bar.close()
    checkpoint()
    seconds = clock() - start
    run_evaluation()
    lr = sched.get_last_lr()[0]
    if stopped_early and ddp.main:
        where = "still inside the warm-up" if step < warmup else "before the cosine decay ended"
        warn(f"stopped at the train.max_minutes limit ({cfg.max_minutes:g} min) at step {step} of {total} "
             f"({100 * step / total:.0f} %), learning rate {lr:.3g} ({lr / cfg.lr:.2f}x the peak), {where}")
    summary = {
        "steps": step, "total_steps": total, "stopped_early": stopped_early, "seconds": seconds,
        "samples_per_second": (len(losses) * cfg.batch_size / seconds) if seconds else 0.0,
        "final_loss": float(np.mean(losses[-20:])) if losses else None, "final_lr": lr, "processes": ddp.world, "bad_frames": bad_frames,
        "commit": commit, "torch_threads": torch.get_num_threads(),
        "sittings": [*earlier_sittings, sitting.record(step, seconds)],
        **({"eval": eval_history} if eval_history else {}),
    }
    _finish(ddp, model, run_dir, summary, writer)
    return summary


def _summary_writer(run_dir: RunDir):
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(run_dir.tensorboard_dir))


def _write_state(folder: Path, model: nn.Module, opt, sched, state: dict[str, Any]) -> None:
    """One checkpoint's files: the weights, the optimiser and scheduler, the step's state."""
    save_weights(model, folder / MODEL_FILE)
    torch.save({"optimizer": opt.state_dict(), "scheduler": sched.state_dict()}, folder / OPTIMIZER_FILE)
    (folder / STATE_FILE).write_text(json.dumps(state))


class _Evaluations:
    """The ``evaluate(model)`` history of a run (``eval_history.json``, TensorBoard ``eval/``):
    once per step at most, on the main rank; a resumed run keeps the entries up to its step."""

    def __init__(self, run_dir: RunDir, evaluate: Callable[[nn.Module], dict[str, float]] | None, writer, resumed_step: int | None):
        self.run_dir, self.evaluate, self.writer = run_dir, evaluate, writer
        self.history: list[dict[str, float]] = []
        if resumed_step is not None and run_dir.eval_history_file.is_file():
            self.history = [e for e in json.loads(run_dir.eval_history_file.read_text()) if e["step"] <= resumed_step]

    def run(self, model: nn.Module, step: int) -> None:
        if self.evaluate is None or (self.history and self.history[-1]["step"] == step):
            return
        model.eval()
        result = {"step": step, **self.evaluate(model)}
        model.train()
        self.history.append(result)
        for k, v in result.items():
            if k != "step" and self.writer is not None:
                self.writer.add_scalar(f"eval/{k}", v, step)
        with atomic_path(self.run_dir.eval_history_file) as tmp:
            tmp.write_text(json.dumps(self.history, indent=2))


def _prepare_run_folder(ddp, cfg: TrainConfig, run_config: Any) -> None:
    """Check the run folder, clear it for an overwrite, write the run's config (main rank)."""
    out, run_dir = Path(cfg.out), RunDir(cfg.out)
    check_run_dir(cfg, run_config)
    if ddp.main:
        out.mkdir(parents=True, exist_ok=True)
        if cfg.overwrite:
            _clear_run(out)
        if run_config is not None:
            save_config(run_config, run_dir.config_file)
    if ddp.world > 1:
        dist.barrier()  # no rank looks at the folder before the main one has cleared it


def _schedule(ddp, cfg: TrainConfig, samples: int) -> tuple[int, "EpochSampler", int, int, int]:
    """(per-rank batch, sampler, steps per epoch, total steps, warm-up steps)."""
    per_rank_batch = cfg.batch_size // ddp.world
    if per_rank_batch * ddp.world != cfg.batch_size:
        raise ConfigError(f"`batch_size` ({cfg.batch_size}) must be divisible by the number of processes ({ddp.world})")
    sampler = EpochSampler(samples, cfg.seed, ddp.rank, ddp.world)
    steps_per_epoch = sampler.per_rank // per_rank_batch
    if steps_per_epoch == 0:
        raise ConfigError(f"{samples} samples make no full batch of {cfg.batch_size}")
    total = cfg.max_steps if cfg.max_steps else cfg.epochs * steps_per_epoch
    return per_rank_batch, sampler, steps_per_epoch, total, int(cfg.warmup_fraction * total)


def _optimiser(cfg: TrainConfig, model: nn.Module, total: int, warmup: int):
    """(trainable parameters, Adam or AdamW, the warm-up + cosine schedule)."""
    params = [p for p in model.parameters() if p.requires_grad]
    if cfg.optimizer == "adamw":
        opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    else:
        opt = torch.optim.Adam(params, lr=cfg.lr)
    return params, opt, torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, total, warmup, cfg.min_lr_ratio))


def _count_bad_frames(batch: Any, bad_frames: int, budget: int, writer, step: int) -> int:
    """The running count of skipped unreadable frames after this batch; past the budget, BadFrameBudgetError."""
    if not (isinstance(batch, dict) and BAD_FRAMES_KEY in batch):
        return bad_frames
    skipped = [p for report in batch.pop(BAD_FRAMES_KEY) for p in report.split("\n") if p]
    bad_frames += len(skipped)
    if skipped and writer is not None:
        writer.add_scalar("train/bad_frames", bad_frames, step)
    if bad_frames > budget:
        raise BadFrameBudgetError(bad_frame_budget_message(skipped[-1], budget))
    return bad_frames


def _log_interval(writer, interval: list[dict[str, float]], step: int, lr: float) -> None:
    """TensorBoard gets the mean over the steps since the last log: one batch is noisy."""
    if writer is None:
        return
    writer.add_scalar("train/lr", lr, step)
    for k in interval[-1]:
        writer.add_scalar(f"train/{k}", float(np.mean([m[k] for m in interval if k in m])), step)


def _out_of_time(ddp, cfg: TrainConfig, elapsed_s: float) -> bool:
    """Past ``max_minutes``; with several processes, as soon as any one is (they stop at the same step)."""
    out_of_time = bool(cfg.max_minutes and elapsed_s > 60 * cfg.max_minutes)
    if ddp.world > 1 and cfg.max_minutes:
        flag = torch.tensor(float(out_of_time), device=ddp.device)
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        out_of_time = bool(flag.item())
    return out_of_time


def _finish(ddp, model: nn.Module, run_dir: RunDir, summary: dict[str, Any], writer) -> None:
    """The trained weights and summary.json (main rank), then every rank meets."""
    if ddp.main:
        save_weights(model, run_dir.model_file)
        with atomic_path(run_dir.summary_file) as tmp:
            tmp.write_text(json.dumps(summary, indent=2))
    if writer is not None:
        writer.close()
    if ddp.world > 1:
        dist.barrier()
