"""Which torch device a command runs its models on (``--device``: auto, cpu, cuda, cuda:N), and
the adapter that runs a model there behind its CPU interface.

Training picks its device from torchrun's environment (lwmnav.train.trainer); the readers of a
trained model (``eval wm``, ``label``, ``eval policy``, ``eval nav``, ``map build``, ``calibrate
arrival``) take it from their ``device`` field, "auto" by default: the first GPU torch sees, else
the CPU.
"""

from __future__ import annotations

import re
from typing import Any

import torch
from torch import nn

from lwmnav.config import ConfigError

DEVICE_HELP = "torch device: auto (the first GPU torch sees, else the CPU), cpu, cuda or cuda:N"
_NAME = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


def check_device_name(name: str, field_name: str = "device") -> None:
    """A config's ``device`` must be one of the names :func:`resolve_device` takes (whether that
    GPU is there is only known when the command runs)."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise ConfigError(f"`{field_name}` must be auto, cpu, cuda or cuda:N. Got {name!r}")


def resolve_device(name: str) -> torch.device:
    """The device ``name`` stands for on this machine; a GPU that is not there is an error that
    says what torch sees, never a silent fall back to the CPU."""
    check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = 0 if device.index is None else device.index
        if index >= count:
            raise ConfigError(f"`device` {name}: torch sees {count} CUDA device(s) here"
                              + ("" if count else " (a CPU-only build, or no GPU); use --device cpu or auto"))
    return device


def _moved(value: Any, device: torch.device) -> Any:
    if isinstance(value, torch.Tensor):
        return value.to(device)
    if isinstance(value, tuple) and hasattr(value, "_fields"):  # NamedTuple outputs keep their type
        return type(value)(*(_moved(v, device) for v in value))
    if isinstance(value, (list, tuple)):
        return type(value)(_moved(v, device) for v in value)
    if isinstance(value, dict):
        return {k: _moved(v, device) for k, v in value.items()}
    return value


class OnDevice:
    """``model`` on a GPU behind the interface the metrics code uses on the CPU: tensor arguments
    of its methods go to the device, tensor results come back to the CPU, every other attribute
    is the model's. ``eval wm``, ``label`` and ``eval policy`` build their batches on the CPU and
    read numbers back, so they stay device-agnostic."""

    def __init__(self, model: nn.Module, device: torch.device):
        self.module_, self.device_ = model.to(device), device

    def __getattr__(self, name: str) -> Any:  # only for names not set in __init__
        attr = getattr(self.module_, name)
        if not callable(attr) or isinstance(attr, nn.Module):
            return attr
        return lambda *args, **kwargs: self._run(attr, args, kwargs)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._run(self.module_, args, kwargs)

    def _run(self, fn: Any, args: tuple, kwargs: dict) -> Any:
        return _moved(fn(*_moved(args, self.device_), **_moved(kwargs, self.device_)), torch.device("cpu"))


def on_device(model: nn.Module, name: str) -> Any:
    """``model`` itself on the CPU (nothing changes), else wrapped in :class:`OnDevice`."""
    device = resolve_device(name)
    return model if device.type == "cpu" else OnDevice(model, device)


__all__ = ["DEVICE_HELP", "OnDevice", "check_device_name", "on_device", "resolve_device"]
