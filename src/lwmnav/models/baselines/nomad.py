"""NoMaD baseline (design.md §5): goal-masked context encoder + 1D conditional U-Net diffusion.

    c        = ContextEncoder(o_t, o_g, goal_mask)        shared with BC (lwmnav.models.baselines.bc)
    ε̂        = UNet1D(x_k, k | c)                         x: H normalised xy increments, FiLM on (c, k)
    x_0      ← DDPM reverse process, 10 steps, squared-cosine schedule (diffusers' DDPMScheduler)
    distance = MLP(c)                                     temporal distance to the goal, in keyframes

Increments ``Δw_j`` (metres, robot frame) are divided by the dataset's metric waypoint
spacing (``action_scale``) and mapped linearly from ``[delta_min, delta_max]`` to [-1, 1],
NoMaD's normalisation. Decoded waypoints are the cumulative sum of the de-normalised
increments; a step's yaw is the direction of its increment. With ``goal_mask`` True the goal
tokens are dropped from the context (exploration: any goal image gives the same actions).

With its noise given (``sample(noise=…)``, [B, K, 2, H]: x_K, then each step's but the last),
the reverse process runs from :func:`reverse_steps`, the scheduler's step as coefficients, and
reads no RNG: what the ONNX export unrolls (:class:`lwmnav.deploy.export.NoMaDGraph`), and the
same samples as diffusers' step drawing that noise from a generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.models.baselines.bc import ContextEncoder, ContextEncoderConfig, check_images, full_lengths, mlp
from lwmnav.models.policy_api import PolicyOutput


@dataclass
class NoMaDConfig:
    """NoMaD: a diffusion policy over the next ``horizon`` increments, conditioned on a goal-masked context."""

    context: ContextEncoderConfig = field(default_factory=ContextEncoderConfig, help="observation/goal context encoder")
    horizon: int = field(8, help="increments denoised (NoMaD: 8)")
    unet_dims: tuple[int, ...] = field((64, 128, 256), help="channels of the U-Net levels (one downsampling between levels)")
    kernel_size: int = field(5, help="1D convolution kernel of the U-Net")
    groups: int = field(8, help="GroupNorm groups in the U-Net (must divide every entry of unet_dims)")
    step_embed: int = field(128, help="width of the sinusoidal diffusion-step embedding")
    diffusion_steps: int = field(10, help="DDPM steps, for training noise and for sampling (NoMaD: 10)")
    beta_schedule: Literal["squaredcos_cap_v2", "linear", "scaled_linear"] = field(
        "squaredcos_cap_v2", help="DDPM noise schedule (NoMaD: squared cosine)"
    )
    distance_hidden: int = field(64, help="hidden width of the temporal-distance MLP")
    action_scale: float = field(0.2, help="metres per unit of increment (the dataset's metric waypoint spacing)")
    delta_min: tuple[float, float] = field(
        (-2.5, -4.0), help="increment (x, y) mapped to -1, in units of action_scale (NoMaD's action_stats)"
    )
    delta_max: tuple[float, float] = field((5.0, 4.0), help="increment (x, y) mapped to +1, in units of action_scale")

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ConfigError(f"`horizon` must be ≥ 1. Got {self.horizon}")
        if not self.unet_dims or any(d < 1 or d % self.groups for d in self.unet_dims):
            raise ConfigError(
                f"`unet_dims` must be non-empty, each a positive multiple of `groups` ({self.groups}). Got {list(self.unet_dims)}"
            )
        if self.horizon % 2 ** (len(self.unet_dims) - 1):
            raise ConfigError(
                f"`horizon` must be divisible by 2^(len(unet_dims) - 1) = {2 ** (len(self.unet_dims) - 1)} "
                f"(the U-Net halves the sequence between levels). Got {self.horizon}"
            )
        if self.kernel_size < 1 or self.kernel_size % 2 == 0:
            raise ConfigError(f"`kernel_size` must be odd and ≥ 1. Got {self.kernel_size}")
        if self.step_embed < 2 or self.step_embed % 2:
            raise ConfigError(f"`step_embed` must be even and ≥ 2. Got {self.step_embed}")
        if self.diffusion_steps < 1:
            raise ConfigError(f"`diffusion_steps` must be ≥ 1. Got {self.diffusion_steps}")
        if self.action_scale <= 0:
            raise ConfigError(f"`action_scale` must be > 0. Got {self.action_scale}")
        if any(lo >= hi for lo, hi in zip(self.delta_min, self.delta_max)):
            raise ConfigError(f"`delta_min` must be below `delta_max` in x and y. Got {list(self.delta_min)}, {list(self.delta_max)}")


# ---------------------------------------------------------------------------------------
# 1D conditional U-Net


def step_embedding(steps: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of diffusion steps [B] → [B, dim]."""
    half = dim // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, device=steps.device, dtype=torch.float32) / max(1, half - 1))
    angle = steps.float()[:, None] * freq[None]
    return torch.cat([angle.sin(), angle.cos()], dim=-1)


