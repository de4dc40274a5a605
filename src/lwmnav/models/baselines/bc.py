"""Behaviour cloning baseline (ViNT/GNM-like, design.md §5), and the context encoder NoMaD shares.

    tokens_o = E_obs(o_t)                      observation alone (3 channels)
    tokens_g = E_goal([o_t ; o_g])             observation and goal stacked (6 channels, GNM's early fusion)
    c        = mean(Transformer([tokens_o + e_obs ; tokens_g + e_goal]))     context vector
    actions  = MLP(c) → H × (Δx, Δy, cos θ, sin θ)      positions cumulated (GNM), yaw normalised
    distance = Linear(MLP(c))                   temporal distance to the goal, in keyframes

Positions are predicted in units of the dataset's metric waypoint spacing (``action_scale``)
and de-normalised to metres by :meth:`BCPolicy.predict`. The encoders come from
:func:`lwmnav.models.encoders.build_encoder`; the context encoder can mask the goal tokens
(NoMaD's goal masking: exploration without a goal).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.models.encoders import SCRATCH_KINDS, EncoderConfig, build_encoder, encoder_width
from lwmnav.models.policy_api import PolicyOutput


# ---------------------------------------------------------------------------------------
# Shared context encoder (BC and NoMaD)


@dataclass
class ContextEncoderConfig:
    """Observation + goal → one context vector (ViNT/NoMaD's encoder, with patch tokens)."""

    encoder: EncoderConfig = field(
        default_factory=EncoderConfig,
        help="image encoder family and size (in_chans is set here: 3 for the observation, 6 for the goal); "
        "its weights file loads into the observation encoder",
    )
    goal_weights: str = field("", help="weights of the 6-channel (observation, goal) encoder, e.g. from `lwmnav train encoder` (relative_pose)")
    goal_kind: str = field("", help="family of the (observation, goal) encoder when it differs from `encoder.kind` (correlation: it fuses the pair through a correlation volume); empty: encoder.kind")
    goal_soft_matches: bool = field(False, help="the (observation, goal) encoder's `soft_matches` (goal_kind correlation)")
    width: int = field(128, help="width of the context Transformer and of the context vector")
    layers: int = field(4, help="Transformer encoder layers over observation and goal tokens (paper: 8)")
    heads: int = field(4, help="attention heads of the context Transformer (paper: 6)")
    ffn: int = field(512, help="feed-forward width of the context Transformer")
    dropout: float = field(0.0, help="dropout in the context Transformer")

    def __post_init__(self) -> None:
        if self.width < 1 or self.layers < 0:
            raise ConfigError(f"`context.width` must be ≥ 1 and `context.layers` ≥ 0. Got {self.width}, {self.layers}")
        if self.width % self.heads:
            raise ConfigError(f"`context.width` must be divisible by `context.heads`. Got {self.width}, {self.heads}")
        if self.goal_kind and self.goal_kind not in SCRATCH_KINDS:  # the pair is stacked: no published checkpoint takes it
            raise ConfigError(f"`context.goal_kind` must be empty (encoder.kind) or one of {', '.join(SCRATCH_KINDS)}. Got {self.goal_kind!r}")
        try:
            self.goal_encoder  # the (observation, goal) encoder's config checks itself
        except ConfigError as exc:
            raise ConfigError(f"`context.goal_kind` / `context.goal_soft_matches`: {exc}") from None
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"`context.dropout` must be in [0, 1). Got {self.dropout}")

    @property
    def goal_encoder(self) -> EncoderConfig:
        """The 6-channel (observation, goal) encoder's config."""
        return dataclasses.replace(self.encoder, kind=self.goal_kind or self.encoder.kind, in_chans=6, weights=self.goal_weights,
                                   soft_matches=self.goal_soft_matches)


