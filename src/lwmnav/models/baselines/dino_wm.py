"""DINO-WM baseline (design.md §4): a frozen pretrained encoder and a ViT predictor of its features.

    z_t      = E(o_t)                                   frozen patch tokens [N, De]
    ẑ_{t+1}  = Predictor(z_{t-h+1..t}, a_{t-h+2..t+1})  frame-causal ViT over h frames of tokens
    C_ij     = −MSE(ẑ^i_j, E(o_g))                      planning: roll every candidate out

Each frame's tokens are projected to the predictor width, the embedding of the action that
leaves the frame is concatenated to every token and the result projected back to the width
(DINO-WM's concatenation). Tokens of frame t attend to all tokens of frames ≤ t, so the
output at frame t predicts frame t+1 from the past only, and one teacher-forced pass over a
window of h frames trains every history length 1…h the rollout uses.

Actions are per-step pose changes: the move from step j−1 to step j in the robot frame of
step j−1 (x, y in units of ``action_scale``, θ in radians), not waypoints relative to the
observation. The rollout slides an h-frame window along the sequence; once the observation
leaves the window an observation-relative waypoint would refer to a frame the predictor no
longer sees, whereas the per-step change is what the dynamics of one step depend on, as in
DINO-WM's own per-step actions.

Training (``dino_wm_loss``): MSE between the predicted and the true next-frame features on
ground-truth windows only (no counterfactuals); the encoder never changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.models.baselines.bc import check_images
from lwmnav.models.encoders import EncoderConfig, build_encoder, encoder_width
from lwmnav.models.world_model import Plan, wrap_angle_tensor


@dataclass
class DinoWMConfig:
    """DINO-WM: frozen encoder + frame-causal ViT predictor over patch tokens."""

    encoder: EncoderConfig = field(
        default_factory=lambda: EncoderConfig(frozen=True),
        help="the frozen pretrained observation encoder (weights: its safetensors file; frozen must be true)",
    )
    width: int = field(128, help="width of the predictor")
    depth: int = field(3, help="Transformer layers of the predictor")
    heads: int = field(4, help="attention heads of the predictor")
    ffn: int = field(512, help="feed-forward width of the predictor")
    history: int = field(2, help="frames of history the predictor sees (DINO-WM: 3)")
    action_dim: int = field(16, help="width of the action embedding concatenated to every patch token (DINO-WM: 10)")
    horizon: int = field(16, help="steps H of the candidate sequences the run's candidate set is fitted with")
    action_scale: float = field(0.2, help="metres per unit of network input (the dataset's metric waypoint spacing)")
    chunk_size: int = field(256, help="candidate sequences rolled out per predictor pass when scoring (bounds memory)")
    dropout: float = field(0.0, help="dropout in the predictor")

    def __post_init__(self) -> None:
        if not self.encoder.frozen:
            raise ConfigError(
                "`model.encoder.frozen` must be true for DINO-WM: its targets are the encoder's own features, "
                "and training the encoder on them collapses them. Got false"
            )
        if self.encoder.in_chans != 3:
            raise ConfigError(f"`model.encoder.in_chans` must be 3 for DINO-WM (one frame per pass). Got {self.encoder.in_chans}")
        if self.width < 1 or self.width % self.heads:
            raise ConfigError(f"`model.width` must be a positive multiple of `model.heads`. Got {self.width}, {self.heads}")
        if self.depth < 1 or self.ffn < 1:
            raise ConfigError(f"`model.depth` and `model.ffn` must be ≥ 1. Got {self.depth}, {self.ffn}")
        if self.history < 1:
            raise ConfigError(f"`model.history` must be ≥ 1. Got {self.history}")
        if self.action_dim < 1:
            raise ConfigError(f"`model.action_dim` must be ≥ 1. Got {self.action_dim}")
        if self.horizon < 1:
            raise ConfigError(f"`model.horizon` must be ≥ 1. Got {self.horizon}")
        if self.action_scale <= 0:
            raise ConfigError(f"`model.action_scale` must be > 0. Got {self.action_scale}")
        if self.chunk_size < 1:
            raise ConfigError(f"`model.chunk_size` must be ≥ 1. Got {self.chunk_size}")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"`model.dropout` must be in [0, 1). Got {self.dropout}")


def encoder_tokens(cfg: EncoderConfig) -> int:
    """Patch tokens per image of an encoder (every family here keeps only patch tokens)."""
    patch = 14 if cfg.kind == "dinov2_small" else cfg.patch_size
    return (cfg.image_size // patch) ** 2


def step_actions(waypoints: torch.Tensor) -> torch.Tensor:
    """Waypoints [..., H, 3] relative to the observation → per-step moves [..., H, 3].

    Step j's move is w_j − w_{j−1} expressed in the robot frame of w_{j−1} (w_0 = 0), with
    the yaw change wrapped to [−π, π).
    """
    prev = torch.cat([torch.zeros_like(waypoints[..., :1, :]), waypoints[..., :-1, :]], dim=-2)
    d = waypoints[..., :2] - prev[..., :2]
    c, s = torch.cos(prev[..., 2]), torch.sin(prev[..., 2])
    dtheta = wrap_angle_tensor(waypoints[..., 2] - prev[..., 2])
    return torch.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], dtheta], dim=-1)


def frame_causal_mask(frames: int, tokens: int, device=None) -> torch.Tensor:
    """Additive mask [F·N, F·N]: a token of frame t may attend to the tokens of frames ≤ t."""
    frame = torch.arange(frames * tokens, device=device) // tokens
    return torch.zeros(frames * tokens, frames * tokens, device=device).masked_fill(frame[None, :] > frame[:, None], float("-inf"))


def batch_inputs(obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, bool]:
    """Accept one sample (obs [3, s, s], candidates [M, H, 3]) or a batch; → batched tensors and whether it was one."""
    single = obs.dim() == 3
    if single:
        obs, goal = obs[None], goal[None]
    candidates = candidates.to(obs.device, torch.float32)
    if candidates.dim() == 3:
        candidates = candidates.expand(obs.shape[0], *candidates.shape)
    if candidates.dim() != 4 or candidates.shape[0] != obs.shape[0] or candidates.shape[-1] != 3:
        raise ValueError(f"candidates must be [M, H, 3] or [{obs.shape[0]}, M, H, 3]. Got {list(candidates.shape)}")
    return obs, goal, candidates, single


def plan_from_scores(scores: torch.Tensor, candidates: torch.Tensor) -> Plan:
    """Best (i*, j*) of scores [M, H] over candidates [M, H, 3]: sequence i* truncated at j*."""
    i, j = divmod(int(torch.argmax(scores)), scores.shape[1])
    return Plan(candidates[i, : j + 1], candidates[i, j], scores, i, j)


class DinoWM(nn.Module):
    def __init__(self, cfg: DinoWMConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = build_encoder(cfg.encoder)
        self.feature_dim = encoder_width(cfg.encoder)
        self.tokens = encoder_tokens(cfg.encoder)
        self.project = nn.Linear(self.feature_dim, cfg.width)
        self.action_embed = nn.Linear(3, cfg.action_dim)  # DINO-WM embeds actions linearly
        self.fuse = nn.Linear(cfg.width + cfg.action_dim, cfg.width)
        self.pos = nn.Parameter(torch.zeros(1, cfg.history, self.tokens, cfg.width))
        nn.init.trunc_normal_(self.pos, std=0.02)
        layer = nn.TransformerEncoderLayer(
            cfg.width, cfg.heads, cfg.ffn, dropout=cfg.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.blocks = nn.TransformerEncoder(layer, cfg.depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.width)
        self.head = nn.Linear(cfg.width, self.feature_dim)
        self.register_buffer("mask", frame_causal_mask(cfg.history, self.tokens), persistent=False)

    @property
    def image_size(self) -> int:
        return self.cfg.encoder.image_size

    def train(self, mode: bool = True) -> DinoWM:
        super().train(mode)
        self.encoder.eval()  # frozen: its features must not depend on the training mode either
        return self

    @torch.no_grad()
    def features(self, images: torch.Tensor) -> torch.Tensor:
        """Frozen encoder tokens: images [B, 3, s, s] → [B, N, De]."""
        return self.encoder(images)

    def predict(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """z [S, T, N, De] (T ≤ history frames), actions [S, T, 3] (per-step moves, metres) → next-frame features [S, T, N, De].

        actions[:, t] is the move that leaves frame t; output t predicts frame t+1.
        """
        s, t, n, _ = z.shape
        if t > self.cfg.history:
            raise ValueError(f"the predictor sees at most {self.cfg.history} frames. Got {t}")
        a = torch.cat([actions[..., :2] / self.cfg.action_scale, actions[..., 2:3]], dim=-1)
        a = self.action_embed(a)[:, :, None].expand(s, t, n, self.cfg.action_dim)
        x = self.fuse(torch.cat([self.project(z), a], dim=-1)) + self.pos[:, :t]
        x = self.blocks(x.reshape(s, t * n, -1), mask=self.mask[: t * n, : t * n])
        return self.head(self.norm(x)).reshape(s, t, n, self.feature_dim)

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss (:func:`dino_wm_loss`)."""
        return dino_wm_loss(self, batch)

    def forward(self, frames: torch.Tensor, waypoints: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Teacher-forced pass over a true window.

        frames [B, T+1, 3, s, s] (observation then the next T keyframes), waypoints [B, T, 3]
        (those keyframes' poses in the observation's robot frame) → (predicted, true)
        features of frames 1…T, each [B, T, N, De].
        """
        b, t1 = frames.shape[:2]
        z = self.features(frames.flatten(0, 1)).reshape(b, t1, self.tokens, self.feature_dim)
        return self.predict(z[:, :-1], step_actions(waypoints)), z[:, 1:]

    def rollout(self, z0: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Autoregressive features: z0 [S, N, De], actions [S, H, 3] (per-step moves) → ẑ_1…H [S, H, N, De]."""
        frames = [z0]
        for j in range(actions.shape[1]):
            window = frames[-self.cfg.history :]
            first = j + 1 - len(window)  # frame index of the window's first frame
            frames.append(self.predict(torch.stack(window, dim=1), actions[:, first : j + 1])[:, -1])
        return torch.stack(frames[1:], dim=1)

    @torch.no_grad()
    def score(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """C_ij = −MSE(ẑ^i_j, E(goal)): obs, goal [3, s, s] or [B, 3, s, s], candidates [M, H, 3] or [B, M, H, 3] → [(B,) M, H]."""
        obs, goal, candidates, single = batch_inputs(obs, goal, candidates)
        check_images(obs, goal, self.image_size)
        b, m, h = candidates.shape[:3]
        z = self.features(torch.cat([obs, goal]))  # one encoder pass per image, shared by all candidates
        z0, zg = z[:b], z[b:]
        actions = step_actions(candidates).reshape(b * m, h, 3)
        owner = torch.arange(b, device=obs.device).repeat_interleave(m)
        out = torch.empty(b * m, h, device=obs.device)
        for lo in range(0, b * m, self.cfg.chunk_size):
            idx = owner[lo : lo + self.cfg.chunk_size]
            pred = self.rollout(z0[idx], actions[lo : lo + self.cfg.chunk_size])
            out[lo : lo + len(idx)] = -(pred - zg[idx][:, None]).pow(2).mean(dim=(-2, -1))
        scores = out.reshape(b, m, h)
        return scores[0] if single else scores

    @torch.no_grad()
    def plan(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> Plan:
        """Best (i*, j*) over candidates [M, H, 3] for one observation."""
        return plan_from_scores(self.score(obs, goal, candidates), candidates)


def dino_wm_loss(model: nn.Module, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """MSE to the next frames' frozen features; ``batch`` holds frames [B, T+1, 3, s, s] and waypoints [B, T, 3]."""
    pred, target = model(batch["frames"], batch["waypoints"])
    loss = F.mse_loss(pred.float(), target.float())
    # The loss of the first predicted frame alone is the one-step error the rollout starts with.
    return loss, {"mse_first": float(F.mse_loss(pred[:, 0].float(), target[:, 0].float()).detach())}
