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
* A NoMaD run (``train nomad``) becomes a ``waypoints`` graph with a third input, the noise
  [K, 2, H] of its reverse process: the K DDPM steps unrolled in the graph (the U-Net K
  times, the scheduler's coefficients as constants), the goal unmasked, → waypoints [H, 3]
  (and its distance head). Given the noise the graph is deterministic; the runtime draws it
  with numpy (:class:`lwmnav.navigate.onnx.OnnxNavigator`), so neither torch nor diffusers
  is needed on the robot (:class:`NoMaDGraph` says why this design).

The graph normalises the images itself (ImageNet mean/std), so the runtime only crops and
resizes. Before writing, the exported graph is run through onnxruntime on a fixed batch of
images (test frames of the run's dataset, else seeded random images; for NoMaD, with the same
seeded noise on both sides) beside the PyTorch navigator's own path
(:func:`lwmnav.navigate.learned.prepare_image`, ``selection_scores`` / ``predict``): the
largest difference must be within ``tolerance`` and every planner argmax the same, else
nothing is written and the error gives the numbers.

``--quantize int8`` (planner graphs) then quantises the checked graph with onnxruntime's
dynamic quantisation (:func:`quantize_int8`: int8 weights of the graph's MatMuls, uint8
activations scaled per call). Its scores cannot meet 1e-4, so it is measured instead, on the
same pairs against the same PyTorch outputs (:func:`plan_agreement`): max and median
|Δscore|, the share of pairs with PyTorch's plan (i*, j*), and how far in metres the plan's
goal pose (candidate i* at step j*) moves. Those numbers go into the file's metadata. The
acceptance rule is on the last of them: nothing is written when the goal pose moves by more
than ``max_goal_shift_m`` on average, by default half the candidates' median waypoint step
(:func:`check_int8` says why that and not the share of identical plans).

torch.onnx's TorchScript exporter (``dynamo=False``) is used: it exports the models'
scaled-dot-product attention and cumulative sums at opset 17 without onnxscript.
"""

from __future__ import annotations

import contextlib
import io
import logging
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from lwmnav.arrival import read_rule
from lwmnav.config import ConfigError, field
from lwmnav.deploy.graphs import NoMaDGraph, PlannerGraph, TokenPolicyGraph, WaypointGraph
from lwmnav.deploy.runtime import METADATA_KEY, NOISE_FORMAT, DeployError, ExportInfo, fit_image, open_session
from lwmnav.io import atomic_write_bytes
from lwmnav.machine import cpu_model
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD, prepare_image
from lwmnav.errors import LwmnavError
from lwmnav.models.baselines import BCPolicy, NoMaDPolicy
from lwmnav.models.registry import load_model
from lwmnav.pretrained import resolve_run
from lwmnav.runs import MODEL_CONFIG_FILES, RunDir

#: The operators ``--quantize int8`` quantises. Every linear layer of the exported graphs is a
#: MatMul (torch exports 3-D nn.Linear as MatMul + Add; there is no Gemm, which onnxruntime's
#: dynamic mode does not quantise anyway). Conv (the ViT patch embedding, the conv encoders)
#: is left in float32: on tiny-p (initial weights, 1 thread, 16 random image pairs) quantising
#: it too was 0.9 ms slower (22.3 against 21.5 ms) and moved scores more (max |Δ| 0.036 against
#: 0.034); per-channel weight scales gained nothing either (0.035, 21.4 ms).
INT8_OP_TYPES = ("MatMul",)
#: Parity pairs when ``parity_samples`` is 0: float32 must match on every pair, so a few
#: suffice; an int8 graph's agreement is a share of plans and a mean shift, which need more.
DEFAULT_PAIRS = {"none": 8, "int8": 64}


@dataclass
class ExportOnnxConfig:
    run: str = field("", help="run folder to export: an LWM world model (`train wm`), an LWM policy (`train policy`), BC (`train bc`) "
                              "or NoMaD (`train nomad`)")
    out: str = field("", help="the .onnx file to write (graph, weights and metadata in one file)")
    dataset: str = field("", help="dataset whose test frames check parity (default: the run's own data.dataset when readable, else seeded random images)")
    contact_weight: float | None = field(None, help="λ baked into an event-head planner's scores (default: the model's own contact_weight; 0: compatibility alone)")
    parity_samples: int = field(0, help="observation/goal pairs the parity check runs (0: 8, or 64 with `quantize` int8, whose agreement numbers are shares and means over them)")
    tolerance: float = field(1e-4, help="largest |ONNX − PyTorch| allowed in any score (planner) or waypoint coordinate (BC, LWM policy, "
                                        "NoMaD with the same noise); "
                                        "with `quantize` int8, of the float32 graph before it is quantised")
    quantize: Literal["none", "int8"] = field("none", help="int8: write the planner graph with dynamic int8 weights (onnxruntime.quantization; "
                                                           "LWM world-model runs only), its agreement with PyTorch measured and recorded")
    max_goal_shift_m: float = field(0.0, help="with `quantize` int8: the largest mean distance (m) between the int8 plan's goal pose and "
                                              "PyTorch float32's over the parity pairs; above it nothing is written (0: half the "
                                              "candidates' median waypoint step)")
    opset: int = field(17, help="ONNX opset")
    seed: int = field(0, help="seed of the parity pairs' choice (and of the random images without a dataset, and of NoMaD's noise)")

    def __post_init__(self) -> None:
        if not self.run or not self.out:
            raise ConfigError("`run` and `out` are required: lwmnav export onnx --run RUN_DIR --out FILE.onnx")
        if self.parity_samples < 0:
            raise ConfigError(f"`parity_samples` must be ≥ 1 (or 0 for the default). Got {self.parity_samples}")
        if self.quantize not in DEFAULT_PAIRS:
            raise ConfigError(f"`quantize` must be one of {', '.join(DEFAULT_PAIRS)}. Got {self.quantize!r}")
        if self.max_goal_shift_m < 0:
            raise ConfigError(f"`max_goal_shift_m` must be ≥ 0 (0: half the candidates' median step). Got {self.max_goal_shift_m}")
        if not self.tolerance > 0:
            raise ConfigError(f"`tolerance` must be > 0. Got {self.tolerance}")
        if self.opset < 17:
            raise ConfigError(f"`opset` must be ≥ 17 (LayerNormalization). Got {self.opset}")
        if self.contact_weight is not None and self.contact_weight < 0:
            raise ConfigError(f"`contact_weight` must be ≥ 0. Got {self.contact_weight}")

    @property
    def pairs(self) -> int:
        return self.parity_samples or DEFAULT_PAIRS[self.quantize]


@dataclass
class Exported:
    """A graph to export, its metadata and the PyTorch reference it must match."""

    graph: nn.Module
    info: ExportInfo
    reference: object  # (obs uint8 [H, W, 3], goal uint8[, noise]) → numpy output, the PyTorch navigator's path


def _refuse_past_frames(run: Path, cfg, what: str, spec: str) -> None:
    """The graph's interface is one observation image and one goal image; a model that also
    reads past views would need the runtime to keep them (not built yet)."""
    if cfg.context_frames:
        raise DeployError(f"{run}: {what} with past frames (model.context_frames {cfg.context_frames}) does not export to ONNX yet; "
                          f"run it with the PyTorch navigator (`{spec}`)")


def _planner(run: Path, contact_weight: float | None) -> Exported:
    model = load_model(run, "world_model")
    cfg = model.cfg
    if contact_weight is not None and not cfg.event_head:
        raise ConfigError(f"`contact_weight` needs an LWM with an event head; {run} has none (model.event_head: false)")
    _refuse_past_frames(run, cfg, "a world model", "planner:RUN")
    weight = (cfg.contact_weight if contact_weight is None else contact_weight) if cfg.event_head else 0.0
    candidates = torch.as_tensor(RunDir(run).candidates().sequences).float()
    if candidates.shape[1] != cfg.horizon:
        raise DeployError(f"{RunDir(run).candidates_file}: candidates of {candidates.shape[1]} steps; the model's horizon is {cfg.horizon}")
    crop = RunDir(run).crop_aspect
    size = model.image_size

    def reference(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        o, g = prepare_image(obs, size, crop), prepare_image(goal, size, crop)
        return model.selection_scores(o, g, candidates, weight).numpy()

    rule = read_rule(run, "still_compatibility", model)
    info = ExportInfo(kind="planner", model="lwm", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN),
                      std=tuple(IMAGENET_STD), action_scale=cfg.action_scale, candidates=candidates.numpy(),
                      contact_weight=weight if cfg.event_head else None, source=str(run), arrival=_arrival(rule))
    graph = PlannerGraph(model, candidates, weight, IMAGENET_MEAN, IMAGENET_STD, still=rule is not None)
    return Exported(graph.eval(), info, reference)


def _baseline(run: Path) -> Exported:
    """A ``baseline.yaml`` run: BC or NoMaD."""
    policy = load_model(run, "baseline")
    if isinstance(policy, BCPolicy):
        return _bc(run, policy)
    if isinstance(policy, NoMaDPolicy):
        return _nomad(run, policy)
    raise DeployError(f"{run}: a {type(policy).__name__} run; `export onnx` takes BC and NoMaD baseline runs")


def _bc(run: Path, policy) -> Exported:
    crop = RunDir(run).crop_aspect
    size = policy.image_size

    def reference(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        o, g = prepare_image(obs, size, crop)[None], prepare_image(goal, size, crop)[None]
        return policy.predict(o, g).waypoints[0].numpy()

    rule = read_rule(run, "distance_head")
    info = ExportInfo(kind="waypoints", model="bc", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN),
                      std=tuple(IMAGENET_STD), action_scale=policy.cfg.action_scale, source=str(run), arrival=_arrival(rule))
    return Exported(WaypointGraph(policy, IMAGENET_MEAN, IMAGENET_STD, distance=rule is not None).eval(), info, reference)


def _nomad(run: Path, policy) -> Exported:
    crop = RunDir(run).crop_aspect
    size = policy.image_size

    def reference(obs: np.ndarray, goal: np.ndarray, noise: np.ndarray) -> np.ndarray:
        # PolicyNavigator's path with its noise given (PolicyNavigator(seed=…) draws it the same way)
        o, g = prepare_image(obs, size, crop)[None], prepare_image(goal, size, crop)[None]
        return policy.predict(o, g, noise=torch.from_numpy(noise)[None]).waypoints[0].numpy()

    rule = read_rule(run, "distance_head")
    noise = {"shape": list(policy.noise_shape), "dtype": "float32", "distribution": "standard normal",
             "steps": policy.cfg.diffusion_steps, "beta_schedule": policy.cfg.beta_schedule,
             "order": "x_K, then the noise of each step but the last"}
    info = ExportInfo(kind="waypoints", model="nomad", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN),
                      std=tuple(IMAGENET_STD), action_scale=policy.cfg.action_scale, source=str(run), arrival=_arrival(rule),
                      noise=noise, format=NOISE_FORMAT)
    return Exported(NoMaDGraph(policy, IMAGENET_MEAN, IMAGENET_STD, distance=rule is not None).eval(), info, reference)


def _token_policy(run: Path) -> Exported:
    policy = load_model(run, "policy")
    _refuse_past_frames(run, policy.cfg, "a policy", "policy:RUN")
    crop = RunDir(run).crop_aspect
    size = policy.image_size

    def reference(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        out = policy.predict(prepare_image(obs, size, crop)[None], prepare_image(goal, size, crop)[None])
        return out.waypoints[0, : max(1, int(out.lengths[0]))].numpy()

    # action_scale: the token centres are metric already; the policy has no input scale.
    info = ExportInfo(kind="waypoints", model="lwm_policy", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN),
                      std=tuple(IMAGENET_STD), action_scale=1.0, source=str(run),
                      arrival={"signal": "stop_token"} if policy.cfg.stop_token else None)
    return Exported(TokenPolicyGraph(policy, IMAGENET_MEAN, IMAGENET_STD).eval(), info, reference)


def _arrival(rule) -> dict | None:
    """The arrival rule as the runtime reads it (ExportInfo.arrival)."""
    return None if rule is None else {"signal": rule.signal, "threshold": rule.threshold, "consecutive": rule.consecutive}


def exportable(run: str | Path, contact_weight: float | None = None) -> Exported:
    """The graph, metadata and PyTorch reference of a run folder (or shipped model, pretrained/NAME)."""
    run = resolve_run(run)
    if not run.is_dir():
        raise FileNotFoundError(f"{run}: run folder does not exist")
    if RunDir(run).holds("world_model"):
        return _planner(run, contact_weight)
    if contact_weight is not None:
        raise ConfigError(f"`contact_weight` is for LWM world-model runs; {run} is not one")
    if RunDir(run).holds("baseline"):
        return _baseline(run)
    if RunDir(run).holds("policy"):
        return _token_policy(run)
    wm_file, policy_file, baseline_file = (MODEL_CONFIG_FILES[k][0] for k in ("world_model", "policy", "baseline"))
    raise DeployError(f"{run}: `export onnx` takes an LWM world-model run (with {wm_file}), an LWM policy run (with "
                      f"{policy_file}) or a BC or NoMaD run (with {baseline_file}); this folder has none of them")


def to_onnx(graph: nn.Module, image_size: int, opset: int) -> bytes:
    """The graph as ONNX bytes, traced on uint8 [S, S, 3] inputs (and a NoMaD graph's noise,
    ``graph.extra_inputs``)."""
    example = torch.zeros(image_size, image_size, 3, dtype=torch.uint8)
    extra = getattr(graph, "extra_inputs", {})
    buffer = io.BytesIO()
    # Traced with gradients on: under no_grad nn.TransformerEncoderLayer (the conv encoder's,
    # BC's context) takes its fused fast path, an operator ONNX has no translation for.
    with warnings.catch_warnings():
        # The TorchScript exporter warns that it is deprecated in favour of dynamo, which needs onnxscript.
        warnings.simplefilter("ignore", category=DeprecationWarning)
        warnings.simplefilter("ignore", category=torch.jit.TracerWarning)
        torch.onnx.export(graph, (example, example.clone(), *extra.values()), buffer, input_names=["observation", "goal", *extra],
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


def parity_noise(info: ExportInfo, count: int, seed: int) -> list[np.ndarray] | None:
    """A graph with a noise input (NoMaD): ``count`` noise arrays drawn as
    :class:`lwmnav.navigate.onnx.OnnxNavigator` draws them (standard normal float32 from
    ``np.random.default_rng(seed)``), one per parity pair; None for the other graphs."""
    if info.noise is None:
        return None
    rng = np.random.default_rng(seed)
    return [rng.standard_normal(tuple(info.noise["shape"]), dtype=np.float32) for _ in range(count)]


def graph_outputs(model_bytes: bytes, pairs, where: str, noises: list[np.ndarray] | None = None) -> tuple[list[np.ndarray], ExportInfo]:
    """The exported graph's output on every pair (a token policy's real waypoints only; a NoMaD
    graph fed ``noises``, one per pair), and its metadata."""
    session, info = open_session(model_bytes, where=where)
    if (info.noise is None) != (noises is None):
        raise DeployError(f"{where}: a graph {'without' if info.noise is None else 'with'} a noise input, "
                          f"{'given' if noises is not None else 'not given'} noise for its parity pairs")
    size, crop = info.image_size, info.crop_aspect
    got = []
    for k, (obs, goal) in enumerate(pairs):
        feed = {"observation": fit_image(obs, size, crop), "goal": fit_image(goal, size, crop)}
        if noises is not None:
            feed["noise"] = noises[k]
        outputs = dict(zip([o.name for o in session.get_outputs()], session.run(None, feed)))
        first = outputs["scores"] if info.kind == "planner" else outputs["waypoints"]
        got.append(first[: max(1, int(outputs["length"][0]))] if "length" in outputs else first)
    return got, info


def reference_outputs(exported: Exported, pairs, noises: list[np.ndarray] | None = None) -> list[np.ndarray]:
    """The PyTorch reference on every pair (with its noise, for NoMaD)."""
    if noises is None:
        return [exported.reference(obs, goal) for obs, goal in pairs]
    return [exported.reference(obs, goal, noise) for (obs, goal), noise in zip(pairs, noises, strict=True)]


def check_parity(model_bytes: bytes, exported: Exported, pairs, tolerance: float, where: str,
                 want: list[np.ndarray] | None = None, noises: list[np.ndarray] | None = None) -> dict:
    """Run the exported graph and the PyTorch reference on every pair (``want``: the
    reference's outputs, when already computed; ``noises``: a NoMaD graph's noise, the same on
    both sides); raise DeployError with the numbers unless they agree (|Δ| ≤ tolerance
    everywhere, the same planner argmax)."""
    outputs, info = graph_outputs(model_bytes, pairs, where, noises)
    references = want if want is not None else reference_outputs(exported, pairs, noises)
    worst, mismatched = 0.0, []
    for k, (got, want) in enumerate(zip(outputs, references, strict=True)):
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


@contextlib.contextmanager
def _quiet_root_logger():
    # quantize_dynamic logs on the root logger: a pre-processing advice, and a warning per uint8
    # image input it rightly leaves alone.
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(previous)


def quantize_int8(model_bytes: bytes) -> bytes:
    """The graph with int8 weights in its MatMuls (:data:`INT8_OP_TYPES`), by onnxruntime's
    dynamic quantisation: symmetric int8 weights, one scale per tensor; uint8 activations
    whose scale and zero point are computed on every call. Products of two activations
    (attention's QKᵀ and AV) stay float32 (``MatMulConstBOnly``, onnxruntime's default in this
    mode, set here so that a change of that default cannot change the files).

    The weights use 7 of the 8 bits (``reduce_range``): on x86 CPUs without VNNI (AVX2 only),
    onnxruntime's uint8 × int8 kernels add pairs of products in int16, which saturates with
    full-range weights. The file runs on the robot's CPU, not the exporting one, so it is made
    safe for both: on an AVX2-only AMD EPYC, the shipped world model's median |Δscore| was
    0.022 with full-range weights (the same plan on 44 of 64 pairs) against 0.010 with 7 bits
    (53 of 64); the export's own agreement check measures it on the machine that exports.

    Not pre-processed with ``quant_pre_process``: its symbolic shape inference fails on these
    graphs' reshapes; with that step skipped, pre-processing changed the median |Δscore| by
    under 1 % and the time by 0.5 ms in 22 (tiny-p, 1 thread), within the noise."""
    import onnx
    from onnxruntime.quantization import QuantType, quantize_dynamic

    with tempfile.TemporaryDirectory() as tmp, _quiet_root_logger():
        out = Path(tmp) / "int8.onnx"
        quantize_dynamic(onnx.load_from_string(model_bytes), out, op_types_to_quantize=list(INT8_OP_TYPES),
                         per_channel=False, reduce_range=True, weight_type=QuantType.QInt8,
                         extra_options={"MatMulConstBOnly": True})
        return out.read_bytes()


def plan_agreement(got: list[np.ndarray], want: list[np.ndarray], candidates: np.ndarray) -> dict:
    """How closely planner scores ``got`` (e.g. the int8 graph's) follow ``want`` (PyTorch
    float32's), pair by pair: max and median |Δscore| over every score, the pairs whose plan
    (i*, j*) is the same, and the distance (m) between the two plans' goal poses, the (x, y)
    of candidate i* at step j*, which a flip moves by anything from a neighbouring step to
    the other side of the room."""
    if len(got) != len(want) or not got:
        raise ValueError(f"plan_agreement needs as many score arrays on each side, at least one. Got {len(got)} and {len(want)}")
    h = candidates.shape[1]
    diffs = np.concatenate([np.abs(g.astype(np.float64) - w).ravel() for g, w in zip(got, want)])
    choices = [(divmod(int(np.argmax(g)), h), divmod(int(np.argmax(w)), h)) for g, w in zip(got, want)]
    shifts = np.array([float(np.linalg.norm(candidates[a][:2] - candidates[b][:2])) for a, b in choices])
    same = sum(a == b for a, b in choices)
    return {"pairs": len(got), "max_abs_diff": float(diffs.max()), "median_abs_diff": float(np.median(diffs)),
            "argmax_agree": int(same), "argmax_agree_share": same / len(got),
            "goal_shift_m_mean": float(shifts.mean()), "goal_shift_m_max": float(shifts.max())}


def median_step_m(candidates: np.ndarray) -> float:
    """The candidates' median waypoint step (m): from the robot to the first waypoint, then between waypoints."""
    xy = np.concatenate([np.zeros_like(candidates[:, :1, :2]), candidates[:, :, :2]], axis=1)
    return float(np.median(np.linalg.norm(np.diff(xy, axis=1), axis=-1)))


def check_int8(model_bytes: bytes, pairs, want: list[np.ndarray], max_goal_shift_m: float, where: str) -> dict:
    """The int8 graph's :func:`plan_agreement` with PyTorch's outputs ``want`` on ``pairs``;
    DeployError with every number when the plans' goal poses lie more than
    ``max_goal_shift_m`` (0: half the candidates' median step) from PyTorch's on average.

    Why the goal-pose shift and not the share of identical plans: candidates overlap, so many
    (i, j) end within centimetres of each other and score within int8's error of each other.
    On a tiny LWM trained 3 000 steps on synthetic data (0.2 m steps, 64 test-frame pairs) int8
    kept float32's exact (i*, j*) on only 48 % of the pairs, yet its goal poses lay 0.045 m
    from float32's on average (0.34 m at most); after 300 steps, 73 % and 0.008 m. A floor on
    the share would refuse such files for flips that move the goal by less than a step. Half a
    step on average means the int8 goal lies nearer float32's than the next waypoint along
    the path does: under the resolution at which the candidate set can state a goal at all.
    A quantisation that breaks the scores moves the goal by metres and is refused."""
    got, info = graph_outputs(model_bytes, pairs, where)
    agreement = plan_agreement(got, want, info.candidates)
    step = median_step_m(info.candidates)
    limit = max_goal_shift_m or step / 2
    if agreement["goal_shift_m_mean"] > limit:
        a = agreement
        why = "" if max_goal_shift_m else f" (half the candidates' median step of {step:.3f} m)"
        raise DeployError(
            f"{where}: int8 graph refused: its plan's goal pose lies {a['goal_shift_m_mean']:.3f} m from PyTorch float32's on average "
            f"(up to {a['goal_shift_m_max']:.3f} m) over {a['pairs']} pairs, more than `max_goal_shift_m` {limit:.3f} m{why}; the same "
            f"plan (i*, j*) on {a['argmax_agree']} of {a['pairs']}, max |int8 − PyTorch| score {a['max_abs_diff']:.3g}, median "
            f"{a['median_abs_diff']:.2g}. Export it in float32 (no --quantize), or accept these numbers with a larger --max-goal-shift-m")
    return {**agreement, "max_goal_shift_m": limit, "median_step_m": step, "measured_on": cpu_model()}


def export_onnx(cfg: ExportOnnxConfig) -> dict:
    """Export ``cfg.run`` to ``cfg.out`` after the parity check (and, quantised, its agreement
    check); → what was written and measured."""
    import dataclasses

    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        raise DeployError(f"`export onnx` needs the onnx and onnxruntime packages ({exc}): pip install onnx onnxruntime") from None
    run, out = Path(cfg.run), Path(cfg.out)
    exported = exportable(run, cfg.contact_weight)
    if cfg.quantize != "none" and exported.info.kind != "planner":
        raise ConfigError(f"`quantize {cfg.quantize}` is for LWM world-model runs (planner graphs); {run} is a {exported.info.model} "
                          f"run, whose waypoints have no plan agreement to check the quantised graph by")
    raw = to_onnx(exported.graph, exported.info.image_size, cfg.opset)
    pairs, source = parity_pairs(run, cfg.dataset, cfg.pairs, cfg.seed, exported.info.image_size)
    noises = parity_noise(exported.info, len(pairs), cfg.seed)
    want = reference_outputs(exported, pairs, noises)
    parity = check_parity(with_metadata(raw, exported.info), exported, pairs, cfg.tolerance, str(out), want=want, noises=noises)
    if noises is not None:
        source += f", the same noise on both sides (np.random.default_rng({cfg.seed}))"
    info = dataclasses.replace(exported.info, parity={**parity, "inputs": source})
    graph = raw
    if cfg.quantize == "int8":
        import onnxruntime

        graph = quantize_int8(raw)
        recipe = {"method": "onnxruntime.quantization.quantize_dynamic", "onnxruntime": onnxruntime.__version__,
                  "op_types": list(INT8_OP_TYPES), "weights": "int8 in 7 bits (reduce_range), symmetric, one scale per tensor",
                  "activations": "uint8, scale and zero point computed per call"}
        info = dataclasses.replace(info, precision="int8", format=2, quantization=recipe)
        agreement = check_int8(with_metadata(graph, info), pairs, want, cfg.max_goal_shift_m, str(out))
        info = dataclasses.replace(info, quantization={**recipe, "agreement": {**agreement, "inputs": source}})
    data = with_metadata(graph, info)
    atomic_write_bytes(out, data)
    return {"out": str(out), "kind": info.kind, "model": info.model, "bytes": len(data), "parity": info.parity,
            "precision": info.precision, **({"agreement": info.quantization["agreement"]} if info.quantization else {})}


__all__ = ["DEFAULT_PAIRS", "INT8_OP_TYPES", "ExportOnnxConfig", "NoMaDGraph", "PlannerGraph", "TokenPolicyGraph", "WaypointGraph",
           "check_int8", "check_parity", "export_onnx", "exportable", "graph_outputs", "median_step_m", "parity_noise", "parity_pairs",
           "plan_agreement", "quantize_int8", "reference_outputs", "to_onnx", "with_metadata"]