class ContextEncoder(nn.Module):
    """Observation tokens and early-fused (observation, goal) tokens through one Transformer.

    ``goal_mask[b] = True`` removes sample ``b``'s goal tokens from attention and pooling, so
    its context depends on the observation only (NoMaD's exploration mode).
    """

    def __init__(self, cfg: ContextEncoderConfig):
        super().__init__()
        self.cfg = cfg
        self.obs_encoder = build_encoder(dataclasses.replace(cfg.encoder, in_chans=3))
        self.goal_encoder = build_encoder(cfg.goal_encoder)
        self.obs_project = nn.Linear(encoder_width(cfg.encoder), cfg.width)
        self.goal_project = nn.Linear(encoder_width(cfg.encoder), cfg.width)
        self.type_embed = nn.Parameter(torch.zeros(2, cfg.width))  # 0: observation token, 1: goal token
        nn.init.trunc_normal_(self.type_embed, std=0.02)
        layer = nn.TransformerEncoderLayer(cfg.width, cfg.heads, cfg.ffn, dropout=cfg.dropout, batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False) if cfg.layers else None
        self.norm = nn.LayerNorm(cfg.width)

    def forward(self, obs: torch.Tensor, goal: torch.Tensor, goal_mask: torch.Tensor | None = None) -> torch.Tensor:
        """obs, goal [B, 3, h, w] (normalised), goal_mask [B] bool (True: ignore the goal) → [B, width]."""
        obs_tokens = self.obs_project(self.obs_encoder(obs)) + self.type_embed[0]
        goal_tokens = self.goal_project(self.goal_encoder(torch.cat([obs, goal], dim=1))) + self.type_embed[1]
        tokens = torch.cat([obs_tokens, goal_tokens], dim=1)
        b, n_obs, n_goal = obs.shape[0], obs_tokens.shape[1], goal_tokens.shape[1]
        if goal_mask is None:
            goal_mask = torch.zeros(b, dtype=torch.bool, device=obs.device)
        # key padding: True = ignored. Observation tokens are never masked, so no row is empty.
        obs_ignored = torch.zeros(b, n_obs, dtype=torch.bool, device=obs.device)
        ignored = torch.cat([obs_ignored, goal_mask.to(obs.device, torch.bool)[:, None].expand(b, n_goal)], dim=1)
        if self.transformer is not None:
            tokens = self.transformer(tokens, src_key_padding_mask=ignored)
        tokens = self.norm(tokens)
        keep = (~ignored).to(tokens.dtype)[..., None]
        return (tokens * keep).sum(dim=1) / keep.sum(dim=1)


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def check_images(obs: torch.Tensor, goal: torch.Tensor | None, size: int) -> None:
    if obs.dim() != 4 or obs.shape[1:] != (3, size, size):
        raise ValueError(f"obs must be [B, 3, {size}, {size}] (normalised, lwmnav.data.loader.to_tensor). Got {list(obs.shape)}")
    if goal is not None and goal.shape != obs.shape:
        raise ValueError(f"goal must have the shape of obs {list(obs.shape)}. Got {list(goal.shape)}")


# ---------------------------------------------------------------------------------------
# BC policy


@dataclass
class BCConfig:
    """ViNT/GNM-like behaviour cloning policy: the next ``horizon`` waypoints and a temporal distance."""

    context: ContextEncoderConfig = field(default_factory=ContextEncoderConfig, help="observation/goal context encoder")
    horizon: int = field(8, help="waypoints predicted (GNM/ViNT/NoMaD: 8)")
    hidden: int = field(256, help="hidden width of the MLP after pooling")
    mlp_layers: int = field(2, help="hidden layers of the MLP after pooling")
    action_scale: float = field(0.2, help="metres per unit of predicted position (the dataset's metric waypoint spacing)")

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ConfigError(f"`horizon` must be ≥ 1. Got {self.horizon}")
        if self.hidden < 1 or self.mlp_layers < 1:
            raise ConfigError(f"`hidden` and `mlp_layers` must be ≥ 1. Got {self.hidden}, {self.mlp_layers}")
        if self.action_scale <= 0:
            raise ConfigError(f"`action_scale` must be > 0. Got {self.action_scale}")


@dataclass
class BCLossConfig:
    """BC's training loss (``BCPolicy.loss``)."""

    distance_weight: float = field(
        0.01, help="λ: weight of the temporal-distance MSE (keyframes²) beside the waypoint MSE (GNM: 1e-2)"
    )

    def __post_init__(self) -> None:
        if self.distance_weight < 0:
            raise ConfigError(f"`loss.distance_weight` must be ≥ 0. Got {self.distance_weight}")


