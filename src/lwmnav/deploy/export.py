"""``lwmnav export onnx``: a trained navigator as one ONNX file for :mod:`lwmnav.deploy.runtime`.

* An LWM world-model run (``train wm``) becomes a ``planner`` graph: observation and goal
  images (uint8 [S, S, 3]) → the selection scores [M, H] of the run's fixed candidate set.
  The candidates' action tokens after the predictor's first self-attention depend on the
  candidates alone, so they are computed once here and stored in the graph as a constant
  (what ``WorldModel.score`` remembers between calls). With an
  event head the graph returns C + λ·log(1 − p + ε), what ``WorldModel.plan`` maximises.
* A BC run (``train bc``) becomes a ``waypoints`` graph: the images → waypoints [H, 3].
* An LWM token-policy run (``train policy``) becomes a ``waypoints`` graph too: its greedy
  decoding unrolled over the H + 1 positions, → waypoints [H + 1, 3] and the real count.

The graph normalises the images itself (ImageNet mean/std), so the runtime only crops and
resizes. Before writing, the exported graph is run through onnxruntime on a fixed batch of
images (test frames of the run's dataset, else seeded random images) beside the PyTorch
navigator's own path (:func:`lwmnav.eval.navigators.prepare_image`, ``selection_scores`` /
``predict``): the largest difference must be within ``tolerance`` and every planner argmax
the same, else nothing is written and the error gives the numbers.

torch.onnx's TorchScript exporter (``dynamo=False``) is used: it exports the models'
scaled-dot-product attention and cumulative sums at opset 17 without onnxscript.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.deploy.runtime import METADATA_KEY, DeployError, ExportInfo, fit_image, open_session
from lwmnav.io import atomic_write_bytes


@dataclass
class ExportOnnxConfig:
    run: str = field("", help="run folder to export: an LWM world model (`train wm`), an LWM policy (`train policy`) or BC (`train bc`)")
    out: str = field("", help="the .onnx file to write (graph, weights and metadata in one file)")
    dataset: str = field("", help="dataset whose test frames check parity (default: the run's own data.dataset when readable, else seeded random images)")
    contact_weight: float | None = field(None, help="λ baked into an event-head planner's scores (default: the model's own contact_weight; 0: compatibility alone)")
    parity_samples: int = field(8, help="observation/goal pairs the parity check runs")
    tolerance: float = field(1e-4, help="largest |ONNX − PyTorch| allowed in any score (planner) or waypoint coordinate (BC, LWM policy)")
    opset: int = field(17, help="ONNX opset")
    seed: int = field(0, help="seed of the parity pairs' choice (and of the random images without a dataset)")

    def __post_init__(self) -> None:
        if not self.run or not self.out:
            raise ConfigError("`run` and `out` are required: lwmnav export onnx --run RUN_DIR --out FILE.onnx")
        if self.parity_samples < 1:
            raise ConfigError(f"`parity_samples` must be ≥ 1. Got {self.parity_samples}")
        if not self.tolerance > 0:
            raise ConfigError(f"`tolerance` must be > 0. Got {self.tolerance}")
        if self.opset < 17:
            raise ConfigError(f"`opset` must be ≥ 17 (LayerNormalization). Got {self.opset}")
        if self.contact_weight is not None and self.contact_weight < 0:
            raise ConfigError(f"`contact_weight` must be ≥ 0. Got {self.contact_weight}")


class Normalise(nn.Module):
    """uint8 [S, S, 3] → float [1, 3, S, S], (x/255 − mean)/std as :func:`lwmnav.data.loader.to_tensor`."""

    def __init__(self, mean, std):
        super().__init__()
        std_t = torch.tensor(std, dtype=torch.float32)
        self.register_buffer("scale", (1.0 / (255.0 * std_t)).view(1, 3, 1, 1))
        self.register_buffer("offset", (-torch.tensor(mean, dtype=torch.float32) / std_t).view(1, 3, 1, 1))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return image.permute(2, 0, 1)[None].float() * self.scale + self.offset


class PlannerGraph(nn.Module):
    """An LWM's selection scores [M, H] for one fixed candidate set."""

    output_names = ["scores"]

    def __init__(self, model, candidates: torch.Tensor, contact_weight: float, mean, std):
        super().__init__()
        self.model = model
        self.normalise = Normalise(mean, std)
        self.contact_weight = float(contact_weight)
        with torch.no_grad():
            # What WorldModel._shared_candidate_tokens remembers between PyTorch calls.
            self.register_buffer("tokens", model.predictor.attend_first(model.actions(candidates[None])).detach().clone())

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        from lwmnav.models.world_model import CONTACT_EPS

        m = self.model
        ctx = m.encode(self.normalise(observation), self.normalise(goal))
        z = m.predictor(self.tokens, ctx.obs, first_attended=True)
        c = m.discriminate(z, ctx.goal)
        if self.contact_weight:
            # log(1 − p + ε) with 1 − p = Π(1 − σ(l)) = exp(Σ log σ(−l)): the same value as
            # contact_aware(contact_probability(·)) without expm1/log1p, which ONNX lacks.
            survival = torch.cumsum(F.logsigmoid(-m.event_logits(z)), dim=-1)
            c = c + self.contact_weight * torch.log(CONTACT_EPS + torch.exp(survival))
        return c[0]


