"""The ONNX Runtime side of deployment: opening a file from ``lwmnav export onnx`` on a robot's computer.

It needs onnxruntime, numpy and pillow (``pip install lwmnav[deploy]``) and never imports
torch: a test runs this module with torch hidden. The navigator that runs a file on a robot
is :class:`lwmnav.navigate.onnx.OnnxNavigator`, torch-free as well.

An exported file is one ONNX graph with its weights and, under the metadata key ``lwmnav``,
the JSON the runtime needs (:class:`ExportInfo`): what the graph returns, the input size
and crop, and a planner's candidate set. The graph takes the two images as uint8
[S, S, 3] and normalises them itself; here they are only centre-cropped and resized, exactly
as :func:`lwmnav.data.loader.fit_image` prepares training frames.

A file from ``lwmnav export onnx --quantize int8`` holds the planner graph with its matrix
weights in int8 (onnxruntime's dynamic quantisation): ``precision`` "int8" in its metadata,
which :attr:`OnnxNavigator.precision` reports, and the agreement with PyTorch float32 that the
export measured under ``quantization``. Such files are metadata format 2, so that an lwmnav
that knows only format 1 refuses them instead of taking them for float32.

Two kinds of graph:

* ``planner`` (the LWM world model): selection scores [M, H] of the fixed candidate set, the
  compatibility C or, with an event head, C + λ·log(1 − p + ε). :meth:`OnnxNavigator.act`
  returns candidate i* up to step j*, the argmax, as ``WorldModel.plan`` does.
* ``waypoints`` (BC, the LWM token policy, NoMaD): the waypoints [K, 3] themselves (the token
  policy's greedy decoding unrolled in the graph, with the count of real ones).

A NoMaD graph has a third input, ``noise`` (float32, the shape its metadata's ``noise`` states:
[K, 2, H], standard normal): its K diffusion steps are unrolled in the graph, and the noise
is the only randomness, which the runtime draws with numpy. Such files are metadata format 3:
an lwmnav that reads ≤ 2 refuses them instead of feeding a graph two inputs of three.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lwmnav.errors import LwmnavError
from lwmnav.images import check_image, crop_and_resize

METADATA_KEY = "lwmnav"
#: Newest metadata layout this lwmnav reads; a file of a newer one is refused, not misread.
#: 1: float32 graphs. 2: quantised graphs (``precision``, ``quantization``); float32 files are
#: still written as 1, so that older runtimes keep reading them. 3: graphs with a ``noise``
#: input (NoMaD; its metadata's ``noise``), which a runtime of format ≤ 2 could not feed.
FORMAT_VERSION = 3
#: The first format each feature needs: a file of an older format that has it is malformed.
NOISE_FORMAT = 3
KINDS = ("planner", "waypoints")
PRECISIONS = ("float32", "int8")
INPUT_NAMES = ("observation", "goal")
NOISE_INPUT = "noise"  # a NoMaD graph's third input
#: What each kind of graph returns; a waypoints graph of the LWM token policy also says how many
#: of its waypoints are real (``length`` [1]), the rest repeating the last one.
#: With an arrival decision (``arrival`` in the metadata) a planner also returns standing still's
#: exp(−C̄) (``still_distance`` [1]) and BC its distance head (``distance`` [1]); the token
#: policy's STOP is ``length`` 0.
OUTPUT_NAMES = {"planner": (["scores"], ["scores", "still_distance"]),
                "waypoints": (["waypoints"], ["waypoints", "length"], ["waypoints", "distance"])}
ARRIVAL_SIGNALS = {"still_distance": "still_compatibility", "distance": "distance_head", "length": "stop_token"}


class DeployError(LwmnavError, ValueError):
    """An exported navigator file is unreadable, not written by ``lwmnav export onnx``, or its
    graph disagrees with its own metadata; or an export failed its parity check."""


@dataclass(frozen=True)
class ExportInfo:
    """What the runtime needs besides the graph (stored as JSON in the ONNX metadata)."""

    kind: str  # planner | waypoints
    model: str  # lwm | bc: the model family that was exported
    image_size: int  # S: the graph's inputs are uint8 [S, S, 3]
    crop_aspect: float | None  # width/height to centre-crop to before resizing (None: no crop)
    mean: tuple[float, float, float]  # the normalisation inside the graph (recorded, not applied here)
    std: tuple[float, float, float]
    action_scale: float  # metres per unit of network input
    candidates: np.ndarray | None = None  # planner: [M, H, 3] metres/radians, float32 values
    contact_weight: float | None = None  # planner with an event head: λ baked into its scores
    source: str = ""  # the run folder it was exported from
    parity: dict[str, Any] = field(default_factory=dict)  # what the export's parity check of the float32 graph measured
    precision: str = "float32"  # float32 | int8: the graph's matrix weights
    quantization: dict[str, Any] = field(default_factory=dict)  # int8: how it was quantised and its measured agreement with PyTorch
    format: int = 1  # 2 for quantised graphs, 3 for graphs with a noise input (see FORMAT_VERSION)
    arrival: dict[str, Any] | None = None  # the arrival rule: {signal, threshold, consecutive} or {signal: stop_token}; None: never stops
    noise: dict[str, Any] | None = None  # NoMaD: its noise input, {shape: [K, 2, H], dtype, distribution, …}; None: no noise input

    def to_json(self) -> str:
        data = asdict(self)
        data["candidates"] = None if self.candidates is None else np.asarray(self.candidates, dtype=np.float32).tolist()
        return json.dumps(data)

    @classmethod
    def from_json(cls, text: str, where: str) -> "ExportInfo":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DeployError(f"{where}: metadata '{METADATA_KEY}' is not JSON ({exc})") from None
        if not isinstance(data, dict):
            raise DeployError(f"{where}: metadata '{METADATA_KEY}' must be a JSON object. Got {type(data).__name__}")
        version = data.get("format")
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise DeployError(f"{where}: metadata format {version!r}; this lwmnav reads format ≤ {FORMAT_VERSION} (upgrade lwmnav)")
        if data.get("kind") not in KINDS:
            raise DeployError(f"{where}: metadata field `kind` must be one of {list(KINDS)}. Got {data.get('kind')!r}")
        missing = [k for k in ("model", "image_size", "crop_aspect", "mean", "std", "action_scale") if k not in data]
        if missing:
            raise DeployError(f"{where}: metadata lacks the field(s) {missing}")
        size = data["image_size"]
        if not isinstance(size, int) or size < 1:
            raise DeployError(f"{where}: metadata field `image_size` must be a positive integer. Got {size!r}")
        crop = data["crop_aspect"]
        if crop is not None and not (isinstance(crop, (int, float)) and crop > 0):
            raise DeployError(f"{where}: metadata field `crop_aspect` must be null or a positive number. Got {crop!r}")
        precision = data.get("precision", "float32")
        if precision not in PRECISIONS:
            raise DeployError(f"{where}: metadata field `precision` must be one of {list(PRECISIONS)}. Got {precision!r}")
        if precision != "float32" and version < 2:
            raise DeployError(f"{where}: metadata format {version} with `precision` {precision}; quantised graphs are format 2")
        candidates = data.get("candidates")
        if data["kind"] == "planner":
            try:
                candidates = np.asarray(candidates, dtype=np.float32)
            except (TypeError, ValueError):
                raise DeployError(f"{where}: metadata field `candidates` must be a [M, H, 3] array of numbers") from None
            if candidates.ndim != 3 or candidates.shape[-1] != 3 or candidates.size == 0 or not np.isfinite(candidates).all():
                raise DeployError(f"{where}: metadata field `candidates` must be a finite [M, H, 3] array. Got shape {list(candidates.shape)}")
        else:
            candidates = None
        arrival = data.get("arrival")
        if arrival is not None and not (isinstance(arrival, dict) and arrival.get("signal") in ARRIVAL_SIGNALS.values()
                                        and (arrival["signal"] == "stop_token" or isinstance(arrival.get("threshold"), (int, float)))):
            raise DeployError(f"{where}: metadata field `arrival` must be null or {{signal, threshold, consecutive}} with signal one of "
                              f"{sorted(ARRIVAL_SIGNALS.values())}. Got {arrival!r}")
        noise = data.get("noise")
        if noise is not None:
            shape = noise.get("shape") if isinstance(noise, dict) else None
            if not (isinstance(shape, list) and shape and all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape)):
                raise DeployError(f"{where}: metadata field `noise` must be null or {{shape: [K, 2, H] of positive integers, …}}. Got {noise!r}")
            if version < NOISE_FORMAT:
                raise DeployError(f"{where}: metadata format {version} with a `noise` input; graphs with a noise input are format {NOISE_FORMAT}")
            if data["kind"] != "waypoints":
                raise DeployError(f"{where}: metadata field `noise` on a {data['kind']} graph; only waypoints graphs (NoMaD) take noise")
        return cls(
            kind=data["kind"], model=str(data["model"]), image_size=size, crop_aspect=None if crop is None else float(crop),
            mean=tuple(data["mean"]), std=tuple(data["std"]), action_scale=float(data["action_scale"]),
            candidates=candidates, contact_weight=data.get("contact_weight"), source=str(data.get("source", "")),
            parity=dict(data.get("parity") or {}), precision=precision, quantization=dict(data.get("quantization") or {}),
            format=version, arrival=arrival, noise=None if noise is None else dict(noise),
        )

    @property
    def noise_shape(self) -> tuple[int, ...] | None:
        """The shape of the graph's noise input (NoMaD), None without one."""
        return None if self.noise is None else tuple(self.noise["shape"])


