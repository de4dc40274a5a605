"""The ONNX Runtime navigator: a file from ``lwmnav export onnx`` run on a robot's computer.

It needs onnxruntime, numpy and pillow (``pip install lwmnav[deploy]``) and never imports
torch: a test runs this module with torch hidden. The deployment loop::

    from lwmnav.navigate.onnx import OnnxNavigator

    nav = OnnxNavigator("lwm.onnx", intra_op_threads=2)
    nav.reset(goal_image)                # uint8 [H, W, 3]
    while not (answer := nav.act(camera())).stop:
        follow(answer.waypoints[:2])     # float [K, 3] (x, y, yaw), robot frame

A file exported from a run with an arrival rule (``lwmnav calibrate arrival``) carries it: the
planner's graph also returns standing still's exp(−C̄), BC's its distance head, and the
navigator says STOP as the PyTorch one does; the token policy's STOP is its empty sequence.
A NoMaD file's graph also takes the noise of its diffusion steps, which the navigator draws
with numpy (``seed``). The file's graph and metadata are described in :mod:`lwmnav.deploy.runtime`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lwmnav.arrival import ArrivalDecision, ArrivalRule
from lwmnav.deploy.runtime import NOISE_INPUT, fit_image, open_session
from lwmnav.images import check_image
from lwmnav.navigate.api import Answer, Navigator


class OnnxNavigator(Navigator):
    """An exported navigator behind the :class:`lwmnav.navigate.api.Navigator` interface:
    :meth:`reset` with the goal image, then :meth:`act` with each camera image.

    ``intra_op_threads``: onnxruntime's threads for one call (None: one per physical core).
    :attr:`last_scores` keeps a planner's latest selection scores [M, H] and
    :attr:`last_choice` its (i*, j*). :attr:`precision` is "int8" for a file from
    ``export onnx --quantize int8`` (its measured agreement with float32 in
    ``info.quantization["agreement"]``), else "float32".

    ``seed``: a NoMaD file's noise generator, ``np.random.default_rng(seed)``, from which every
    graph call draws its noise [K, 2, H] (standard normal, float32); it is not reseeded by
    :meth:`reset`. ``PolicyNavigator(nomad, seed=seed)`` draws the same noise in the same order,
    so for the same seed the two navigators answer the same waypoints (to the export's parity).
    None: fresh entropy. Files without a noise input ignore it.
    """

    privileged = False

    def __init__(self, path: str | Path | bytes, intra_op_threads: int | None = None, seed: int | None = 0):
        self.session, self.info = open_session(path, intra_op_threads)
        self.noise_rng = None if self.info.noise is None else np.random.default_rng(seed)
        self.path = None if isinstance(path, bytes) else Path(path)
        self.output_names = [o.name for o in self.session.get_outputs()]
        arrival = self.info.arrival or {}
        # a planner's or BC's threshold rule; the token policy's STOP is its own (length 0)
        self.arrival = None if arrival.get("signal") in (None, "stop_token") else ArrivalDecision(
            ArrivalRule(arrival["signal"], float(arrival["threshold"]), int(arrival.get("consecutive", 1))))
        self.stop_token = arrival.get("signal") == "stop_token"
        self._goal: np.ndarray | None = None
        self.last_scores: np.ndarray | None = None
        self.last_choice: tuple[int, int] | None = None

    @property
    def image_size(self) -> int:
        return self.info.image_size

    @property
    def precision(self) -> str:
        return self.info.precision

    @property
    def quantized(self) -> bool:
        return self.info.precision != "float32"

    def prepare(self, image: np.ndarray, what: str = "image") -> np.ndarray:
        """A camera image as the graph takes it: uint8 [S, S, 3]."""
        return fit_image(check_image(image, what), self.info.image_size, self.info.crop_aspect)

    def reset(self, goal_image: np.ndarray) -> None:
        self._goal = self.prepare(goal_image, "goal_image")
        self.last_scores = self.last_choice = None
        if self.arrival is not None:
            self.arrival.reset()

    def outputs(self, image: np.ndarray) -> dict[str, np.ndarray]:
        """The graph's outputs for the current view, by name."""
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        feed = {"observation": self.prepare(image), "goal": self._goal}
        if self.noise_rng is not None:
            feed[NOISE_INPUT] = self.noise_rng.standard_normal(self.info.noise_shape, dtype=np.float32)
        return dict(zip(self.output_names, self.session.run(None, feed)))

    def run(self, image: np.ndarray) -> np.ndarray:
        """The graph's main output for the current view: scores [M, H] or the real waypoints [K, 3]."""
        out = self.outputs(image)
        if self.info.kind == "planner":
            return out["scores"]
        return out["waypoints"][: max(1, int(out["length"][0]))] if "length" in out else out["waypoints"]

    def act(self, image: np.ndarray) -> Answer:
        out = self.outputs(image)
        signal = out.get("still_distance", out.get("distance"))
        distance = None if signal is None else float(signal.reshape(-1)[0])
        if self.arrival is not None and self.arrival.update(distance):
            return Answer.halt(distance)
        if self.info.kind == "waypoints":
            length = int(out["length"][0]) if "length" in out else len(out["waypoints"])
            if length == 0 and self.stop_token:
                return Answer.halt()
            return Answer(out["waypoints"][: max(1, length)].astype(np.float64), False, distance)
        scores = self.last_scores = out["scores"]
        i, j = divmod(int(np.argmax(scores)), scores.shape[1])
        self.last_choice = (i, j)
        return Answer(self.info.candidates[i, : j + 1].astype(np.float64), False, distance)


__all__ = ["OnnxNavigator"]