class WaypointGraph(nn.Module):
    """A BC policy's metric waypoints [H, 3]."""

    output_names = ["waypoints"]

    def __init__(self, policy, mean, std):
        super().__init__()
        self.policy = policy
        self.normalise = Normalise(mean, std)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        from lwmnav.models.baselines.bc import decode_actions

        actions, _ = self.policy(self.normalise(observation), self.normalise(goal))
        return decode_actions(actions, self.policy.cfg.action_scale)[0]


class TokenPolicyGraph(nn.Module):
    """The LWM token policy's greedy decoding (``LWMPolicy.predict``) unrolled over its H + 1
    positions: waypoints [H + 1, 3] and how many are real, length [1].

    One graph call instead of H + 1 from Python. Every position is decoded, where ``generate``
    stops once [END] is out: the positions after it are [PAD] either way.
    """

    output_names = ["waypoints", "length"]

    def __init__(self, policy, mean, std):
        super().__init__()
        self.policy = policy
        self.normalise = Normalise(mean, std)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        p = self.policy
        memory = p.encode(self.normalise(observation), self.normalise(goal))
        inputs = torch.full((1, 1), p.start, dtype=torch.long)
        done = torch.zeros(1, dtype=torch.bool)
        tokens = []
        for pos in range(p.cfg.horizon + 1):
            # generate's own masking rules, not a copy of them
            logits = p._allowed(p.logits(memory, inputs)[:, -1].float(), pos)
            nxt = torch.where(done, torch.full((1,), p.pad, dtype=torch.long), logits.argmax(dim=-1))
            tokens.append(nxt)
            done = done | (nxt == p.end)
            inputs = torch.cat([inputs, nxt[:, None]], dim=1)
        out = p.decode(torch.stack(tokens, dim=1))
        return out.waypoints[0], out.lengths


@dataclass
class Exported:
    """A graph to export, its metadata and the PyTorch reference it must match."""

    graph: nn.Module
    info: ExportInfo
    reference: object  # (obs uint8 [H, W, 3], goal uint8) → numpy output, the PyTorch navigator's path


def _planner(run: Path, contact_weight: float | None) -> Exported:
    from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD
    from lwmnav.eval.navigators import prepare_image
    from lwmnav.runs import RunDir
    from lwmnav.train.wm import load_world_model

    model = load_world_model(run).eval()
    cfg = model.cfg
    if contact_weight is not None and not cfg.event_head:
        raise ConfigError(f"`contact_weight` needs an LWM with an event head; {run} has none (model.event_head: false)")
    weight = (cfg.contact_weight if contact_weight is None else contact_weight) if cfg.event_head else 0.0
    candidates = torch.as_tensor(RunDir(run).candidates().sequences).float()
    if candidates.shape[1] != cfg.horizon:
        raise DeployError(f"{RunDir(run).candidates_file}: candidates of {candidates.shape[1]} steps; the model's horizon is {cfg.horizon}")
    crop = RunDir(run).crop_aspect
    size = model.image_size

    def reference(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        o, g = prepare_image(obs, size, crop), prepare_image(goal, size, crop)
        return model.selection_scores(o, g, candidates, weight).numpy()

    info = ExportInfo(kind="planner", model="lwm", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN),
                      std=tuple(IMAGENET_STD), action_scale=cfg.action_scale, candidates=candidates.numpy(),
                      contact_weight=weight if cfg.event_head else None, source=str(run))
    return Exported(PlannerGraph(model, candidates, weight, IMAGENET_MEAN, IMAGENET_STD).eval(), info, reference)