def session_options(intra_op_threads: int | None = None):
    """ORT_ENABLE_ALL graph optimisations (constant folding of the precomputed candidate
    tokens, fused attention and layer norms), sequential execution; ``intra_op_threads``
    None leaves onnxruntime's default (one per physical core)."""
    import onnxruntime as ort

    if intra_op_threads is not None and intra_op_threads < 1:
        raise DeployError(f"intra_op_threads must be ≥ 1 (or None for onnxruntime's default). Got {intra_op_threads}")
    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.inter_op_num_threads = 1
    if intra_op_threads is not None:
        so.intra_op_num_threads = int(intra_op_threads)
    return so


def open_session(model: str | Path | bytes, intra_op_threads: int | None = None, where: str | None = None):
    """An onnxruntime session of an exported file (a path, or the file's bytes) and its
    :class:`ExportInfo`, after checking that the graph's inputs and output are those the
    metadata describes."""
    import onnxruntime as ort

    if isinstance(model, bytes):
        where = where or "exported model"
        source: Any = model
    else:
        path = Path(model)
        where = where or str(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such ONNX file")
        source = str(path)
    try:
        session = ort.InferenceSession(source, session_options(intra_op_threads), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own pybind types (InvalidProtobuf, Fail, …) for unreadable files
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DeployError(f"{where}: not a readable ONNX model ({first})") from None
    props = session.get_modelmeta().custom_metadata_map
    if METADATA_KEY not in props:
        raise DeployError(f"{where}: no '{METADATA_KEY}' metadata: not a navigator written by `lwmnav export onnx`")
    info = ExportInfo.from_json(props[METADATA_KEY], where)
    _check_signature(session, info, where)
    return session, info


def _check_signature(session, info: ExportInfo, where: str) -> None:
    s = info.image_size
    inputs = {i.name: i for i in session.get_inputs()}
    expected = [*INPUT_NAMES, NOISE_INPUT] if info.noise is not None else list(INPUT_NAMES)
    if sorted(inputs) != sorted(expected):
        why = f"its metadata's `noise` {info.noise_shape}" if info.noise is not None else "no `noise` in its metadata"
        raise DeployError(f"{where}: graph inputs {sorted(inputs)}; an lwmnav navigator with {why} takes {expected}")
    if info.noise is not None:
        spec = inputs[NOISE_INPUT]
        if spec.type != "tensor(float)" or list(spec.shape) != list(info.noise_shape):
            raise DeployError(f"{where}: graph input '{NOISE_INPUT}' is {spec.type} {list(spec.shape)}; the metadata's `noise` "
                              f"needs tensor(float) {list(info.noise_shape)}")
    for name in INPUT_NAMES:
        spec = inputs[name]
        if spec.type != "tensor(uint8)" or list(spec.shape) != [s, s, 3]:
            raise DeployError(f"{where}: graph input '{name}' is {spec.type} {list(spec.shape)}; the metadata's "
                              f"image_size {s} needs tensor(uint8) {[s, s, 3]}")
    outputs = session.get_outputs()
    names = [o.name for o in outputs]
    if names not in OUTPUT_NAMES[info.kind]:
        wanted = " or ".join(str(n) for n in OUTPUT_NAMES[info.kind])
        raise DeployError(f"{where}: graph outputs {names}; a {info.kind} graph returns {wanted}")
    # the arrival output a graph has beside its main one (a token policy's length is STOP only with a STOP token)
    stated = (info.arrival or {}).get("signal")
    extra = names[1] if len(names) > 1 else None
    signal = None if extra is None or (extra == "length" and stated != "stop_token") else ARRIVAL_SIGNALS[extra]
    if signal != stated:
        raise DeployError(f"{where}: graph outputs {names} but the metadata's arrival rule reads {stated!r}")
    shape = list(outputs[0].shape)
    if info.kind == "planner":
        expected = list(info.candidates.shape[:2])
        if shape != expected:
            raise DeployError(f"{where}: graph output 'scores' is {shape}; the metadata's candidate set needs [M, H] = {expected}")
    elif len(shape) != 2 or shape[1] != 3:
        raise DeployError(f"{where}: graph output 'waypoints' is {shape}; expected [K, 3]")


def fit_image(image: np.ndarray, size: int, crop_aspect: float | None = None) -> np.ndarray:
    """uint8 [H, W, 3] centre-cropped to ``crop_aspect`` and bilinearly resized to [size, size, 3]:
    :func:`lwmnav.images.crop_and_resize`, the same pixels as the training frames."""
    from PIL import Image

    return np.array(crop_and_resize(Image.fromarray(np.ascontiguousarray(image)), (size, size), crop_aspect), dtype=np.uint8)


__all__ = ["DeployError", "ExportInfo", "FORMAT_VERSION", "NOISE_FORMAT", "NOISE_INPUT", "PRECISIONS", "check_image", "fit_image", "open_session", "session_options"]