class ConvNormAct(nn.Sequential):
    def __init__(self, cin: int, cout: int, kernel: int, groups: int):
        super().__init__(nn.Conv1d(cin, cout, kernel, padding=kernel // 2), nn.GroupNorm(groups, cout), nn.Mish())


class FiLMResBlock(nn.Module):
    """Two conv blocks; the condition scales and shifts the channels between them (FiLM)."""

    def __init__(self, cin: int, cout: int, cond: int, kernel: int, groups: int):
        super().__init__()
        self.first = ConvNormAct(cin, cout, kernel, groups)
        self.second = ConvNormAct(cout, cout, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond, 2 * cout))
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(cond)[..., None].chunk(2, dim=1)
        h = self.first(x) * (1 + scale) + shift
        return self.second(h) + self.skip(x)


class ConditionalUNet1D(nn.Module):
    """ε-prediction network over a sequence [B, C, L], conditioned on [B, cond] and the step."""

    def __init__(self, channels: int, cond: int, dims: tuple[int, ...], kernel: int, groups: int, step_dim: int):
        super().__init__()
        self.step_dim = step_dim
        self.step_mlp = nn.Sequential(nn.Linear(step_dim, 4 * step_dim), nn.Mish(), nn.Linear(4 * step_dim, step_dim))
        cdim = cond + step_dim
        levels = list(zip((channels,) + tuple(dims[:-1]), dims))
        self.down = nn.ModuleList()
        for k, (cin, cout) in enumerate(levels):
            last = k == len(levels) - 1
            self.down.append(
                nn.ModuleList(
                    [
                        FiLMResBlock(cin, cout, cdim, kernel, groups),
                        FiLMResBlock(cout, cout, cdim, kernel, groups),
                        nn.Identity() if last else nn.Conv1d(cout, cout, 3, stride=2, padding=1),
                    ]
                )
            )
        self.mid = nn.ModuleList([FiLMResBlock(dims[-1], dims[-1], cdim, kernel, groups) for _ in range(2)])
        self.up = nn.ModuleList()
        for cin, cout in reversed(levels[1:]):
            # back up one level: upsample the `cout` features, join the skip of width `cin`, reduce to `cin`
            self.up.append(
                nn.ModuleList(
                    [
                        nn.ConvTranspose1d(cout, cout, 4, stride=2, padding=1),
                        FiLMResBlock(cout + cin, cin, cdim, kernel, groups),
                        FiLMResBlock(cin, cin, cdim, kernel, groups),
                    ]
                )
            )
        self.out = nn.Sequential(ConvNormAct(dims[0], dims[0], kernel, groups), nn.Conv1d(dims[0], channels, 1))

    def forward(self, x: torch.Tensor, steps: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """x [B, C, L], steps [B] int, cond [B, cond] → ε̂ [B, C, L]."""
        c = torch.cat([self.step_mlp(step_embedding(steps, self.step_dim)), cond], dim=-1)
        skips = []
        for block1, block2, downsample in self.down:
            x = block2(block1(x, c), c)
            skips.append(x)
            x = downsample(x)
        for block in self.mid:
            x = block(x, c)
        skips.pop()  # the deepest level has no downsampling: mid continues from it directly
        for upsample, block1, block2 in self.up:
            x = block2(block1(torch.cat([upsample(x), skips.pop()], dim=1), c), c)
        return self.out(x)


# ---------------------------------------------------------------------------------------
# The reverse process with its noise given


class ReverseStep(NamedTuple):
    """One step of DDPM's reverse process (diffusers' ``DDPMScheduler.step``, ε-prediction,
    clipped x̂₀, "fixed_small" variance), its coefficients as 0-d float32 tensors:

        x̂₀      = clip((x_t − sqrt_one_minus_alpha_bar · ε̂) / sqrt_alpha_bar, ±clip)
        x_{t−1} = x0_coeff · x̂₀ + xt_coeff · x_t + sigma · z        (sigma 0 at t = 0)
    """

    timestep: int
    sqrt_alpha_bar: torch.Tensor
    sqrt_one_minus_alpha_bar: torch.Tensor
    x0_coeff: torch.Tensor
    xt_coeff: torch.Tensor
    sigma: torch.Tensor


def reverse_steps(scheduler, steps: int) -> tuple[tuple[ReverseStep, ...], float]:
    """The ``steps`` reverse steps of a diffusers ``DDPMScheduler`` as coefficients, and its clip
    range: the same float32 operations in the same order as its ``step``, so that a reverse
    process fed the noise ``step`` would draw gives its samples (a test checks it against
    ``step`` itself). The noise can then come from anywhere: an ONNX graph that unrolls these
    steps takes it as an input (:mod:`lwmnav.deploy.export`)."""
    c = scheduler.config
    if c.prediction_type != "epsilon" or c.variance_type != "fixed_small" or c.thresholding:
        raise ValueError(f"reverse_steps implements ε-prediction with fixed_small variance and no thresholding; the scheduler has "
                         f"prediction_type {c.prediction_type!r}, variance_type {c.variance_type!r}, thresholding {c.thresholding}")
    scheduler.set_timesteps(steps)
    out = []
    for t in (int(k) for k in scheduler.timesteps):
        prev = int(scheduler.previous_timestep(t))
        alpha_bar = scheduler.alphas_cumprod[t]
        alpha_bar_prev = scheduler.alphas_cumprod[prev] if prev >= 0 else scheduler.one
        beta_bar, beta_bar_prev = 1 - alpha_bar, 1 - alpha_bar_prev
        alpha = alpha_bar / alpha_bar_prev
        beta = 1 - alpha
        variance = torch.clamp(beta_bar_prev / beta_bar * beta, min=1e-20)
        out.append(ReverseStep(t, alpha_bar ** 0.5, beta_bar ** 0.5, alpha_bar_prev ** 0.5 * beta / beta_bar,
                               alpha ** 0.5 * beta_bar_prev / beta_bar, variance ** 0.5 if t > 0 else torch.zeros(())))
    return tuple(out), float(c.clip_sample_range) if c.clip_sample else math.inf


# ---------------------------------------------------------------------------------------
# NoMaD policy


@dataclass
class NoMaDLossConfig:
    """NoMaD's training loss (``NoMaDPolicy.loss``)."""

    distance_weight: float = field(0.01, help="λ: weight of the temporal-distance MSE (keyframes²) beside the noise MSE")
    goal_mask_prob: float = field(0.5, help="probability that a sample's goal is masked during training (NoMaD: 0.5)")

    def __post_init__(self) -> None:
        if self.distance_weight < 0:
            raise ConfigError(f"`loss.distance_weight` must be ≥ 0. Got {self.distance_weight}")
        if not 0.0 <= self.goal_mask_prob <= 1.0:
            raise ConfigError(f"`loss.goal_mask_prob` must be in [0, 1]. Got {self.goal_mask_prob}")


class NoMaDPolicy(nn.Module):
    """``forward`` is the training pass (ε̂ and distance); ``sample`` / ``predict`` run the reverse process."""

    def __init__(self, cfg: NoMaDConfig, loss: NoMaDLossConfig | None = None):
        super().__init__()
        from diffusers import DDPMScheduler

        self.cfg = cfg
        self.loss_cfg = loss or NoMaDLossConfig()  # what :meth:`loss` trains with; not saved with the weights
        self.context = ContextEncoder(cfg.context)
        self.unet = ConditionalUNet1D(2, cfg.context.width, tuple(cfg.unet_dims), cfg.kernel_size, cfg.groups, cfg.step_embed)
        self.distance_head = mlp([cfg.context.width, cfg.distance_hidden, max(1, cfg.distance_hidden // 4), 1])
        self.scheduler = DDPMScheduler(num_train_timesteps=cfg.diffusion_steps, beta_schedule=cfg.beta_schedule, clip_sample=True)
        self.register_buffer("delta_low", torch.tensor(cfg.delta_min, dtype=torch.float32), persistent=False)
        self.register_buffer("delta_high", torch.tensor(cfg.delta_max, dtype=torch.float32), persistent=False)
        self.reverse, self.clip = reverse_steps(self.scheduler, cfg.diffusion_steps)

    @property
    def image_size(self) -> int:
        return self.cfg.context.encoder.image_size

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """:func:`nomad_loss` with :attr:`loss_cfg`'s goal masking and distance weight."""
        return nomad_loss(self, batch, self.loss_cfg.goal_mask_prob, self.loss_cfg.distance_weight)

    @property
    def noise_shape(self) -> tuple[int, int, int]:
        """The noise one sample's reverse process draws, [K, 2, H]: x_K, then the noise each
        step adds but the last (t = 0), in the order ``sample`` draws them."""
        return (self.cfg.diffusion_steps, 2, self.cfg.horizon)

    # -- normalisation --------------------------------------------------------------
    def normalise(self, increments: torch.Tensor) -> torch.Tensor:
        """Metric increments [..., 2] → the diffusion space [-1, 1]."""
        u = increments / self.cfg.action_scale
        return 2 * (u - self.delta_low) / (self.delta_high - self.delta_low) - 1

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        """Diffusion space [..., 2] → metric increments."""
        return ((x + 1) / 2 * (self.delta_high - self.delta_low) + self.delta_low) * self.cfg.action_scale

    # -- training pass --------------------------------------------------------------
    def forward(
        self, obs: torch.Tensor, goal: torch.Tensor, goal_mask: torch.Tensor, noisy: torch.Tensor, steps: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """noisy [B, H, 2] normalised increments at diffusion ``steps`` [B] → ε̂ [B, H, 2], distance [B]."""
        ctx = self.context(obs, goal, goal_mask)
        eps = self.unet(noisy.transpose(1, 2), steps, ctx).transpose(1, 2)
        return eps, self.distance_head(ctx).squeeze(-1)

    # -- inference ------------------------------------------------------------------
    @torch.no_grad()
    def encode(self, obs: torch.Tensor, goal: torch.Tensor | None, goal_mask: torch.Tensor | bool | None = None) -> torch.Tensor:
        """Context vectors [B, width]; goal None or goal_mask True: the goal is ignored."""
        check_images(obs, goal, self.image_size)
        return self.context(obs, *self._goal_inputs(obs, goal, goal_mask))

    def _goal_inputs(self, obs, goal, goal_mask) -> tuple[torch.Tensor, torch.Tensor]:
        b = obs.shape[0]
        if goal is None:
            return torch.zeros_like(obs), torch.ones(b, dtype=torch.bool, device=obs.device)
        if goal_mask is None:
            goal_mask = False
        if isinstance(goal_mask, bool):
            goal_mask = torch.full((b,), goal_mask, dtype=torch.bool, device=obs.device)
        return goal, goal_mask.to(obs.device, torch.bool).reshape(b)

    def denoise(self, ctx: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """The reverse process on context ``ctx`` [B, width] with its noise given, ``noise`` [B, K, 2, H]
        (:attr:`noise_shape`): x_0 [B, 2, H] in the normalised space. No RNG is read, so the
        same noise gives the same sample here and in an exported graph, which traces this loop."""
        if noise.dim() != 4 or tuple(noise.shape[1:]) != self.noise_shape or noise.shape[0] != ctx.shape[0]:
            raise ValueError(f"noise must be [B, K, 2, H] = [{ctx.shape[0]}, {', '.join(map(str, self.noise_shape))}]. Got {list(noise.shape)}")
        noise = noise.to(ctx)
        x = noise[:, 0]
        for k, step in enumerate(self.reverse):
            eps = self.unet(x, torch.full((ctx.shape[0],), step.timestep, dtype=torch.int64, device=ctx.device), ctx)
            x0 = ((x - step.sqrt_one_minus_alpha_bar * eps) / step.sqrt_alpha_bar).clamp(-self.clip, self.clip)
            x = step.x0_coeff * x0 + step.xt_coeff * x
            if k + 1 < len(self.reverse):
                x = x + step.sigma * noise[:, k + 1]
        return x

    @torch.no_grad()
    def sample(
        self,
        obs: torch.Tensor,
        goal: torch.Tensor | None,
        goal_mask: torch.Tensor | bool | None = None,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Metric increments [B, H, 2] from the reverse process: diffusers' ``DDPMScheduler.step``
        drawing from ``generator`` (or torch's RNG), or, with ``noise`` [B, K, 2, H], :meth:`denoise`
        on that noise (what an exported graph computes from the same noise)."""
        ctx = self.encode(obs, goal, goal_mask)
        if noise is not None:
            return self.denormalise(self.denoise(ctx, noise).transpose(1, 2))
        b, device = obs.shape[0], obs.device
        gen_device = generator.device if generator is not None else device
        x = torch.randn((b, 2, self.cfg.horizon), generator=generator, device=gen_device).to(device)
        self.scheduler.set_timesteps(self.cfg.diffusion_steps)
        for k in self.scheduler.timesteps:
            steps = torch.full((b,), int(k), dtype=torch.int64, device=device)
            eps = self.unet(x, steps, ctx)
            x = self.scheduler.step(eps, int(k), x, generator=generator).prev_sample
        return self.denormalise(x.transpose(1, 2))

    @torch.no_grad()
    def predict(
        self,
        obs: torch.Tensor,
        goal: torch.Tensor | None,
        goal_mask: torch.Tensor | bool | None = None,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> PolicyOutput:
        """obs, goal [B, 3, s, s] → waypoints [B, H, 3] (metres, robot frame), lengths [B] = H
        (``generator`` or ``noise``: see :meth:`sample`)."""
        waypoints = decode_increments(self.sample(obs, goal, goal_mask, generator, noise))
        return PolicyOutput(waypoints, full_lengths(obs.shape[0], self.cfg.horizon, obs.device))

    @torch.no_grad()
    def predict_distance(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Predicted temporal distance from obs to goal, in keyframes: [B]."""
        return self.distance_head(self.encode(obs, goal, False)).squeeze(-1)


def decode_increments(increments: torch.Tensor) -> torch.Tensor:
    """Metric increments [..., H, 2] → waypoints [..., H, 3]: cumulative sum, yaw = increment direction."""
    return torch.cat([torch.cumsum(increments, dim=-2), torch.atan2(increments[..., 1], increments[..., 0])[..., None]], dim=-1)


def nomad_loss(
    model: nn.Module,
    batch: dict[str, torch.Tensor],
    goal_mask_prob: float,
    distance_weight: float,
) -> tuple[torch.Tensor, dict[str, float]]:
    """NoMaD's training loss: masked ε-MSE on noised increments + λ·distance MSE (unmasked goals only).

    ``model`` is a :class:`NoMaDPolicy` (as the trainer hands it, DDP or not); ``batch`` holds obs, goal,
    increments [B, H, 2] (metres), mask [B, H] and gap [B] (keyframes). Noise is added with
    the model's DDPMScheduler; goal masks, noise and diffusion steps come from torch's global RNG.
    """
    scheduler = model.scheduler
    obs, goal = batch["obs"], batch["goal"]
    b, device = obs.shape[0], obs.device
    goal_mask = torch.rand(b, device=device) < goal_mask_prob
    x0 = model.normalise(batch["increments"].float())
    noise = torch.randn_like(x0)
    steps = torch.randint(0, scheduler.config.num_train_timesteps, (b,), device=device)
    noisy = scheduler.add_noise(x0, noise, steps)
    eps, distance = model(obs, goal, goal_mask, noisy, steps)
    m = batch["mask"].to(eps.dtype)[..., None]
    diffusion_loss = ((eps - noise).pow(2) * m).sum() / (m.sum() * 2).clamp(min=1.0)
    with_goal = (~goal_mask).to(distance.dtype)
    distance_loss = ((distance - batch["gap"].to(distance.dtype)).pow(2) * with_goal).sum() / with_goal.sum().clamp(min=1.0)
    loss = diffusion_loss + distance_weight * distance_loss
    return loss, {"diffusion_loss": float(diffusion_loss.detach()), "distance_loss": float(distance_loss.detach())}