def _bc(run: Path) -> Exported:
    from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD
    from lwmnav.eval.navigators import prepare_image
    from lwmnav.models.baselines.bc import BCPolicy
    from lwmnav.runs import RunDir
    from lwmnav.train.baselines import load_baseline

    policy = load_baseline(run)
    if not isinstance(policy, BCPolicy):
        raise DeployError(f"{run}: a {type(policy).__name__} run; `export onnx` takes LWM world-model and BC runs "
                          f"(NoMaD's diffusion sampling is not exported)")
    crop = RunDir(run).crop_aspect
    size = policy.image_size

    def reference(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        o, g = prepare_image(obs, size, crop)[None], prepare_image(goal, size, crop)[None]
        return policy.predict(o, g).waypoints[0].numpy()

    info = ExportInfo(kind="waypoints", model="bc", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN),
                      std=tuple(IMAGENET_STD), action_scale=policy.cfg.action_scale, source=str(run))
    return Exported(WaypointGraph(policy, IMAGENET_MEAN, IMAGENET_STD).eval(), info, reference)


def _token_policy(run: Path) -> Exported:
    from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD
    from lwmnav.eval.navigators import prepare_image
    from lwmnav.runs import RunDir
    from lwmnav.train.policy import load_policy

    policy = load_policy(run)
    crop = RunDir(run).crop_aspect
    size = policy.image_size

    def reference(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        out = policy.predict(prepare_image(obs, size, crop)[None], prepare_image(goal, size, crop)[None])
        return out.waypoints[0, : max(1, int(out.lengths[0]))].numpy()

    # action_scale: the token centres are metric already; the policy has no input scale.
    info = ExportInfo(kind="waypoints", model="lwm_policy", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN),
                      std=tuple(IMAGENET_STD), action_scale=1.0, source=str(run))
    return Exported(TokenPolicyGraph(policy, IMAGENET_MEAN, IMAGENET_STD).eval(), info, reference)


def exportable(run: str | Path, contact_weight: float | None = None) -> Exported:
    """The graph, metadata and PyTorch reference of a run folder."""
    from lwmnav.runs import MODEL_CONFIG_FILES, RunDir

    run = Path(run)
    if not run.is_dir():
        raise FileNotFoundError(f"{run}: run folder does not exist")
    if RunDir(run).holds("world_model"):
        return _planner(run, contact_weight)
    if contact_weight is not None:
        raise ConfigError(f"`contact_weight` is for LWM world-model runs; {run} is not one")
    if RunDir(run).holds("baseline"):
        return _bc(run)
    if RunDir(run).holds("policy"):
        return _token_policy(run)
    wm_file, policy_file, baseline_file = (MODEL_CONFIG_FILES[k][0] for k in ("world_model", "policy", "baseline"))
    raise DeployError(f"{run}: `export onnx` takes an LWM world-model run (with {wm_file}), an LWM policy run (with "
                      f"{policy_file}) or a BC run (with {baseline_file}); this folder has none of them")


def to_onnx(graph: nn.Module, image_size: int, opset: int) -> bytes:
    """The graph as ONNX bytes, traced on uint8 [S, S, 3] inputs."""
    example = torch.zeros(image_size, image_size, 3, dtype=torch.uint8)
    buffer = io.BytesIO()
    # Traced with gradients on: under no_grad nn.TransformerEncoderLayer (the conv encoder's,
    # BC's context) takes its fused fast path, an operator ONNX has no translation for.
    with warnings.catch_warnings():
        # The TorchScript exporter warns that it is deprecated in favour of dynamo, which needs onnxscript.
        warnings.simplefilter("ignore", category=DeprecationWarning)
        warnings.simplefilter("ignore", category=torch.jit.TracerWarning)
        torch.onnx.export(graph, (example, example.clone()), buffer, input_names=["observation", "goal"],
                          output_names=graph.output_names,
                          opset_version=opset, dynamo=False, do_constant_folding=True)
    return buffer.getvalue()


def with_metadata(model_bytes: bytes, info: ExportInfo) -> bytes:
    import onnx

    proto = onnx.load_from_string(model_bytes)
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, info.to_json()
    proto.producer_name = "lwmnav"
    onnx.checker.check_model(proto)
    return proto.SerializeToString()


