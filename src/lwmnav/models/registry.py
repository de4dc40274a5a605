"""One way to load a model: a table ``kind → (Config, Module)`` and :func:`load_model`.

Every training run writes its model's config into its run folder under the file of its
family (:data:`lwmnav.runs.MODEL_CONFIG_FILES`): the config itself for a family of one kind
(``world_model.yaml``, ``policy.yaml``), ``{kind, model}`` for a family of several
(``wm_baseline.yaml``: DINO-WM or NWM; ``baseline.yaml``: BC or NoMaD), beside its
``model.safetensors``. :func:`load_model` answers "which model does this run folder hold?"
for every reader (evaluation, labelling, navigators, export, maps, reports), so none of them
imports the training side. As timm's ``create_model`` and LeRobot's ``get_policy_class``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import torch
from torch import nn

from lwmnav.config import ConfigError, from_dict
from lwmnav.errors import LwmnavError
from lwmnav.io import atomic_path
from lwmnav.models.baselines import BCConfig, BCPolicy, NoMaDConfig, NoMaDPolicy
from lwmnav.models.baselines.dino_wm import DinoWM, DinoWMConfig
from lwmnav.models.baselines.nwm import NWM, NWMConfig
from lwmnav.models.encoders import EncoderConfig
from lwmnav.models.policy import LWMPolicy, PolicyConfig
from lwmnav.models.pose import PosePretrainer
from lwmnav.models.world_model import WorldModel, WorldModelConfig
from lwmnav.runs import RunDir

ModelClasses = tuple[type, type[nn.Module]]

#: family (its model-config file, lwmnav.runs.MODEL_CONFIG_FILES) → kind → (config, module).
#: A family of one kind stores the config itself; one of several stores {kind, model}.
MODELS: dict[str, dict[str, ModelClasses]] = {
    "world_model": {"lwm": (WorldModelConfig, WorldModel)},
    "wm_baseline": {"dino_wm": (DinoWMConfig, DinoWM), "nwm": (NWMConfig, NWM)},
    "policy": {"lwm_policy": (PolicyConfig, LWMPolicy)},
    "baseline": {"bc": (BCConfig, BCPolicy), "nomad": (NoMaDConfig, NoMaDPolicy)},
}
#: the families a planner reads (world models) and a policy navigator reads
WORLD_MODELS = ("world_model", "wm_baseline")
POLICIES = ("policy", "baseline")

#: the inference precisions an LWM runs in (see :func:`load_scorer`)
Precision = Literal["float32", "bfloat16"]
PRECISIONS: tuple[str, ...] = ("float32", "bfloat16")


class CheckpointError(LwmnavError, ValueError):
    """A checkpoint file does not load; the message names the file."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0] if text else ''}"


def save_weights(model: nn.Module, path: Path) -> None:
    """The model's state as safetensors, written atomically (contiguous CPU copies)."""
    from safetensors.torch import save_file

    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(Path(path)) as tmp:
        save_file(state, str(tmp))


def load_weights(model: nn.Module, path: Path) -> None:
    """Weights from a safetensors file, every tensor of the model and no other."""
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no model weights")
    try:
        weights = load_file(str(path))
    except Exception as exc:  # noqa: BLE001 - whatever safetensors raises, the file is unusable
        raise CheckpointError(f"{path}: unreadable model weights ({_first_line(exc)})") from None
    missing, unexpected = model.load_state_dict(weights, strict=False)
    if missing or unexpected:
        raise CheckpointError(f"{path}: weights do not match the model: missing {missing[:5]}, unexpected {unexpected[:5]}")


def model_kind(run_dir: str | Path, *families: str, what: str = "") -> tuple[str, str]:
    """(family, kind) of the model a run folder holds, among ``families`` (default: all)."""
    run = RunDir(run_dir)
    family = run.model_kind(*(families or tuple(MODELS)), what=what)
    kinds = MODELS[family]
    if len(kinds) == 1:
        return family, next(iter(kinds))
    saved = run.model_config(family)
    kind = saved.get("kind")
    if kind not in kinds or not isinstance(saved.get("model"), dict):
        raise ConfigError(f"{run.model_config_file(family)}: `kind` must be one of {sorted(kinds)} with a `model` mapping. Got kind {kind!r}")
    return family, kind


