"""The ONNX Runtime navigator: a file from ``lwmnav export onnx`` run on a robot's computer.

It needs onnxruntime, numpy and pillow (``pip install lwmnav[deploy]``) and never imports
torch: a test runs this module with torch hidden. The deployment loop::

    from lwmnav.navigate.onnx import OnnxNavigator

    nav = OnnxNavigator("lwm.onnx", intra_op_threads=2)
    nav.reset(goal_image)                # uint8 [H, W, 3]
    while not (answer := nav.act(camera())).stop:
        follow(answer.waypoints[:2])     # float [K, 3] (x, y, yaw), robot frame

The file's graph and metadata are described in :mod:`lwmnav.deploy.runtime`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lwmnav.deploy.runtime import fit_image, open_session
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
    """

    privileged = False

    def __init__(self, path: str | Path | bytes, intra_op_threads: int | None = None):
        self.session, self.info = open_session(path, intra_op_threads)
        self.path = None if isinstance(path, bytes) else Path(path)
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

    def run(self, image: np.ndarray) -> np.ndarray:
        """The graph's output for the current view: scores [M, H] or the real waypoints [K, 3]."""
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        outputs = self.session.run(None, {"observation": self.prepare(image), "goal": self._goal})
        return outputs[0] if len(outputs) == 1 else outputs[0][: max(1, int(outputs[1][0]))]

    def act(self, image: np.ndarray) -> Answer:
        out = self.run(image)
        if self.info.kind == "waypoints":
            return Answer(out.astype(np.float64))
        self.last_scores = out
        i, j = divmod(int(np.argmax(out)), out.shape[1])
        self.last_choice = (i, j)
        return Answer(self.info.candidates[i, : j + 1].astype(np.float64))


__all__ = ["OnnxNavigator"]
