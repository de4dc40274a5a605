"""The LWM token policy (design.md §5, paper §3.3): observation + goal → action tokens.

The observation/goal encoder is the world model's (:mod:`lwmnav.models.encoders`; early
fusion stacks both images into one encoder, as the ``tiny-p`` world model does). A causal
Transformer decoder generates increment tokens from ``[START]`` until ``[END]`` (at most H),
cross-attending to the encoder's tokens. Waypoints decode by cumulative sum of the token
centres, which the policy holds as a buffer so that a checkpoint is self-contained. With
``stop_token`` an [END] may come first: the empty sequence is the policy's STOP, its own
arrival decision, learnt from pseudo-labels where the world model placed the goal within 1 m.

``generate`` returns per-token log-probabilities under the distribution it sampled from;
``sequence_log_probs`` recomputes them by teacher forcing (GRPO's ratio and KL need both).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.data.loader import FrameContext
from lwmnav.models.encoders import EncoderConfig, build_encoder, check_frame_context, check_observation, early_fusion_input, encoder_width, widen_input
from lwmnav.models.policy_api import PolicyOutput


@dataclass
class PolicyConfig:
    encoder: EncoderConfig = field(
        default_factory=lambda: EncoderConfig(in_chans=6), help="observation/goal encoder (in_chans 6: early fusion)"
    )
    goal_input: Literal["early_fusion", "separate"] = field(
        "early_fusion", help="early_fusion: one encoder over both images stacked; separate: shared encoder, tokens concatenated"
    )
    num_actions: int = field(64, help="increment tokens in the vocabulary ([START], [END], [PAD] follow)")
    horizon: int = field(16, help="most action tokens per sequence (H)")
    width: int = field(128, help="decoder width (paper: 384)")
    layers: int = field(3, help="decoder layers (paper: 6)")
    heads: int = field(4, help="decoder attention heads (paper: 6)")
    ffn: int = field(512, help="decoder feed-forward width")
    dropout: float = field(0.0, help="dropout in the decoder")
    stop_token: bool = field(False, help="[END] may come first: the empty sequence is STOP, the policy's arrival decision (labelled by the world model where it places the goal within 1 m)")
    context_frames: int = field(0, help="past frames stacked with the observation (NoMaD's context: 3 gives 4 images; needs early_fusion; 0: the current frame alone)")
    context_stride: int = field(2, help="keyframes between context frames (2 ≈ the 0.4 m one benchmark control step drives, whose views the navigator keeps)")
    context_init: Literal["zero", "mean"] = field("zero", help="the past frames' encoder weights at the start: zero (the encoder first ignores them) or mean (the observation's weights shared out over all its frames)")

    def __post_init__(self) -> None:
        if self.goal_input not in ("early_fusion", "separate"):
            raise ConfigError(f"`goal_input` must be early_fusion or separate. Got {self.goal_input!r}")
        want = 6 if self.goal_input == "early_fusion" else 3
        if self.encoder.in_chans != want:
            raise ConfigError(f"`encoder.in_chans` must be {want} for goal_input {self.goal_input}. Got {self.encoder.in_chans}")
        if self.horizon < 1 or self.num_actions < 2:
            raise ConfigError(f"`horizon` must be ≥ 1 and `num_actions` ≥ 2. Got {self.horizon}, {self.num_actions}")
        if self.width % self.heads:
            raise ConfigError(f"`width` must be divisible by `heads`. Got {self.width}, {self.heads}")
        check_frame_context(self.context_frames, self.context_stride, self.context_init, "goal_input", self.goal_input, self.encoder.frozen)

    @property
    def frame_context(self) -> FrameContext:
        """The observation's frames (lwmnav.data.loader.FrameContext)."""
        return FrameContext(self.context_frames, self.context_stride)


class Generation(NamedTuple):
    tokens: torch.Tensor  # [B, H+1] action tokens then [END], [PAD] after it (no [START])
    log_probs: torch.Tensor  # [B, H+1] log-probability of each generated token (0 at padding)
    lengths: torch.Tensor  # [B] action tokens before [END] (≥ 1; 0 is STOP with ``stop_token``)


