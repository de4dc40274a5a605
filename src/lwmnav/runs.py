"""A run folder, read and written in one place: :class:`RunDir`.

Every ``lwmnav train …`` leaves the same layout, which older run folders already have and
which must keep loading as it is:

* ``config.yaml``: the whole run's settings (nanoGPT's ``config``), saved when training starts;
* the model's own config, which rebuilds the network (nanoGPT's ``model_args``), named by the
  model family (:data:`MODEL_CONFIG_FILES`);
* ``model.safetensors``: the trained weights; ``summary.json`` once training ended;
* ``checkpoint/`` and ``checkpoint.prev/`` (each ``state.json``, ``model.safetensors``,
  ``optimizer.pt``), ``eval_history.json`` and ``tb/``, the trainer's;
* the action artefacts fitted on half A: ``candidates.safetensors``, ``tokenizer.safetensors``
  and ``vocabulary.json``;
* ``eval_*.json`` (and their Markdown) from ``lwmnav eval``.

A run prepares its frames one way (size and centre crop) in training, labelling and
evaluation: training builds it with :func:`image_preparation` from its settings, readers
with :meth:`RunDir.image` from the saved ``config.yaml``, which calls the same function.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from lwmnav.actions import ActionTokenizer, CandidateSet
from lwmnav.config import load_yaml
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import ImageConfig
from lwmnav.errors import LwmnavError
from lwmnav.pretrained import is_shipped, resolve_run, results_dir

CONFIG_FILE = "config.yaml"
MODEL_FILE = "model.safetensors"
SUMMARY_FILE = "summary.json"
CHECKPOINT_DIR = "checkpoint"
PREVIOUS_CHECKPOINT_DIR = "checkpoint.prev"
STATE_FILE = "state.json"
OPTIMIZER_FILE = "optimizer.pt"
EVAL_HISTORY_FILE = "eval_history.json"
TENSORBOARD_DIR = "tb"
SNAPSHOT_DIR = "snapshots"
CANDIDATES_FILE = "candidates.safetensors"
TOKENIZER_FILE = "tokenizer.safetensors"
VOCABULARY_FILE = "vocabulary.json"
ENCODER_FILE = "encoder.safetensors"

#: model family → (its config file in the run folder, how errors name such a run)
MODEL_CONFIG_FILES: dict[str, tuple[str, str]] = {
    "world_model": ("world_model.yaml", "a world-model"),  # lwmnav train wm
    "wm_baseline": ("wm_baseline.yaml", "a DINO-WM/NWM"),  # train dino-wm, train nwm: {kind, model}
    "policy": ("policy.yaml", "an LWM policy"),  # train policy, train grpo
    "baseline": ("baseline.yaml", "a BC/NoMaD"),  # train bc, train nomad: {kind, model}
    "encoder": ("encoder.yaml", "an encoder pretraining"),  # train encoder: the pretrained encoder's config
}
# What makes a folder hold a run, and what `overwrite` removes.
RUN_FILES = (CHECKPOINT_DIR, PREVIOUS_CHECKPOINT_DIR, SUMMARY_FILE, MODEL_FILE)
TRAINER_FILES = RUN_FILES + (EVAL_HISTORY_FILE, TENSORBOARD_DIR, SNAPSHOT_DIR)


class NotARunError(LwmnavError, FileNotFoundError):
    """A folder lacks what a command reads from a run folder; the message names the missing file."""


def image_preparation(size: int, crop_aspect: float | None) -> ImageConfig:
    """How a run prepares frames: centre-cropped to ``crop_aspect`` (width / height; 0 or None:
    no crop, as ``data.crop_aspect: 0`` means in every config), then resized to size × size."""
    return ImageConfig(size=(size, size), crop_aspect=float(crop_aspect) if crop_aspect else None)


def training_dataset(run: Any) -> NavDataset:
    """The dataset of a training run (``run.data.dataset``), with ``run.model.action_scale`` set
    to its metric waypoint spacing: a model's actions are in units of the spacing of the data it
    learns from, and its saved model config carries that unit to whoever loads the run."""
    ds = NavDataset(run.data.dataset)
    run.model.action_scale = ds.manifest.metric_waypoint_spacing
    return ds


class RunDir:
    """The paths of one run folder and what is read from them (its configs, image preparation,
    action artefacts, summary, checkpoints). Nothing here writes: the trainer, the vocabulary
    fit and the evaluators write to the paths it names."""

    def __init__(self, path: str | Path):
        # `pretrained/NAME` and `pretrained:NAME` mean a shipped model's folder, its files
        # checked against its manifest (lwmnav.pretrained): every reader of a run folder gets
        # that here.
        self.path = resolve_run(path)
        self.shipped = is_shipped(self.path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    # -- paths ---------------------------------------------------------------------------

    @property
    def config_file(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def model_file(self) -> Path:
        return self.path / MODEL_FILE

    @property
    def summary_file(self) -> Path:
        return self.path / SUMMARY_FILE

    def snapshot_file(self, step: int) -> Path:
        """The weights after optimiser step ``step`` (``train.snapshot_every``)."""
        return self.path / SNAPSHOT_DIR / f"step-{step:06d}.safetensors"

    def snapshots(self) -> dict[int, Path]:
        """Step → weights file of every snapshot the run kept, in step order."""
        found = {}
        for f in self.path.glob(f"{SNAPSHOT_DIR}/step-*.safetensors"):
            step = f.stem.removeprefix("step-")
            if step.isdigit():
                found[int(step)] = f
        return dict(sorted(found.items()))

    @property
    def checkpoint_dir(self) -> Path:
        """The newest checkpoint."""
        return self.path / CHECKPOINT_DIR

    @property
    def previous_checkpoint_dir(self) -> Path:
        """The checkpoint before the newest, the fallback when the newest does not load."""
        return self.path / PREVIOUS_CHECKPOINT_DIR

    @property
    def eval_history_file(self) -> Path:
        return self.path / EVAL_HISTORY_FILE

    @property
    def tensorboard_dir(self) -> Path:
        return self.path / TENSORBOARD_DIR

    @property
    def candidates_file(self) -> Path:
        return self.path / CANDIDATES_FILE

    @property
    def tokenizer_file(self) -> Path:
        return self.path / TOKENIZER_FILE

    @property
    def vocabulary_file(self) -> Path:
        return self.path / VOCABULARY_FILE

    @property
    def encoder_file(self) -> Path:
        """The pretrained encoder's weights of an encoder pretraining run."""
        return self.path / ENCODER_FILE

    def model_config_file(self, kind: str) -> Path:
        """The config file of a model family (a key of :data:`MODEL_CONFIG_FILES`)."""
        if kind not in MODEL_CONFIG_FILES:
            raise ValueError(f"unknown model family {kind!r}; known: {sorted(MODEL_CONFIG_FILES)}")
        return self.path / MODEL_CONFIG_FILES[kind][0]

    @property
    def results_dir(self) -> Path:
        """Where commands write their results about this run: the run folder, or for a shipped
        model (read-only) ``runs/pretrained/NAME`` under the working directory."""
        return results_dir(self.path) if self.shipped else self.path

    def eval_file(self, name: str) -> Path:
        """``eval_NAME.json``, the result of ``lwmnav eval NAME`` on this run."""
        return self.results_dir / f"eval_{name}.json"

    def eval_files(self) -> list[Path]:
        return sorted(self.results_dir.glob("eval_*.json"))

    def labels_file(self, split: str) -> Path:
        """Where ``lwmnav label`` writes a world-model run's labels of ``split`` by default."""
        return self.results_dir / f"labels_{split}.safetensors"

    # -- what the folder holds -----------------------------------------------------------

    def run_files(self) -> list[str]:
        """The names present that make the folder hold a run (checkpoints, summary, model)."""
        return [name for name in RUN_FILES if (self.path / name).exists()]

    def has_checkpoint(self) -> bool:
        """Whether a ``resume`` can continue from a checkpoint here (the newer or the older)."""
        return any((d / STATE_FILE).is_file() for d in (self.checkpoint_dir, self.previous_checkpoint_dir))

    def holds(self, kind: str) -> bool:
        """Whether the folder holds a trained model of the family ``kind``."""
        return self.model_config_file(kind).is_file()

    def model_kind(self, *kinds: str, what: str = "") -> str:
        """The first of ``kinds`` (model families) the folder holds; else :meth:`not_a_run`."""
        for kind in kinds:
            if self.holds(kind):
                return kind
        raise self.not_a_run(*kinds, what=what)

    def not_a_run(self, *kinds: str, what: str = "") -> NotARunError:
        """The error for a folder that holds none of ``kinds``, naming their files; ``what``
        names the run sought ("a world-model": "not a world-model run folder")."""
        files = " or ".join(MODEL_CONFIG_FILES[k][0] for k in kinds)
        return NotARunError(f"{self.path}: not {what or MODEL_CONFIG_FILES[kinds[0]][1]} run folder (no {files})")

    # -- reading -------------------------------------------------------------------------

    def config(self) -> dict[str, Any]:
        """The run's settings as training saved them (``config.yaml``)."""
        if not self.config_file.is_file():
            raise NotARunError(f"{self.config_file}: missing; {self.path} is not a run folder of `lwmnav train …`")
        return load_yaml(self.config_file)

    def model_config(self, kind: str) -> dict[str, Any]:
        """The saved config of the model of family ``kind``, as the model's loader reads it."""
        self.model_kind(kind)
        return load_yaml(self.model_config_file(kind))

    def summary(self) -> dict[str, Any] | None:
        """The trainer's summary of a finished run; None while the run has not ended."""
        if not self.summary_file.is_file():
            return None
        return json.loads(self.summary_file.read_text())

    @property
    def crop_aspect(self) -> float | None:
        """The centre crop the run trained with (``data.crop_aspect`` of its config.yaml), or None.

        A folder without config.yaml (a model saved by hand) trained without one."""
        data = load_yaml(self.config_file).get("data", {}) if self.config_file.is_file() else {}
        crop = data.get("crop_aspect") if isinstance(data, dict) else None
        return float(crop) if crop else None  # 0 is no crop, as in image_preparation

    def image(self, size: int) -> ImageConfig:
        """The frames' preparation the run trained with, for a model whose input is ``size`` px."""
        return image_preparation(size, self.crop_aspect)

    def candidates(self) -> CandidateSet:
        """The run's candidate sequences (fitted on half A)."""
        if not self.candidates_file.is_file():
            raise NotARunError(f"{self.candidates_file}: the run's candidate set is missing "
                               "(`lwmnav train wm|dino-wm|nwm` fits it, `lwmnav actions fit` too)")
        return CandidateSet.load(self.candidates_file)

    def tokenizer(self) -> ActionTokenizer:
        """The run's action-token vocabulary (fitted on half A)."""
        return ActionTokenizer.load(self.tokenizer_file)
