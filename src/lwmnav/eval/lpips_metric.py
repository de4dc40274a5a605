"""LPIPS between the robot's views and the goal image (design.md §7; the paper's real-robot table).

The ``lpips`` package ships its calibrated linear layers inside its wheel; only the backbone
(torchvision's ImageNet AlexNet) would be downloaded at run time. Nothing here downloads: the
network is built with a random trunk (``pnet_rand=True``) and the user's AlexNet state dict,
a file saved from ``torchvision.models.alexnet(weights="IMAGENET1K_V1").state_dict()``, is
loaded into it. Every convolution of ``features.*`` must be in the file with its shape;
``classifier.*`` (the ImageNet head LPIPS does not use) may be there too and is ignored.
"""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from lwmnav.errors import EncoderWeightsError

#: AlexNet's two max-pools need at least this many pixels; smaller images are upsampled to it
MIN_SIDE = 32


def _read_state(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: LPIPS backbone file not found (a torchvision AlexNet state dict; weights are never downloaded)")
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, OSError, EOFError, ValueError) as exc:
        raise EncoderWeightsError(
            f"{path}: not a readable LPIPS backbone (expected a torchvision AlexNet state dict saved with torch.save or "
            f"safetensors): {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        ) from None
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise EncoderWeightsError(f"{path}: not an LPIPS backbone: expected a state dict of tensors (torchvision AlexNet), "
                                  f"got {type(state).__name__}")
    return state


def load_alexnet_backbone(model: torch.nn.Module, path: str | Path) -> None:
    """Load a torchvision AlexNet state dict (``features.{i}.weight``/``.bias``) into the
    trunk of an ``lpips.LPIPS(net="alex")``, strictly: one error names the file and every
    missing, unexpected or wrongly shaped key."""
    path = Path(path)
    state = _read_state(path)
    # lpips keeps torchvision's layer indices inside its slices: net.slice{s}.{i} is features.{i}
    own = {k: v for k, v in model.state_dict().items() if k.startswith("net.")}
    by_feature = {"features." + k.split(".", 2)[2]: k for k in own}
    missing = [k for k in by_feature if k not in state]
    unexpected = [k for k in state if k not in by_feature and not k.startswith("classifier.")]
    shapes = [f"{k}: file {tuple(state[k].shape)} vs AlexNet {tuple(own[ours].shape)}"
              for k, ours in by_feature.items() if k in state and state[k].shape != own[ours].shape]
    if missing or unexpected or shapes:
        parts = [f"missing {missing[:8]}" if missing else "", f"unexpected {unexpected[:8]}" if unexpected else "",
                 f"wrong shape {shapes[:4]}" if shapes else ""]
        raise EncoderWeightsError(
            f"{path}: not a torchvision AlexNet state dict for the LPIPS backbone: " + "; ".join(p for p in parts if p)
            + " (save one with torch.save(torchvision.models.alexnet(weights='IMAGENET1K_V1').state_dict(), FILE))"
        )
    model.load_state_dict({ours: state[k] for k, ours in by_feature.items()}, strict=False)


class LpipsMetric:
    """LPIPS (AlexNet, v0.1, the package's calibrated linear layers) between uint8 images."""

    def __init__(self, backbone: str | Path, device: str = "cpu", batch: int = 64):
        import lpips

        with warnings.catch_warnings():  # lpips passes torchvision's deprecated `pretrained=False`
            warnings.simplefilter("ignore", UserWarning)
            model = lpips.LPIPS(net="alex", pnet_rand=True, verbose=False)
        load_alexnet_backbone(model, backbone)
        self.model = model.to(device).eval()
        self.device = device
        self.batch = batch
        self.backbone = str(backbone)

    def _tensor(self, images: Sequence[np.ndarray], size: tuple[int, int]) -> torch.Tensor:
        x = torch.from_numpy(np.stack([np.asarray(im) for im in images])).permute(0, 3, 1, 2).float().div(127.5).sub(1.0)
        x = x.to(self.device)
        if tuple(x.shape[-2:]) != size:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
        return x

    @torch.no_grad()
    def distances(self, images: Sequence[np.ndarray], reference: np.ndarray) -> np.ndarray:
        """LPIPS of each uint8 [H, W, 3] image to ``reference``, at the reference's size
        (upsampled so the short side is at least :data:`MIN_SIDE`)."""
        h, w = reference.shape[:2]
        scale = max(1.0, MIN_SIDE / min(h, w))
        size = (round(h * scale), round(w * scale))
        ref = self._tensor([reference], size)
        out = []
        for i in range(0, len(images), self.batch):
            chunk = self._tensor(images[i : i + self.batch], size)
            out.append(self.model(chunk, ref.expand(len(chunk), -1, -1, -1)).flatten().cpu())
        return torch.cat(out).numpy().astype(np.float64) if out else np.zeros(0)

    def min_distance(self, images: Sequence[np.ndarray], reference: np.ndarray) -> float:
        """The smallest LPIPS of any of ``images`` to ``reference`` (the paper's per-episode value)."""
        if not len(images):
            raise ValueError("min_distance needs at least one image")
        return float(self.distances(images, reference).min())


__all__ = ["LpipsMetric", "MIN_SIDE", "load_alexnet_backbone"]