def load_model(run_dir: str | Path, *families: str, device: str = "cpu", what: str = "") -> nn.Module:
    """The trained model of a run folder (one of ``families``, default any), in eval mode."""
    run = RunDir(run_dir)
    family, kind = model_kind(run_dir, *families, what=what)
    config_cls, model_cls = MODELS[family][kind]
    saved = run.model_config(family)
    cfg = from_dict(config_cls, saved["model"], prefix="model.") if len(MODELS[family]) > 1 else from_dict(config_cls, saved)
    model = model_cls(cfg)
    load_weights(model, run.model_file)
    return model.to(device).eval()


def check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        raise ConfigError(f"`precision` must be one of {', '.join(PRECISIONS)}. Got {precision!r}")


def load_scorer(run_dir: str | Path, precision: Precision = "float32") -> tuple[nn.Module, int]:
    """Any trained world model (LWM, DINO-WM, NWM) from its run folder, and its input size.

    ``precision`` bfloat16 casts an LWM's weights for inference (CPUs with AMX or AVX-512
    BF16 run its matrix products faster; ``benchmarks/bench_world_model.py`` measures the
    latency and ``eval wm --precision bfloat16`` the metrics). It takes float32 images either way.
    """
    check_precision(precision)
    model = load_model(run_dir, *WORLD_MODELS, what="a world-model")
    if isinstance(model, WorldModel):
        if precision == "bfloat16":
            model = model.to(torch.bfloat16)
        return model, model.image_size
    if precision != "float32":
        raise ConfigError(f"{run_dir}: `precision` {precision} is for LWM world models; DINO-WM and NWM run in float32")
    return model, int(model.image_size)


def is_pose_pretraining_run(run_dir: str | Path) -> bool:
    return RunDir(run_dir).holds("encoder") and RunDir(run_dir).config_file.is_file()


def load_pose_pretrainer(run_dir: str | Path, device: str = "cpu") -> PosePretrainer:
    """The encoder and pose head of a relative-pose pretraining run (``lwmnav train encoder``)."""
    folder = RunDir(run_dir)
    saved = folder.config()
    objective = (saved.get("pretrain") or {}).get("objective", "masked_image")
    if objective != "relative_pose":
        raise ConfigError(f"{run_dir}: pretrained with {objective!r}, which has no pose head (relative_pose has)")
    pretrain = saved.get("pretrain") or {}
    layers = int(pretrain.get("cross_view_layers", 0))  # a run saved before the option is early fusion
    blocks = {k: int(pretrain[f"cross_view_{k}"]) for k in ("width", "heads", "ffn")} if layers else {}
    model = PosePretrainer(from_dict(EncoderConfig, saved.get("encoder") or {}, prefix="encoder."), layers, **blocks)
    load_weights(model, folder.model_file)
    return model.to(device).eval()


def load_policy_model(run_dir: str | Path, device: str = "cpu") -> nn.Module:
    """Any trained policy (LWM token policy, BC or NoMaD), told apart by its run folder; also
    a relative-pose encoder pretraining run (the straight line to its goal-pose estimate)."""
    run = RunDir(run_dir)
    if any(run.holds(f) for f in POLICIES):
        return load_model(run_dir, *POLICIES, device=device, what="a policy")
    if is_pose_pretraining_run(run_dir):
        return load_pose_pretrainer(run_dir, device)
    raise run.not_a_run(*POLICIES, what="a policy")


__all__ = ["CheckpointError", "MODELS", "POLICIES", "PRECISIONS", "Precision", "WORLD_MODELS", "check_precision", "is_pose_pretraining_run",
           "load_model", "load_policy_model", "load_pose_pretrainer", "load_scorer", "load_weights", "model_kind", "save_weights"]