class LWMPolicy(nn.Module):
    def __init__(self, cfg: PolicyConfig, centres: torch.Tensor | None = None):
        super().__init__()
        self.cfg = cfg
        self.encoder = build_encoder(cfg.encoder)
        if cfg.context_frames:
            # After observation and goal, so the world model's 6-channel encoder loads as it is.
            widen_input(self.encoder, cfg.context_frames, mean=cfg.context_init == "mean")
        self.memory_proj = nn.Linear(encoder_width(cfg.encoder), cfg.width)
        if cfg.goal_input == "separate":
            self.source_embed = nn.Parameter(torch.zeros(2, cfg.width))  # tells observation from goal tokens
        self.token_embed = nn.Embedding(self.vocab_size, cfg.width)
        self.pos_embed = nn.Parameter(torch.randn(cfg.horizon + 2, cfg.width) * 0.02)
        layer = nn.TransformerDecoderLayer(cfg.width, cfg.heads, cfg.ffn, cfg.dropout, batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, cfg.layers)
        self.norm = nn.LayerNorm(cfg.width)
        self.head = nn.Linear(cfg.width, self.vocab_size)
        if centres is None:
            centres = torch.zeros(cfg.num_actions, 2)
        if tuple(centres.shape) != (cfg.num_actions, 2):
            raise ValueError(f"token centres must be [{cfg.num_actions}, 2]; got {tuple(centres.shape)}")
        self.register_buffer("centres", centres.float().clone())

    # Vocabulary layout as lwmnav.actions.ActionTokenizer: actions, then START, END, PAD.
    @property
    def start(self) -> int:
        return self.cfg.num_actions

    @property
    def end(self) -> int:
        return self.cfg.num_actions + 1

    @property
    def pad(self) -> int:
        return self.cfg.num_actions + 2

    @property
    def vocab_size(self) -> int:
        return self.cfg.num_actions + 3

    @property
    def image_size(self) -> int:
        return self.cfg.encoder.image_size

    def encode(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """obs [B, 3·(1 + context_frames), h, w] (the current frame first), goal [B, 3, h, w] → memory tokens."""
        check_observation(obs, self.cfg.frame_context, "policy")
        if self.cfg.goal_input == "early_fusion":
            return self.memory_proj(self.encoder(early_fusion_input(obs, goal, self.cfg.frame_context)))
        tokens = self.memory_proj(self.encoder(torch.cat([obs, goal], dim=0)))
        o, g = tokens.chunk(2, dim=0)
        return torch.cat([o + self.source_embed[0], g + self.source_embed[1]], dim=1)

    def logits(self, memory: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        """inputs [B, L] (starting with [START]) → next-token logits [B, L, V]."""
        length = inputs.shape[1]
        x = self.token_embed(inputs) + self.pos_embed[:length]
        mask = torch.triu(torch.full((length, length), float("-inf"), device=inputs.device), diagonal=1)
        return self.head(self.norm(self.decoder(x, memory, tgt_mask=mask)))

    def _allowed(self, logits: torch.Tensor, position: int) -> torch.Tensor:
        """No [START]/[PAD] ever; no [END] before the first action (unless it is the STOP
        token, ``stop_token``); only [END] after H actions."""
        logits = logits.clone()
        logits[..., self.start] = float("-inf")
        logits[..., self.pad] = float("-inf")
        if position == 0 and not self.cfg.stop_token:
            logits[..., self.end] = float("-inf")
        if position == self.cfg.horizon:
            logits[..., : self.cfg.num_actions] = float("-inf")
        return logits

    def forward(self, obs: torch.Tensor, goal: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        """Teacher forcing: inputs [B, L] from [START] → logits [B, L, V] (training)."""
        return self.logits(self.encode(obs, goal), inputs)

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Token cross-entropy on pseudo-labels (:class:`lwmnav.data.samples.LabelSamples`),
        teacher-forced, padding ignored; logs the token accuracy."""
        tokens = batch["tokens"]  # [B, H+2]: [START] actions [END] [PAD]…
        logits = self(batch["obs"], batch["goal"], tokens[:, :-1])
        targets = tokens[:, 1:]
        loss = nn.functional.cross_entropy(logits.flatten(0, 1).float(), targets.flatten(), ignore_index=self.pad)
        with torch.no_grad():
            keep = targets != self.pad
            accuracy = ((logits.argmax(-1) == targets) & keep).sum() / keep.sum().clamp(min=1)
        return loss, {"token_accuracy": float(accuracy)}

    @torch.no_grad()
    def generate(
        self,
        obs: torch.Tensor,
        goal: torch.Tensor,
        temperature: float = 0.0,
        top_k: int = 0,
        generator: torch.Generator | None = None,
        memory: torch.Tensor | None = None,
    ) -> Generation:
        """Greedy when ``temperature`` is 0, else sampling at that temperature (top-k if > 0)."""
        memory = self.encode(obs, goal) if memory is None else memory
        b = memory.shape[0]
        inputs = torch.full((b, 1), self.start, dtype=torch.long, device=memory.device)
        tokens = torch.full((b, self.cfg.horizon + 1), self.pad, dtype=torch.long, device=memory.device)
        log_probs = torch.zeros(b, self.cfg.horizon + 1, device=memory.device)
        done = torch.zeros(b, dtype=torch.bool, device=memory.device)
        for pos in range(self.cfg.horizon + 1):
            step_logits = self._allowed(self.logits(memory, inputs)[:, -1].float(), pos)
            if temperature > 0:
                step_logits = step_logits / temperature
                if top_k > 0:
                    kth = torch.topk(step_logits, min(top_k, step_logits.shape[-1]), dim=-1).values[:, -1:]
                    step_logits = step_logits.masked_fill(step_logits < kth, float("-inf"))
                probs = torch.softmax(step_logits, dim=-1)
                nxt = torch.multinomial(probs, 1, generator=generator)[:, 0]
            else:
                nxt = step_logits.argmax(dim=-1)
            lp = torch.log_softmax(step_logits, dim=-1).gather(1, nxt[:, None])[:, 0]
            nxt = torch.where(done, torch.full_like(nxt, self.pad), nxt)
            tokens[:, pos] = nxt
            log_probs[:, pos] = torch.where(done, torch.zeros_like(lp), lp)
            done = done | (nxt == self.end)
            if bool(done.all()):
                break
            inputs = torch.cat([inputs, nxt[:, None]], dim=1)
        lengths = (tokens < self.cfg.num_actions).sum(dim=1)
        return Generation(tokens, log_probs, lengths)

    def teacher_inputs(self, tokens: torch.Tensor) -> torch.Tensor:
        """Generated tokens [B, L] (no [START]) → decoder inputs [B, L]: [START] + tokens[:-1]."""
        start = torch.full((tokens.shape[0], 1), self.start, dtype=torch.long, device=tokens.device)
        return torch.cat([start, tokens[:, :-1].masked_fill(tokens[:, :-1] == self.pad, self.end)], dim=1)

    def token_log_probs(self, logits: torch.Tensor, tokens: torch.Tensor, temperature: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-token log-probabilities and entropies [B, L] of ``tokens`` under ``logits``
        (from ``forward(obs, goal, teacher_inputs(tokens))``), with generation's masking
        rules at ``temperature`` (no top-k); 0 at padding."""
        allowed = torch.stack([self._allowed(logits[:, pos].float(), pos) for pos in range(tokens.shape[1])], dim=1) / temperature
        log_p = torch.log_softmax(allowed, dim=-1)
        lp = log_p.gather(2, tokens[..., None])[..., 0]
        entropy = -(log_p.exp() * log_p.masked_fill(torch.isinf(log_p), 0.0)).sum(-1)
        keep = tokens != self.pad
        return lp.masked_fill(~keep, 0.0), entropy.masked_fill(~keep, 0.0)

    def sequence_log_probs(self, obs: torch.Tensor, goal: torch.Tensor, tokens: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
        """Per-token log-probabilities [B, H+1] of ``tokens`` (as from ``generate``), 0 at padding.

        The distribution is the one ``generate`` samples from at ``temperature`` (no top-k),
        with the same masking rules.
        """
        return self.token_log_probs(self(obs, goal, self.teacher_inputs(tokens)), tokens, temperature)[0]

    def decode(self, tokens: torch.Tensor) -> PolicyOutput:
        """Tokens [B, L] → metric waypoints [B, L, 3] (cumulative centres; yaw = increment heading)."""
        is_action = tokens < self.cfg.num_actions
        # Actions before the first [END]/[PAD]; a cumulative sum, not cumprod, which ONNX lacks (lwmnav export onnx).
        valid = torch.cumsum((~is_action).long(), dim=1) == 0
        inc = self.centres[tokens.clamp(max=self.cfg.num_actions - 1)] * valid[..., None]
        xy = torch.cumsum(inc, dim=1)
        yaw = torch.atan2(inc[..., 1], inc[..., 0])
        lengths = valid.sum(dim=1)
        # Past the end, repeat the last real waypoint so that padding never reads as motion.
        idx = torch.minimum(torch.arange(tokens.shape[1], device=tokens.device)[None], (lengths.clamp(min=1) - 1)[:, None])
        wp = torch.cat([xy, yaw[..., None]], dim=-1).gather(1, idx[..., None].expand(-1, -1, 3))
        return PolicyOutput(wp, lengths)

    @torch.no_grad()
    def predict(self, obs: torch.Tensor, goal: torch.Tensor) -> PolicyOutput:
        return self.decode(self.generate(obs, goal).tokens)