class BCPolicy(nn.Module):
    """``forward`` gives the normalised training outputs; ``predict`` the metric waypoints."""

    def __init__(self, cfg: BCConfig, loss: BCLossConfig | None = None):
        super().__init__()
        self.cfg = cfg
        self.loss_cfg = loss or BCLossConfig()  # what :meth:`loss` trains with; not saved with the weights
        self.context = ContextEncoder(cfg.context)
        self.trunk = mlp([cfg.context.width] + [cfg.hidden] * cfg.mlp_layers)
        self.trunk.append(nn.ReLU(inplace=True))
        self.action_head = nn.Linear(cfg.hidden, cfg.horizon * 4)
        self.distance_head = nn.Linear(cfg.hidden, 1)

    @property
    def image_size(self) -> int:
        return self.cfg.context.encoder.image_size

    def forward(self, obs: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """→ actions [B, H, 4] (cumulated x, y in units of ``action_scale``; unit-norm cos θ, sin θ), distance [B]."""
        h = self.trunk(self.context(obs, goal))
        raw = self.action_head(h).view(-1, self.cfg.horizon, 4)
        xy = torch.cumsum(raw[..., :2], dim=1)  # GNM: the network predicts deltas, positions are their sum
        yaw = F.normalize(raw[..., 2:], dim=-1, eps=1e-6)
        return torch.cat([xy, yaw], dim=-1), self.distance_head(h).squeeze(-1)

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """:func:`bc_loss` on a batch of :class:`lwmnav.data.samples.ActionSamples`."""
        actions, distance = self(batch["obs"], batch["goal"])
        return bc_loss(actions, distance, batch["waypoints"], batch["mask"], batch["gap"], self.cfg.action_scale,
                       self.loss_cfg.distance_weight)

    @torch.no_grad()
    def predict(self, obs: torch.Tensor, goal: torch.Tensor) -> PolicyOutput:
        """obs, goal [B, 3, s, s] → waypoints [B, H, 3] (metres, robot frame), lengths [B] = H."""
        return self.predict_with_distance(obs, goal)[0]

    @torch.no_grad()
    def predict_distance(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Predicted temporal distance from obs to goal, in keyframes: [B]."""
        return self.predict_with_distance(obs, goal)[1]

    @torch.no_grad()
    def predict_with_distance(self, obs: torch.Tensor, goal: torch.Tensor) -> tuple[PolicyOutput, torch.Tensor]:
        """:meth:`predict` and :meth:`predict_distance` from one pass (a navigator wants both every step)."""
        check_images(obs, goal, self.image_size)
        actions, distance = self.forward(obs, goal)
        out = PolicyOutput(decode_actions(actions, self.cfg.action_scale), full_lengths(obs.shape[0], self.cfg.horizon, obs.device))
        return out, distance


def full_lengths(batch: int, horizon: int, device) -> torch.Tensor:
    return torch.full((batch,), horizon, dtype=torch.int64, device=device)


def decode_actions(actions: torch.Tensor, scale: float) -> torch.Tensor:
    """[..., H, 4] normalised (x, y, cos, sin) → [..., H, 3] metric (x, y, θ)."""
    return torch.cat([actions[..., :2] * scale, torch.atan2(actions[..., 3], actions[..., 2])[..., None]], dim=-1)


def action_targets(waypoints: torch.Tensor, scale: float) -> torch.Tensor:
    """[..., H, 3] metric waypoints → [..., H, 4] the space BC regresses in (x/scale, y/scale, cos θ, sin θ)."""
    theta = waypoints[..., 2]
    return torch.stack([waypoints[..., 0] / scale, waypoints[..., 1] / scale, torch.cos(theta), torch.sin(theta)], dim=-1)


def bc_loss(
    actions: torch.Tensor,
    distance: torch.Tensor,
    waypoints: torch.Tensor,
    mask: torch.Tensor,
    gap: torch.Tensor,
    scale: float,
    distance_weight: float,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Masked waypoint MSE + λ·distance MSE.

    actions [B, H, 4] and distance [B] from :meth:`BCPolicy.forward`; waypoints [B, H, 3]
    metric targets, mask [B, H] real steps, gap [B] temporal distance in keyframes.
    """
    err = (actions - action_targets(waypoints, scale)).pow(2).mean(dim=-1)  # [B, H]
    m = mask.to(err.dtype)
    action_loss = (err * m).sum() / m.sum().clamp(min=1.0)
    distance_loss = F.mse_loss(distance, gap.to(distance.dtype))
    loss = action_loss + distance_weight * distance_loss
    return loss, {"action_loss": float(action_loss.detach()), "distance_loss": float(distance_loss.detach())}
