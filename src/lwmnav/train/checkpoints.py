"""Training checkpoints: the newest in ``checkpoint/``, the one before in ``checkpoint.prev/``,
each written whole or not at all; reading one back (falling back to the older when the newest
does not load), and the sittings a checkpoint records (a run resumed across machines says what
each stretch took). The trainer (``lwmnav.train.trainer``) writes and restores them.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import torch
from torch import nn

from lwmnav.errors import LwmnavError
from lwmnav.io import apply_umask_mode
from lwmnav.machine import cpu_model
from lwmnav.models.registry import CheckpointError
from lwmnav.progress import warn
from lwmnav.runs import CHECKPOINT_DIR, MODEL_FILE, OPTIMIZER_FILE, PREVIOUS_CHECKPOINT_DIR, STATE_FILE, RunDir


class CheckpointWriteError(LwmnavError):
    """A checkpoint could not be written (a full disk, most often); the last good one is kept."""


def write_checkpoint(out: Path, write: Callable[[Path], None], discard_newest: bool = False) -> None:
    """Write a checkpoint with ``write(folder)`` into a temporary folder, then rotate: the newest
    becomes the older (``discard_newest``: it is dropped, as one known not to load) and the new one
    the newest. At every moment one complete checkpoint exists under one of the two names."""
    newest, older = RunDir(out).checkpoint_dir, RunDir(out).previous_checkpoint_dir
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{CHECKPOINT_DIR}.", suffix=".tmp", dir=out))
    trash = Path(tempfile.mkdtemp(prefix=f".{CHECKPOINT_DIR}.", suffix=".old", dir=out))
    try:
        try:
            write(tmp)
        except (OSError, RuntimeError) as exc:
            if isinstance(exc, RuntimeError) and "write" not in str(exc).lower():
                raise  # not a failed write: a bug, with its traceback
            free = shutil.disk_usage(out).free
            last = newest if newest.exists() else None
            # the file being written when it failed: the newest one there
            written = sorted(tmp.iterdir(), key=lambda p: p.stat().st_mtime_ns) if tmp.exists() else []
            raise CheckpointWriteError(
                f"{written[-1] if written else tmp}: writing the checkpoint failed ({first_line(exc)}); "
                f"{free / 2**20:.0f} MiB free on {out}'s disk; "
                + (f"the last good checkpoint {last} is kept (resume from it with --train.resume)" if last else
                   "no earlier checkpoint exists")) from None
        apply_umask_mode(tmp, directory=True)  # mkdtemp's 0700 would keep the checkpoint from colleagues
        if newest.exists():
            if discard_newest:
                os.replace(newest, trash / CHECKPOINT_DIR)
            else:
                if older.exists():
                    os.replace(older, trash / PREVIOUS_CHECKPOINT_DIR)
                os.replace(newest, older)
        os.replace(tmp, newest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(trash, ignore_errors=True)


def first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0] if text else ''}"


def read_checkpoint(folder: Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """A checkpoint's state, weights and optimiser state, or a CheckpointError naming the file that does not load."""
    from safetensors.torch import load_file

    state_path, model_path, opt_path = folder / STATE_FILE, folder / MODEL_FILE, folder / OPTIMIZER_FILE
    try:
        state = json.loads(state_path.read_text())
        step = int(state["step"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{state_path}: not a readable checkpoint state ({first_line(exc)})") from None
    try:
        weights = load_file(str(model_path))
    except Exception as exc:  # noqa: BLE001 - whatever safetensors raises, the file is unusable
        raise CheckpointError(f"{model_path}: unreadable model weights ({first_line(exc)})") from None
    try:
        saved = torch.load(opt_path, map_location=device, weights_only=True)
        optimizer, scheduler = saved["optimizer"], saved["scheduler"]
    except Exception as exc:  # noqa: BLE001 - a truncated or foreign file fails in many ways
        raise CheckpointError(f"{opt_path}: unreadable optimiser state ({first_line(exc)})") from None
    return {"step": step, "state": state, "weights": weights, "optimizer": optimizer, "scheduler": scheduler, "folder": folder}


def _apply_checkpoint(loaded: dict[str, Any], model: nn.Module, opt: torch.optim.Optimizer, sched: Any) -> None:
    folder = loaded["folder"]
    missing, unexpected = model.load_state_dict(loaded["weights"], strict=False)
    if missing or unexpected:
        raise CheckpointError(f"{folder / MODEL_FILE}: weights do not match the model: missing {missing[:5]}, unexpected {unexpected[:5]}")
    try:
        opt.load_state_dict(loaded["optimizer"])
        sched.load_state_dict(loaded["scheduler"])
    except (ValueError, KeyError, RuntimeError) as exc:
        raise CheckpointError(f"{folder / OPTIMIZER_FILE}: does not match this optimiser ({first_line(exc)})") from None


def restore_checkpoint(out: Path, model: nn.Module, opt: torch.optim.Optimizer, sched: Any, device: torch.device) -> tuple[dict, bool]:
    """Load the newest checkpoint of ``out``, or the older with a warning when the newest does not
    load; returns its state.json and whether the newest was passed over."""
    newest, older = RunDir(out).checkpoint_dir, RunDir(out).previous_checkpoint_dir
    if not newest.exists() and not older.exists():
        raise FileNotFoundError(f"{newest}: no checkpoint to resume from")
    failures: list[CheckpointError] = []
    for folder in (newest, older):
        if not folder.exists():
            continue
        try:
            loaded = read_checkpoint(folder, device)
            _apply_checkpoint(loaded, model, opt, sched)
        except CheckpointError as exc:
            failures.append(exc)
            if folder == newest and older.exists():
                warn(f"{exc}; resuming from the older checkpoint {older}")
            continue
        return loaded["state"], folder != newest
    raise CheckpointError("; ".join(str(f) for f in failures) + " (no checkpoint left to resume from)")


@dataclasses.dataclass
class Sitting:
    """One process's stretch of a run, from its start or resume to its last checkpoint: a run
    resumed across sittings (other machines, thread counts, commits) says what each one took."""

    first_step: int
    commit: str
    processes: int
    threads: int = dataclasses.field(default_factory=torch.get_num_threads)
    started: str = dataclasses.field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    #: wall times of one recipe differ several-fold between the machine types a CPU pool lends
    cpu: str = dataclasses.field(default_factory=cpu_model)

    def record(self, last_step: int, seconds: float) -> dict[str, Any]:
        return {"first_step": self.first_step, "last_step": last_step, "seconds": round(seconds, 1), "started": self.started,
                "torch_threads": self.threads, "processes": self.processes, "commit": self.commit, "cpu": self.cpu}


def earlier_sittings_of(state: dict[str, Any]) -> list[dict[str, Any]]:
    """The sittings a checkpoint's state.json records; a checkpoint written before sittings were
    recorded stands for one sitting of unknown time up to its step."""
    if "sittings" in state:
        return list(state["sittings"])
    return [{"first_step": 0, "last_step": int(state["step"]), "seconds": None}] if int(state["step"]) else []
