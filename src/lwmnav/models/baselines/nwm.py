"""NWM baseline, scaled down (design.md §4): a conditional diffusion transformer (CDiT) over pixels.

    x_k       : the target frame k keyframes ahead, pixels in [−1, 1], patchified
    ctx       = PatchEmbed(o_t) + pos                    the context frame's tokens
    c         = Emb(diffusion step) + Emb(w_k) + Emb(k)  w_k = (x, y, θ) relative to o_t
    ε̂         = CDiT(x_k,noisy | ctx, c)               per block: self-attention over the target's
                                                         tokens, cross-attention to ctx, MLP; every
                                                         part modulated by c through adaLN-Zero

As in NWM, generation is not autoregressive: the frame at waypoint w_ij comes straight from
the observation, conditioned on the time offset j. NWM's full model (CDiT-XL, 1B parameters,
4 context frames, a VAE latent space) is out of reach on a CPU; this one keeps the structure
at a few million parameters, generates pixels at ``image_size`` directly and has one
context frame (the scoring interface gives the current observation only).

Training (``nwm_loss``): DDPM ε-prediction with diffusers' ``DDPMScheduler``; sampling with
diffusers' ``DDIMScheduler`` (η = 0, ``sampling_steps`` steps, trailing spacing so the first
step starts from pure noise).

Planning: C_ij = −distance(generated frame at w_ij, goal). The paper ranks by LPIPS; planning here does
not (LPIPS needs backbone weights a user supplies; ``eval nav --lpips-backbone`` measures it
to the goal image), so the distance is the MSE between mean-pooled tokens of the project's frozen pretrained encoder
(``distance: encoder``) or pixel MSE (``distance: pixel``). Generating a frame costs
``sampling_steps`` network passes, so only the steps in ``score_steps`` (default: every
``score_every``-th step and the last) are generated; every other step scores −inf, so that
argmax never picks it. The starting noise of the sampler is drawn once per call from a
generator seeded with ``seed`` and shared by every sample and candidate at a scored step:
the same inputs give the same scores, and candidates are compared on the same noise, so
their scores differ by what the actions change, not by the draw.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD
from lwmnav.models.baselines.bc import check_images
from lwmnav.models.baselines.dino_wm import batch_inputs, plan_from_scores
from lwmnav.models.baselines.nomad import step_embedding
from lwmnav.models.encoders import EncoderConfig, build_encoder
from lwmnav.models.world_model import Plan

FREQUENCY_DIM = 256  # sinusoidal features per conditioning scalar before its MLP (DiT's choice)


@dataclass
class NWMConfig:
    """Scaled-down NWM: a CDiT generating the frame at a waypoint from the observation."""

    image_size: int = field(64, help="square size of the context and generated frames (the evaluator resizes to it)")
    patch_size: int = field(8, help="pixels per patch side: image_size/patch_size squared tokens per frame")
    width: int = field(128, help="width of the CDiT")
    depth: int = field(4, help="CDiT blocks")
    heads: int = field(4, help="attention heads")
    ffn: int = field(512, help="feed-forward width")
    horizon: int = field(16, help="largest time offset trained and scored: the steps H of the candidate set")
    action_scale: float = field(0.2, help="metres per unit of network input (the dataset's metric waypoint spacing)")
    train_timesteps: int = field(1000, help="diffusion steps of the training noise schedule (DiT/NWM: 1000)")
    beta_schedule: Literal["linear", "scaled_linear", "squaredcos_cap_v2"] = field("linear", help="DDPM noise schedule (DiT/NWM: linear)")
    sampling_steps: int = field(10, help="DDIM steps per generated frame when scoring (cost is linear in it)")
    score_every: int = field(4, help="generate every `score_every`-th step and the last (unless score_steps lists them)")
    score_steps: tuple[int, ...] = field((), help="1-based steps j to generate and score (empty: every `score_every`-th and the last)")
    score_chunk: int = field(128, help="frames generated per network pass when scoring (bounds memory)")
    seed: int = field(0, help="seed of the sampling noise (the same inputs give the same scores)")
    distance: Literal["auto", "pixel", "encoder"] = field(
        "auto", help="score distance: pixel MSE, or MSE of mean-pooled frozen encoder tokens (auto: encoder when distance_encoder.weights names a file)"
    )
    distance_encoder: EncoderConfig = field(
        default_factory=lambda: EncoderConfig(frozen=True),
        help="the frozen pretrained encoder of the feature distance (always frozen; weights: its safetensors file)",
    )

    def __post_init__(self) -> None:
        if self.patch_size < 1 or self.image_size % self.patch_size:
            raise ConfigError(f"`model.image_size` must be a multiple of `model.patch_size`. Got {self.image_size}, {self.patch_size}")
        if self.width < 1 or self.width % self.heads:
            raise ConfigError(f"`model.width` must be a positive multiple of `model.heads`. Got {self.width}, {self.heads}")
        if self.depth < 1 or self.ffn < 1:
            raise ConfigError(f"`model.depth` and `model.ffn` must be ≥ 1. Got {self.depth}, {self.ffn}")
        if self.horizon < 1:
            raise ConfigError(f"`model.horizon` must be ≥ 1. Got {self.horizon}")
        if self.action_scale <= 0:
            raise ConfigError(f"`model.action_scale` must be > 0. Got {self.action_scale}")
        if self.train_timesteps < 2:
            raise ConfigError(f"`model.train_timesteps` must be ≥ 2. Got {self.train_timesteps}")
        if not 1 <= self.sampling_steps <= self.train_timesteps:
            raise ConfigError(
                f"`model.sampling_steps` must be in [1, train_timesteps = {self.train_timesteps}]. Got {self.sampling_steps}"
            )
        if self.score_every < 1:
            raise ConfigError(f"`model.score_every` must be ≥ 1. Got {self.score_every}")
        bad = [s for s in self.score_steps if not 1 <= s <= self.horizon]
        if bad or len(set(self.score_steps)) != len(self.score_steps):
            raise ConfigError(
                f"`model.score_steps` must be distinct steps in [1, horizon = {self.horizon}]. Got {list(self.score_steps)}"
            )
        if self.score_chunk < 1:
            raise ConfigError(f"`model.score_chunk` must be ≥ 1. Got {self.score_chunk}")
        if self.distance_encoder.in_chans != 3:
            raise ConfigError(f"`model.distance_encoder.in_chans` must be 3. Got {self.distance_encoder.in_chans}")

    @property
    def resolved_distance(self) -> Literal["pixel", "encoder"]:
        if self.distance == "auto":
            return "encoder" if self.distance_encoder.weights else "pixel"
        return self.distance


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


def _norm(width: int) -> nn.LayerNorm:
    # adaLN supplies scale and shift, so the norms carry none of their own (as DiT).
    return nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)


class ScalarEmbedder(nn.Module):
    """Scalars [B, K] → [B, width]: sinusoidal features of each, concatenated, then an MLP (DiT's timestep embedder)."""

    def __init__(self, scalars: int, width: int):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(scalars * FREQUENCY_DIM, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        b, k = values.shape
        return self.mlp(step_embedding(values.reshape(-1), FREQUENCY_DIM).reshape(b, k * FREQUENCY_DIM))


class CDiTBlock(nn.Module):
    """Self-attention over the target tokens, cross-attention to the context tokens, MLP; adaLN-Zero on each.

    As in NWM's CDiT, the context tokens are normalised and modulated by the condition too
    before they serve as keys and values.
    """

    def __init__(self, width: int, heads: int, ffn: int):
        super().__init__()
        self.norm1 = _norm(width)
        self.attn = nn.MultiheadAttention(width, heads, batch_first=True)
        self.norm_ctx = _norm(width)
        self.norm2 = _norm(width)
        self.cross = nn.MultiheadAttention(width, heads, batch_first=True)
        self.norm3 = _norm(width)
        self.mlp = nn.Sequential(nn.Linear(width, ffn), nn.GELU(approximate="tanh"), nn.Linear(ffn, width))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(width, 11 * width))
        # adaLN-Zero: every gate starts at 0, so each block starts as the identity.
        nn.init.zeros_(self.ada[1].weight)
        nn.init.zeros_(self.ada[1].bias)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        sh1, sc1, g1, sh_ctx, sc_ctx, sh2, sc2, g2, sh3, sc3, g3 = self.ada(c).chunk(11, dim=-1)
        y = modulate(self.norm1(x), sh1, sc1)
        x = x + g1[:, None] * self.attn(y, y, y, need_weights=False)[0]
        q = modulate(self.norm2(x), sh2, sc2)
        kv = modulate(self.norm_ctx(ctx), sh_ctx, sc_ctx)
        x = x + g2[:, None] * self.cross(q, kv, kv, need_weights=False)[0]
        return x + g3[:, None] * self.mlp(modulate(self.norm3(x), sh3, sc3))


class FinalLayer(nn.Module):
    def __init__(self, width: int, out: int):
        super().__init__()
        self.norm = _norm(width)
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(width, 2 * width))
        self.linear = nn.Linear(width, out)
        for layer in (self.ada[1], self.linear):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift, scale = self.ada(c).chunk(2, dim=-1)
        return self.linear(modulate(self.norm(x), shift, scale))