def _read_rgb(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.array(im.convert("RGB"), dtype=np.uint8)


def parity_pairs(run: Path, dataset: str, count: int, seed: int, image_size: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], str]:
    """``count`` (observation, goal) image pairs, full size as the camera gives them, and where
    they came from: a test frame and a later frame of the same trajectory of ``dataset`` (or
    of the run's own dataset when it is readable), else seeded random images."""
    from lwmnav.data.dataset import NavDataset
    from lwmnav.errors import LwmnavError
    from lwmnav.runs import RunDir

    rng = np.random.default_rng(seed)
    source, explicit = dataset, bool(dataset)
    if not source:
        saved = RunDir(run).config() if RunDir(run).config_file.is_file() else {}
        source = str((saved.get("data") or {}).get("dataset") or "") if isinstance(saved, dict) else ""
    if source:
        try:
            trajs = [t for t in NavDataset(source).poses_for_evaluation("test") if len(t) >= 2]
            if not trajs:
                raise DeployError(f"{source}: its test split has no trajectory of 2 or more frames for the parity check")
            pairs = []
            for k in range(count):
                traj = trajs[int(rng.integers(len(trajs)))]
                t = int(rng.integers(len(traj) - 1))
                g = int(rng.integers(t + 1, len(traj)))
                pairs.append((_read_rgb(traj.image_path(t)), _read_rgb(traj.image_path(g))))
            return pairs, f"{count} test-frame pairs of {source}"
        except (LwmnavError, OSError):
            if explicit:
                raise
    # Off-square sizes so that the crop and resize are exercised as with a real camera.
    shape = (image_size * 3 // 2 + 1, image_size * 2 + 3, 3)
    pairs = [(rng.integers(0, 256, shape, dtype=np.uint8), rng.integers(0, 256, shape, dtype=np.uint8)) for _ in range(count)]
    return pairs, f"{count} seeded random image pairs (no readable dataset)"


def check_parity(model_bytes: bytes, exported: Exported, pairs, tolerance: float, where: str) -> dict:
    """Run the exported graph and the PyTorch reference on every pair; raise DeployError
    with the numbers unless they agree (|Δ| ≤ tolerance everywhere, the same planner argmax)."""
    session, info = open_session(model_bytes, where=where)
    worst, mismatched = 0.0, []
    for k, (obs, goal) in enumerate(pairs):
        size, crop = info.image_size, info.crop_aspect
        outputs = session.run(None, {"observation": fit_image(obs, size, crop), "goal": fit_image(goal, size, crop)})
        got = outputs[0] if len(outputs) == 1 else outputs[0][: max(1, int(outputs[1][0]))]  # a token policy's real waypoints
        want = exported.reference(obs, goal)
        if got.shape != want.shape:
            raise DeployError(f"{where}: parity check failed on pair {k}: ONNX output {list(got.shape)} against PyTorch's {list(want.shape)}")
        worst = max(worst, float(np.abs(got.astype(np.float64) - want).max()))
        if info.kind == "planner" and int(np.argmax(got)) != int(np.argmax(want)):
            h = want.shape[1]
            mismatched.append(f"pair {k}: ONNX (i, j) = {divmod(int(np.argmax(got)), h)}, PyTorch {divmod(int(np.argmax(want)), h)}")
    if worst > tolerance or mismatched:
        what = "score" if info.kind == "planner" else "waypoint coordinate"
        lines = [f"{where}: parity check failed on {len(pairs)} pairs: max |ONNX − PyTorch| {what} {worst:.3g} (tolerance {tolerance:g})"]
        lines += [f"  argmax differs, {m}" for m in mismatched]
        raise DeployError("\n".join(lines))
    return {"pairs": len(pairs), "max_abs_diff": worst, "tolerance": tolerance,
            **({"argmax_agree": len(pairs)} if info.kind == "planner" else {})}


def export_onnx(cfg: ExportOnnxConfig) -> dict:
    """Export ``cfg.run`` to ``cfg.out`` after the parity check; → what was written and measured."""
    import dataclasses

    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        raise DeployError(f"`export onnx` needs the onnx and onnxruntime packages ({exc}): pip install onnx onnxruntime") from None
    run, out = Path(cfg.run), Path(cfg.out)
    exported = exportable(run, cfg.contact_weight)
    raw = to_onnx(exported.graph, exported.info.image_size, cfg.opset)
    pairs, source = parity_pairs(run, cfg.dataset, cfg.parity_samples, cfg.seed, exported.info.image_size)
    parity = check_parity(with_metadata(raw, exported.info), exported, pairs, cfg.tolerance, str(out))
    info = dataclasses.replace(exported.info, parity={**parity, "inputs": source})
    data = with_metadata(raw, info)
    atomic_write_bytes(out, data)
    return {"out": str(out), "kind": info.kind, "model": info.model, "bytes": len(data), "parity": info.parity}


__all__ = ["ExportOnnxConfig", "PlannerGraph", "TokenPolicyGraph", "WaypointGraph", "check_parity", "export_onnx", "exportable", "parity_pairs",
           "to_onnx", "with_metadata"]
