"""The relative-pose pretrainer (design.md §2): the world model's early-fusion encoder with a
head regressing the goal's relative pose, trained by ``lwmnav train encoder`` on half A's
frame pairs. Its encoder starts the world model, the LWM policy and BC.

With ``cross_view_layers`` it is the later fusion of the world model's ``cross_view`` goal
prompting instead (CroCo's decoder idea): one 3-channel encoder reads each image apart, and
the observation's tokens attend to the goal's through cross-view blocks before the pose head.
Its ``project`` and ``cross_view`` modules are named and shaped as the world model's, so a
``cross_view`` world model starts from them (``model.cross_view_weights``).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from lwmnav.models.encoders import EncoderConfig, build_encoder, encoder_width
from lwmnav.models.policy_api import PolicyOutput

#: the modules a cross-view pretrainer hands to a cross_view world model (their state-dict prefixes)
CROSS_VIEW_MODULES = ("project", "cross_view")


class PosePretrainer(nn.Module):
    """Early-fusion encoder + MLP on its mean-pooled tokens → (x, y, cos θ, sin θ).

    It is also a :class:`lwmnav.models.policy_api.WaypointPolicy` (:meth:`predict`): the
    straight line to its goal-pose estimate. ``eval policy`` scores that estimate with the
    world models' PE/OE on the same samples (how good the encoder a world model starts from
    is on its own), and ``eval nav --navigators policy:ENCODER_RUN`` drives towards it.
    """

    #: spacing (m) of the waypoints :meth:`predict` puts on the line to the estimated goal
    waypoint_spacing_m: float = 0.2

    def __init__(self, encoder: EncoderConfig, cross_view_layers: int = 0, width: int = 128, heads: int = 4, ffn: int = 512):
        super().__init__()
        self.cfg = encoder
        self.encoder = build_encoder(encoder)
        self.cross_view_layers = cross_view_layers
        if cross_view_layers:
            from lwmnav.models.world_model import CandidateDecoder  # the world model's own blocks

            self.project = nn.Linear(encoder_width(encoder), width)
            self.cross_view = CandidateDecoder(width, heads, ffn, cross_view_layers, 0.0, causal=False)
        pooled = width if cross_view_layers else encoder.width
        self.head = nn.Sequential(nn.LayerNorm(pooled), nn.Linear(pooled, 2 * pooled), nn.GELU(), nn.Linear(2 * pooled, 4))

    @property
    def image_size(self) -> int:
        return self.cfg.image_size

    def forward(self, image: torch.Tensor, view: torch.Tensor) -> torch.Tensor:
        if not self.cross_view_layers:
            return self.head(self.encoder(torch.cat([image, view], dim=1)).mean(dim=1))
        obs, goal = self.project(self.encoder(image)), self.project(self.encoder(view))
        return self.head(self.cross_view(obs[:, None], goal)[:, 0].mean(dim=1))

    def cross_view_state(self) -> dict[str, torch.Tensor]:
        """The cross-view modules' weights under the world model's names (``project.*``, ``cross_view.*``)."""
        if not self.cross_view_layers:
            raise ValueError("an early-fusion pose pretrainer has no cross-view blocks")
        return {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items() if k.split(".", 1)[0] in CROSS_VIEW_MODULES}

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Smooth-L1 on the relative position, MSE on (cos θ, sin θ) of :class:`lwmnav.data.samples.PosePairs`."""
        pred, target = self(batch["image"], batch["view"]), batch["pose"]
        xy = nn.functional.smooth_l1_loss(pred[:, :2], target[:, :2])
        yaw = nn.functional.mse_loss(pred[:, 2:], target[:, 2:])
        return xy + yaw, {"xy_error_m": float(torch.linalg.norm(pred[:, :2] - target[:, :2], dim=1).mean().detach())}

    @torch.no_grad()
    def predict(self, obs: torch.Tensor, goal: torch.Tensor) -> PolicyOutput:
        """Waypoints every ``waypoint_spacing_m`` on the straight line to the estimated goal
        position, facing along it; the last is the estimated goal pose (its yaw included)."""
        out = self.forward(obs, goal)
        xy, yaw = out[:, :2], torch.atan2(out[:, 3], out[:, 2])
        dist = torch.linalg.norm(xy, dim=1)
        lengths = torch.ceil(dist / self.waypoint_spacing_m).clamp(min=1).long()
        k = int(lengths.max())
        frac = (torch.arange(1, k + 1, dtype=out.dtype, device=out.device)[None] / lengths[:, None]).clamp(max=1.0)
        points = frac[..., None] * xy[:, None]
        heading = torch.atan2(xy[:, 1], xy[:, 0])[:, None].expand(-1, k).clone()
        last = (lengths - 1)[:, None]
        heading.scatter_(1, last, yaw[:, None])
        return PolicyOutput(torch.cat([points, heading[..., None]], dim=-1), lengths)


def load_cross_view_weights(model: nn.Module, path: str | Path) -> None:
    """A cross_view world model's ``project`` and ``cross_view`` from a cross-view pose
    pretraining's file (``cross_view.safetensors``): every tensor of both, of the same shapes."""
    from safetensors.torch import load_file

    from lwmnav.config import ConfigError

    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: cross-view weights file not found (model.cross_view_weights; `lwmnav train encoder "
                                "--pretrain.cross-view-layers N` writes cross_view.safetensors)")
    state = load_file(str(path))
    own = {k: v for k, v in model.state_dict().items() if k.split(".", 1)[0] in CROSS_VIEW_MODULES}
    wrong = sorted(set(own) ^ set(state)) + sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if wrong:
        cfg = model.cfg
        raise ConfigError(f"{path}: cross-view weights do not fit this world model (width {cfg.width}, heads {cfg.heads}, "
                          f"ffn {cfg.ffn}, cross_view_layers {cfg.cross_view_layers}): {wrong[:4]}")
    model.load_state_dict(state, strict=False)


__all__ = ["CROSS_VIEW_MODULES", "PosePretrainer", "load_cross_view_weights"]