class NWM(nn.Module):
    def __init__(self, cfg: NWMConfig):
        super().__init__()
        from diffusers import DDIMScheduler, DDPMScheduler

        self.cfg = cfg
        self.distance_kind = cfg.resolved_distance
        p, w = cfg.patch_size, cfg.width
        self.grid = cfg.image_size // p
        # One patch embedding for the noisy target and the context frame, as in NWM.
        self.patch_embed = nn.Conv2d(3, w, p, stride=p)
        self.pos = nn.Parameter(torch.zeros(1, self.grid**2, w))
        nn.init.trunc_normal_(self.pos, std=0.02)
        self.t_embed = ScalarEmbedder(1, w)
        self.action_embed = ScalarEmbedder(3, w)
        self.offset_embed = ScalarEmbedder(1, w)
        self.blocks = nn.ModuleList(CDiTBlock(w, cfg.heads, cfg.ffn) for _ in range(cfg.depth))
        self.final = FinalLayer(w, p * p * 3)
        if self.distance_kind == "encoder":
            self.distance_encoder = build_encoder(dataclasses.replace(cfg.distance_encoder, frozen=True))
        schedule = {"num_train_timesteps": cfg.train_timesteps, "beta_schedule": cfg.beta_schedule, "prediction_type": "epsilon"}
        self.train_scheduler = DDPMScheduler(**schedule, clip_sample=True)
        self.sampler = DDIMScheduler(**schedule, clip_sample=True, set_alpha_to_one=True, timestep_spacing="trailing")
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    @property
    def image_size(self) -> int:
        return self.cfg.image_size

    def train(self, mode: bool = True) -> NWM:
        super().train(mode)
        if self.distance_kind == "encoder":
            self.distance_encoder.eval()
        return self

    # -- pixel spaces -----------------------------------------------------------------
    def to_unit(self, images: torch.Tensor) -> torch.Tensor:
        """Network inputs (normalised as lwmnav.data.loader.to_tensor) → diffusion space [−1, 1]."""
        return (images * self.std + self.mean) * 2 - 1

    def from_unit(self, x: torch.Tensor) -> torch.Tensor:
        """Diffusion space → normalised network inputs."""
        return ((x + 1) / 2 - self.mean) / self.std

    # -- the network ------------------------------------------------------------------
    def _embed(self, x: torch.Tensor) -> torch.Tensor:
        return self.patch_embed(x).flatten(2).transpose(1, 2) + self.pos

    def context_tokens(self, obs: torch.Tensor) -> torch.Tensor:
        """The context frame's tokens: obs [B, 3, s, s] (normalised) → [B, N, width]."""
        return self._embed(self.to_unit(obs))

    def condition(self, timesteps: torch.Tensor, waypoint: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
        a = torch.cat([waypoint[:, :2] / self.cfg.action_scale, waypoint[:, 2:3]], dim=-1)
        return self.t_embed(timesteps.float()[:, None]) + self.action_embed(a) + self.offset_embed(offset.float()[:, None])

    def denoise(
        self, noisy: torch.Tensor, timesteps: torch.Tensor, ctx: torch.Tensor, waypoint: torch.Tensor, offset: torch.Tensor
    ) -> torch.Tensor:
        """ε̂ [B, 3, s, s] of noisy [B, 3, s, s] at diffusion ``timesteps`` [B], given context tokens [B, N, width]."""
        c = self.condition(timesteps, waypoint, offset)
        x = self._embed(noisy)
        for block in self.blocks:
            x = block(x, ctx, c)
        x = self.final(x, c)  # [B, N, p·p·3]
        b, g, p = x.shape[0], self.grid, self.cfg.patch_size
        return x.reshape(b, g, g, p, p, 3).permute(0, 5, 1, 3, 2, 4).reshape(b, 3, g * p, g * p)

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss (:func:`nwm_loss`)."""
        return nwm_loss(self, batch)

    def forward(
        self, noisy: torch.Tensor, timesteps: torch.Tensor, obs: torch.Tensor, waypoint: torch.Tensor, offset: torch.Tensor
    ) -> torch.Tensor:
        """Training pass: noisy target [B, 3, s, s] (diffusion space), obs [B, 3, s, s] (normalised),
        waypoint [B, 3] (metres, robot frame of obs), offset [B] (keyframes ahead) → ε̂."""
        return self.denoise(noisy, timesteps, self.context_tokens(obs), waypoint, offset)

    # -- generation and scoring -------------------------------------------------------
    @torch.no_grad()
    def generate(self, ctx: torch.Tensor, waypoint: torch.Tensor, offset: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Frames in diffusion space [B, 3, s, s] from starting noise, DDIM (η = 0: deterministic given the noise)."""
        self.sampler.set_timesteps(self.cfg.sampling_steps)
        x = noise
        for t in self.sampler.timesteps:
            steps = torch.full((x.shape[0],), int(t), dtype=torch.int64, device=x.device)
            x = self.sampler.step(self.denoise(x, steps, ctx, waypoint, offset), int(t), x).prev_sample
        return x

    def scored_steps(self, horizon: int) -> list[int]:
        """0-based steps j generated for candidates of ``horizon`` steps."""
        if self.cfg.score_steps:
            steps = sorted(s - 1 for s in self.cfg.score_steps)
            if steps[-1] >= horizon:
                raise ValueError(f"`score_steps` {list(self.cfg.score_steps)} go beyond the candidates' {horizon} steps")
            return steps
        return sorted(set(range(self.cfg.score_every - 1, horizon, self.cfg.score_every)) | {horizon - 1})

    def _distance_reference(self, images: torch.Tensor) -> torch.Tensor:
        """What a generated frame is compared with: diffusion-space pixels or pooled encoder tokens."""
        if self.distance_kind == "pixel":
            return images
        size = self.cfg.distance_encoder.image_size
        x = self.from_unit(images)
        if x.shape[-1] != size:
            x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
        return self.distance_encoder(x).mean(dim=1)

    @torch.no_grad()
    def score(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """C_ij = −distance(frame generated at w_ij, goal), −inf at steps not generated.

        obs, goal [3, s, s] or [B, 3, s, s] (normalised), candidates [M, H, 3] or [B, M, H, 3]
        (metres, robot frame) → [(B,) M, H].
        """
        obs, goal, candidates, single = batch_inputs(obs, goal, candidates)
        check_images(obs, goal, self.image_size)
        b, m, h = candidates.shape[:3]
        if h > self.cfg.horizon:
            raise ValueError(f"candidates have {h} steps but the model was trained on time offsets ≤ horizon = {self.cfg.horizon}")
        steps = self.scored_steps(h)
        k = len(steps)
        generator = torch.Generator().manual_seed(self.cfg.seed)
        noise = torch.randn((k, 3, self.image_size, self.image_size), generator=generator).to(obs.device)
        ctx = self.context_tokens(obs)
        reference = self._distance_reference(self.to_unit(goal))
        # One generation per (sample, candidate, scored step), in that order.
        owner = torch.arange(b, device=obs.device).repeat_interleave(m * k)
        which = torch.arange(k, device=obs.device).repeat(b * m)
        index = torch.tensor(steps, device=obs.device)
        waypoints = candidates[:, :, index].reshape(b * m * k, 3)
        offsets = (index + 1).repeat(b * m)
        out = torch.empty(b * m * k, device=obs.device)
        for lo in range(0, b * m * k, self.cfg.score_chunk):
            sl = slice(lo, lo + self.cfg.score_chunk)
            frames = self.generate(ctx[owner[sl]], waypoints[sl], offsets[sl], noise[which[sl]])
            out[sl] = -(self._distance_reference(frames) - reference[owner[sl]]).pow(2).flatten(1).mean(dim=1)
        scores = torch.full((b, m, h), float("-inf"), device=obs.device)
        scores[:, :, index] = out.reshape(b, m, k)
        return scores[0] if single else scores

    @torch.no_grad()
    def plan(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> Plan:
        """Best (i*, j*) over candidates [M, H, 3] for one observation (j* is a scored step)."""
        return plan_from_scores(self.score(obs, goal, candidates), candidates)


def nwm_loss(model: nn.Module, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """ε-MSE on the noised target frame; ``batch`` holds obs, target [B, 3, s, s] (normalised),
    waypoint [B, 3] and offset [B]. Noise and diffusion steps come from torch's global RNG."""
    x0 = model.to_unit(batch["target"])
    noise = torch.randn_like(x0)
    steps = torch.randint(0, model.cfg.train_timesteps, (x0.shape[0],), device=x0.device)
    noisy = model.train_scheduler.add_noise(x0, noise, steps)
    eps = model(noisy, steps, batch["obs"], batch["waypoint"], batch["offset"])
    return F.mse_loss(eps.float(), noise), {}
