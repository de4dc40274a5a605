"""The latent world model (LWM, design.md §2): it predicts how compatible the outcome of an action
sequence is with a goal image, instead of reconstructing future observations.

    tokens_o = E_o(o_t)                  (or E_o(o_t, o_g) with goal prompting)
    ẑ_1..H   = Predictor(E_a(w_1..H) | tokens_o)       causal over steps
    C_1..H   = Head(Discriminator(ẑ | tokens_g))       one compatibility per step

All candidate sequences of one observation are one batch: the observation is encoded once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.data.loader import FrameContext, mirror_waypoints
from lwmnav.models.croco import build_croco
from lwmnav.models.events import contact_probability, contact_term, event_loss
from lwmnav.models.encoders import EncoderConfig, build_encoder, check_frame_context, check_observation, early_fusion_input, encoder_width, widen_input


@dataclass
class WorldModelConfig:
    encoder: EncoderConfig = field(default_factory=EncoderConfig, help="observation encoder")
    goal_prompting: Literal["none", "cross_view", "early_fusion"] = field(
        "none", help="how the goal enters the observation encoder (none: only the discriminator sees it)"
    )
    cross_view_layers: int = field(2, help="cross-view blocks (cross_view prompting)")
    cross_view_weights: str = field("", help="cross_view prompting: the blocks (and the encoder's projection) of a relative-pose pretraining "
                                    "with pretrain.cross_view_layers (its cross_view.safetensors) to start from; empty: from scratch")
    width: int = field(128, help="width D of the predictor and discriminator")
    horizon: int = field(16, help="steps H of an action sequence")
    predictor_layers: int = field(3, help="Transformer decoder layers of the prediction module")
    discriminator_layers: int = field(2, help="Transformer decoder layers of the discrimination module")
    heads: int = field(4, help="attention heads of predictor and discriminator")
    ffn: int = field(512, help="feed-forward width of predictor and discriminator")
    action_hidden: int = field(512, help="hidden width of the action MLP 3→hidden→D")
    action_scale: float = field(0.2, help="metres per unit of network input (the dataset's metric waypoint spacing)")
    dropout: float = field(0.0, help="dropout in predictor and discriminator")
    pose_head: bool = field(False, help="add a head regressing the goal's relative pose from the goal-prompted tokens (training signal only)")
    event_head: bool = field(False, help="add the contact event head (design.md §9): P(contact by step j) for every candidate step, from the predicted tokens")
    contact_weight: float = field(1.0, help="λ of contact-aware selection: plans maximise C + λ·log(1 − p + ε) (needs the event head; 0: compatibility alone)")
    context_frames: int = field(0, help="past frames stacked with the observation (NoMaD's context: 3 gives 4 images; needs early_fusion; 0: the current frame alone)")
    context_stride: int = field(2, help="keyframes between context frames (2 ≈ the 0.4 m one benchmark control step drives, whose views the planner keeps)")
    context_init: Literal["zero", "mean"] = field("zero", help="the past frames' encoder weights at the start: zero (the encoder first ignores them) or mean (the observation's weights shared out over all its frames)")
    mirror_average: bool = field(False, help="score each pair also mirrored left-right (both images flipped, each sequence's y and yaw negated) and average the two: "
                                 "a model trained with data.mirror reads both; twice the scoring work, no training change (docs/results/mirror-average)")

    def __post_init__(self) -> None:
        if self.width % self.heads:
            raise ConfigError(f"`width` must be divisible by `heads`. Got {self.width}, {self.heads}")
        if self.pose_head and self.goal_prompting == "none":
            raise ConfigError("`pose_head` needs goal prompting: without it no token sees both images")
        if self.cross_view_weights and (self.goal_prompting != "cross_view" or self.encoder.kind == "croco_v2_base"):
            raise ConfigError("`cross_view_weights` starts the cross_view prompting's own blocks (goal_prompting cross_view, not CroCo's "
                              f"decoder). Got goal_prompting {self.goal_prompting!r}, encoder {self.encoder.kind!r}")
        if self.encoder.kind == "correlation" and self.goal_prompting != "early_fusion":
            raise ConfigError(f"the correlation encoder needs goal_prompting early_fusion (it compares both images). Got {self.goal_prompting!r}")
        if self.horizon < 1 or self.action_scale <= 0:
            raise ConfigError(f"need `horizon` ≥ 1 and `action_scale` > 0. Got {self.horizon}, {self.action_scale}")
        if self.contact_weight < 0:
            raise ConfigError(f"`contact_weight` must be ≥ 0. Got {self.contact_weight}")
        check_frame_context(self.context_frames, self.context_stride, self.context_init, "goal_prompting", self.goal_prompting, self.encoder.frozen)

    @property
    def frame_context(self) -> FrameContext:
        """The observation's frames (lwmnav.data.loader.FrameContext)."""
        return FrameContext(self.context_frames, self.context_stride)


def sinusoidal(steps: int, dim: int, device=None) -> torch.Tensor:
    pos = torch.arange(steps, device=device, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, device=device, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(steps, dim, device=device)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq[: dim // 2])
    return pe


class ActionEncoder(nn.Module):
    """E_a: MLP 3→hidden→D with ReLU on each waypoint, plus sinusoidal step encoding."""

    def __init__(self, width: int, hidden: int, scale: float):
        super().__init__()
        self.scale = scale
        self.mlp = nn.Sequential(nn.Linear(3, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, width))

    def forward(self, waypoints: torch.Tensor) -> torch.Tensor:
        x = torch.cat([waypoints[..., :2] / self.scale, waypoints[..., 2:3]], dim=-1)
        h = self.mlp(x)
        return h + sinusoidal(h.shape[-2], h.shape[-1], h.device).to(h.dtype)


class Attention(nn.Module):
    """Multi-head attention with nn.MultiheadAttention's parameters (``in_proj_weight``,
    ``in_proj_bias``, ``out_proj``), so checkpoints of either load into the other.

    It skips MultiheadAttention's batch-first transposes and contiguous copies: on a 2-core CPU
    those copies of the M×H candidate tokens cost about as much as the attention itself.
    """

    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.dropout = dropout
        self.in_proj_weight = nn.Parameter(torch.empty(3 * width, width))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * width))
        self.out_proj = nn.Linear(width, width)
        nn.init.xavier_uniform_(self.in_proj_weight)
        nn.init.zeros_(self.out_proj.bias)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None, causal: bool = False) -> torch.Tensor:
        """x [N, L, D] attends to itself (memory None) or to memory [N, S, D] → [N, L, D]."""
        n, length, d = x.shape
        split = (n, -1, self.heads, d // self.heads)
        if memory is None:
            q, k, v = F.linear(x, self.in_proj_weight, self.in_proj_bias).view(n, length, 3, *split[2:]).permute(2, 0, 3, 1, 4)
        else:
            q = F.linear(x, self.in_proj_weight[:d], self.in_proj_bias[:d]).view(split).transpose(1, 2)
            kv = F.linear(memory, self.in_proj_weight[d:], self.in_proj_bias[d:])
            k, v = kv.view(n, memory.shape[1], 2, *split[2:]).permute(2, 0, 3, 1, 4)
        drop = self.dropout if self.training else 0.0
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=drop, is_causal=causal)
        return self.out_proj(out.transpose(1, 2).reshape(n, length, d))


class CandidateDecoderLayer(nn.Module):
    """Pre-norm Transformer decoder layer over M candidate sequences that share one memory.

    Self-attention runs within each sequence (causal over steps); cross-attention treats the
    M×H queries of an observation as one sequence against that observation's memory, so the
    memory's keys and values are computed once per observation, not once per candidate.
    """

    def __init__(self, width: int, heads: int, ffn: int, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(width)
        self.self_attn = Attention(width, heads, dropout)
        self.norm2 = nn.LayerNorm(width)
        self.cross_attn = Attention(width, heads, dropout)
        self.norm3 = nn.LayerNorm(width)
        self.ffn = nn.Sequential(nn.Linear(width, ffn), nn.GELU(), nn.Dropout(dropout), nn.Linear(ffn, width))

    def attend_within(self, x: torch.Tensor, causal: bool) -> torch.Tensor:
        """The self-attention block alone: it reads no memory (the part a fixed candidate set can cache)."""
        b, m, h, d = x.shape
        return x + self.self_attn(self.norm1(x).reshape(b * m, h, d), causal=causal).reshape(b, m, h, d)

    def attend_memory(self, x: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """The cross-attention and feed-forward blocks."""
        b, m, h, d = x.shape
        x = x + self.cross_attn(self.norm2(x).reshape(b, m * h, d), memory).reshape(b, m, h, d)
        return x + self.ffn(self.norm3(x))

    def forward(self, x: torch.Tensor, memory: torch.Tensor, causal: bool) -> torch.Tensor:
        return self.attend_memory(self.attend_within(x, causal), memory)


class CandidateDecoder(nn.Module):
    def __init__(self, width: int, heads: int, ffn: int, layers: int, dropout: float, causal: bool = True):
        super().__init__()
        self.layers = nn.ModuleList(CandidateDecoderLayer(width, heads, ffn, dropout) for _ in range(layers))
        self.norm = nn.LayerNorm(width)
        self.causal = causal

    def forward(self, x: torch.Tensor, memory: torch.Tensor, first_attended: bool = False) -> torch.Tensor:
        """x [B, M, H, D] (M sequences of H tokens per memory), memory [B, N, D].

        ``first_attended``: x already went through the first layer's self-attention block
        (:meth:`attend_first`), which depends on x alone.
        """
        for i, layer in enumerate(self.layers):
            x = layer.attend_memory(x, memory) if i == 0 and first_attended else layer(x, memory, self.causal)
        return self.norm(x)

    def attend_first(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers[0].attend_within(x, self.causal)


def with_mirror_images(obs: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror averaging's batch: the pairs as given, then their left-right mirror images."""
    return torch.cat([obs, obs.flip(-1)]), torch.cat([goal, goal.flip(-1)])


def mean_of_views(x: torch.Tensor | None, pairs: int) -> torch.Tensor | None:
    """The mean of a :func:`with_mirror_images` batch's first ``pairs`` rows and their mirror images' rows."""
    return None if x is None else 0.5 * (x[:pairs] + x[pairs:])


class Context(NamedTuple):
    """Encoded images of a batch of observations: what the predictor and discriminator attend to."""

    obs: torch.Tensor  # [B, N, D] memory of the predictor
    goal: torch.Tensor  # [B, N, D] memory of the discriminator


class WorldModelOutput(NamedTuple):
    """What :meth:`WorldModel.forward` returns, whichever heads were asked for."""

    scores: torch.Tensor  # compatibility C [B, (G,) M, H]
    pose: torch.Tensor | None = None  # goal-pose head [B, (G,) 4] (x/scale, y/scale, cos θ, sin θ), with_pose only
    events: torch.Tensor | None = None  # event-head hazard logits [B, (G,) M, H], with_events only


@dataclass
class WMLossConfig:
    """The world model's training loss (design.md §2): ``WorldModel.loss`` reads it."""

    kind: Literal["mse_log", "mse", "infonce", "contrastive_ranking"] = field("mse_log", help="loss variant (design.md §2)")
    yaw_weight: float = field(0.0, help="λ: add λ·|Δθ| to the label distance")
    pose_weight: float = field(0.0, help="weight of the auxiliary goal-pose loss (needs model.pose_head; 0: none)")
    event_weight: float = field(0.0, help="weight of the contact event loss, BCE on the observation's own future only (needs model.event_head and a dataset with collision flags; 0: none)")
    event_sequence: Literal["realised", "intended"] = field("realised", help="the own future the event head learns from: realised (odometry) or intended (the motion before a contact carried on through it, lwmnav.data.loader.intended_waypoints)")


class WorldModel(nn.Module):
    def __init__(self, cfg: WorldModelConfig, loss: WMLossConfig | None = None):
        super().__init__()
        self.cfg = cfg
        self.loss_cfg = loss or WMLossConfig()  # what :meth:`loss` trains with; not saved with the weights
        # Tokens of the last candidate set scored through :meth:`score` (planners score the same
        # one at every control step): (parameter key, candidates, tokens), see
        # :meth:`_shared_candidate_tokens` for when it is dropped. Not a buffer: never saved.
        self._candidate_memo: tuple[tuple[tuple[int, int], ...], torch.Tensor, torch.Tensor] | None = None
        # Early fusion stacks observation and goal into one 6-channel image.
        in_chans = 6 if cfg.goal_prompting == "early_fusion" else 3
        if self.croco_cross_view:
            # CroCo's own pretrained decoder is the cross-view module (its size comes from the
            # checkpoint, not `cross_view_layers`); it reads the encoder's 768-wide tokens and
            # gives decoder-wide ones, so the observation needs its own projection.
            e = cfg.encoder
            self.encoder, self.cross_view = build_croco(e.weights, e.in_chans, e.frozen, decoder=True)
            self.project_cross_view = nn.Linear(self.cross_view.width, cfg.width)
        else:
            self.encoder = build_encoder(dataclasses.replace(cfg.encoder, in_chans=in_chans))
            if cfg.context_frames:
                # The past frames come after observation and goal, so a pose-pretrained
                # 6-channel encoder loads as it is and starts out ignoring them.
                widen_input(self.encoder, cfg.context_frames, mean=cfg.context_init == "mean")
        self.project = nn.Linear(encoder_width(cfg.encoder), cfg.width)
        if cfg.goal_prompting == "cross_view" and not self.croco_cross_view:
            # CroCo-style cross-view blocks: observation tokens self-attend, then attend to the goal's.
            self.cross_view = CandidateDecoder(cfg.width, cfg.heads, cfg.ffn, cfg.cross_view_layers, cfg.dropout, causal=False)
            if cfg.cross_view_weights:
                from lwmnav.models.pose import load_cross_view_weights  # pose.py builds on this module's blocks

                load_cross_view_weights(self, cfg.cross_view_weights)
        self.actions = ActionEncoder(cfg.width, cfg.action_hidden, cfg.action_scale)
        self.predictor = CandidateDecoder(cfg.width, cfg.heads, cfg.ffn, cfg.predictor_layers, cfg.dropout)
        self.discriminator = CandidateDecoder(cfg.width, cfg.heads, cfg.ffn, cfg.discriminator_layers, cfg.dropout)
        self.head = nn.Linear(cfg.width, 1)
        if cfg.pose_head:
            # (x, y) in units of action_scale and (cos θ, sin θ): targets of comparable size.
            self.pose = nn.Sequential(nn.LayerNorm(cfg.width), nn.Linear(cfg.width, 2 * cfg.width), nn.GELU(), nn.Linear(2 * cfg.width, 4))
        if cfg.event_head:
            # One hazard logit per step: P(first contact at step j | no contact before j). The
            # cumulative P(contact by step j) built from it can only grow along a sequence.
            self.event = nn.Sequential(nn.Linear(cfg.width, cfg.width), nn.GELU(), nn.Linear(cfg.width, 1))

    @property
    def image_size(self) -> int:
        return self.cfg.encoder.image_size

    @property
    def goal_in_encoder(self) -> bool:
        return self.cfg.goal_prompting != "none"

    @property
    def croco_cross_view(self) -> bool:
        """LWM-B-P: goal prompting through the CroCo decoder (lwmnav.models.croco)."""
        return self.cfg.goal_prompting == "cross_view" and self.cfg.encoder.kind == "croco_v2_base"

    def _tokens(self, images: torch.Tensor) -> torch.Tensor:
        return self.project(self.encoder(images))

    def encode(self, obs: torch.Tensor, goal: torch.Tensor) -> Context:
        """obs [B, 3, h, w], goal [B, 3, h, w] → Context (one encoder pass per image).

        With ``context_frames`` K, obs is [B, 3·(1 + K), h, w], the current frame first
        (:class:`lwmnav.data.loader.FrameContext`).
        """
        check_observation(obs, self.cfg.frame_context, "world model")
        if self.cfg.goal_prompting == "early_fusion":
            fused = self._tokens(early_fusion_input(obs, goal, self.cfg.frame_context))
            return Context(fused, fused)
        if self.croco_cross_view:
            obs_feat, goal_feat = self.encoder(obs), self.encoder(goal)
            return Context(self.project_cross_view(self.cross_view(obs_feat, goal_feat)), self.project(goal_feat))
        obs_tokens = self._tokens(obs)
        goal_tokens = self._tokens(goal)
        if self.cfg.goal_prompting == "cross_view":
            obs_tokens = self.cross_view(obs_tokens[:, None], goal_tokens)[:, 0]
        return Context(obs_tokens, goal_tokens)

    def goal_pose(self, ctx: Context) -> torch.Tensor:
        """The pose head on the goal-prompted observation tokens → [B, 4] (x/scale, y/scale, cos θ, sin θ)."""
        if not self.cfg.pose_head:
            raise ValueError("this world model has no pose head (model.pose_head: false)")
        return self.pose(ctx.obs.mean(dim=1))

    def predict(self, memory: torch.Tensor, waypoints: torch.Tensor) -> torch.Tensor:
        """memory [B, N, D], waypoints [B, M, H, 3] (metres) → ẑ [B, M, H, D]."""
        return self.predictor(self.actions(waypoints), memory)

    def discriminate(self, z: torch.Tensor, goal_memory: torch.Tensor) -> torch.Tensor:
        """ẑ [B, M, H, D], goal memory [B, N, D] → C [B, M, H]."""
        return self.head(self.discriminator(z, goal_memory)).squeeze(-1)

    def event_logits(self, z: torch.Tensor) -> torch.Tensor:
        """ẑ [..., H, D] → hazard logits [..., H] of the event head."""
        if not self.cfg.event_head:
            raise ValueError("this world model has no event head (model.event_head: false)")
        return self.event(z).squeeze(-1)

    def forward(self, obs: torch.Tensor, goal: torch.Tensor, waypoints: torch.Tensor, with_pose: bool = False,
                with_events: bool = False) -> WorldModelOutput:
        """Compatibility of every candidate step with the goal, as ``WorldModelOutput.scores``.

        goal [B, 3, h, w] → C [B, M, H]; several goals per observation, goal [B, G, 3, h, w]
        → C [B, G, M, H] (without goal prompting the prediction pass is shared by the G goals).
        ``with_pose`` (models with a pose head) fills ``pose`` [B, (G,) 4], and ``with_events``
        (models with an event head) ``events``, the hazard logits [B, (G,) M, H], both from the
        same passes; a head not asked for is None.
        """
        if goal.dim() == 5:
            return self._forward_goals(obs, goal, waypoints, with_pose, with_events)
        ctx = self.encode(obs, goal)
        z = self.predict(ctx.obs, waypoints)
        return WorldModelOutput(self.discriminate(z, ctx.goal), self.goal_pose(ctx) if with_pose else None,
                                self.event_logits(z) if with_events else None)

    def _forward_goals(self, obs: torch.Tensor, goals: torch.Tensor, waypoints: torch.Tensor, with_pose: bool = False,
                       with_events: bool = False) -> WorldModelOutput:
        b, g = goals.shape[:2]
        if self.goal_in_encoder:
            obs_rep = obs.repeat_interleave(g, dim=0)
            out = self.forward(obs_rep, goals.flatten(0, 1), waypoints.repeat_interleave(g, dim=0), with_pose, with_events)
            return WorldModelOutput(*(None if o is None else o.reshape(b, g, *o.shape[1:]) for o in out))
        if with_pose:
            raise ValueError("with_pose needs goal prompting (a pose head)")
        obs_tokens = self._tokens(obs)
        goal_tokens = self._tokens(goals.flatten(0, 1))
        z = self.predict(obs_tokens, waypoints)  # [B, M, H, D], once for all goals
        c = self.discriminate(z.repeat_interleave(g, dim=0), goal_tokens).reshape(b, g, *z.shape[1:3])
        # Without goal prompting ẑ does not see the goal, so the events are the same for every goal.
        events = self.event_logits(z)[:, None].expand(b, g, *z.shape[1:3]) if with_events else None
        return WorldModelOutput(c, None, events)

    @torch.no_grad()
    def score(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """obs [3, h, w] or [B, …], goal likewise, candidates [M, H, 3] or [B, M, H, 3] → C [(B,) M, H].

        Candidates shared by the batch ([M, H, 3]) go through the action encoder and the
        predictor's first self-attention once, and are remembered for the next call: a planner
        scores the same 64 candidates at every control step.
        """
        return self._score(obs, goal, candidates, events=False)[0]

    @torch.no_grad()
    def score_events(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """As :meth:`score`, plus the event head's P(contact by step j) for every candidate
        step, from the same pass: (C, p), both [(B,) M, H]."""
        return self._score(obs, goal, candidates, events=True)

    def _score(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor, events: bool):
        single = obs.dim() == 3
        if single:
            obs, goal = obs[None], goal[None]
        # A model cast to bfloat16 (`.to(torch.bfloat16)`, for CPUs with AMX) takes float32
        # inputs as they come and still returns float32 scores.
        dtype = self.head.weight.dtype
        obs, goal, candidates = obs.to(dtype), goal.to(dtype), candidates.to(dtype)
        b = obs.shape[0]
        mirror = self.cfg.mirror_average
        if mirror:  # the mirrored pairs ride in the same batch, after the pairs as given
            obs, goal = with_mirror_images(obs, goal)
            # shared [M, H, 3] → [2M, H, 3] (one cached token set); per pair [B, M, H, 3] → [2B, M, H, 3]
            candidates = torch.cat([candidates, mirror_waypoints(candidates)])
        ctx = self.encode(obs, goal)
        if candidates.dim() == 3:
            tokens = self._shared_candidate_tokens(candidates)
            if mirror:
                m = candidates.shape[0] // 2
                tokens = torch.cat([tokens[:, :m].expand(b, -1, -1, -1), tokens[:, m:].expand(b, -1, -1, -1)])
            z = self.predictor(tokens.expand(obs.shape[0], *tokens.shape[1:]), ctx.obs, first_attended=True)
        else:
            z = self.predict(ctx.obs, candidates)
        c = self.discriminate(z, ctx.goal).float()
        p = contact_probability(self.event_logits(z).float()) if events else None
        if mirror:
            c, p = mean_of_views(c, b), mean_of_views(p, b)
        return (c[0], None if p is None else p[0]) if single else (c, p)

    def selection_scores(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor,
                         contact_weight: float | None = None) -> torch.Tensor:
        """What a plan maximises: C, or with the event head C + λ·log(1 − p + ε) (design.md §9),
        λ = ``contact_weight`` (default the config's). [(B,) M, H]."""
        return self._selection(obs, goal, candidates, contact_weight)[0]

    def _selection(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor,
                   contact_weight: float | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(selection scores, their contact term λ·log(1 − p + ε) or None without one)."""
        weight = self.cfg.contact_weight if contact_weight is None else contact_weight
        if not (self.cfg.event_head and weight):
            return self.score(obs, goal, candidates), None
        c, p = self.score_events(obs, goal, candidates)
        risk = contact_term(p, weight)
        return c + risk, risk

    def _shared_candidate_tokens(self, candidates: torch.Tensor) -> torch.Tensor:
        """candidates [M, H, 3] → their tokens after the predictor's first self-attention [1, M, H, D].

        The tokens are remembered in ``_candidate_memo`` and reused while the candidates are
        equal and the parameters they come from are unchanged. Parameters change in place
        (optimiser steps, ``load_state_dict``: the tensor's version counter moves) or are
        replaced (``.to``, ``.half``: its storage pointer moves), so the memo is keyed on both
        and dropped when either differs; in training mode it is never read (dropout).
        """
        layer = self.predictor.layers[0]
        params = [*self.actions.parameters(), *layer.norm1.parameters(), *layer.self_attn.parameters()]
        # torch's version counter (Tensor._version) is the one record of in-place writes.
        key = tuple((q.data_ptr(), q._version) for q in params)
        memo = self._candidate_memo
        if (not self.training and memo is not None and memo[0] == key and memo[1].shape == candidates.shape
                and memo[1].dtype == candidates.dtype and torch.equal(memo[1], candidates)):
            return memo[2]
        tokens = self.predictor.attend_first(self.actions(candidates[None]))
        self._candidate_memo = (key, candidates.clone(), tokens)
        return tokens

    @torch.no_grad()
    def plan(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor, contact_weight: float | None = None,
             with_still: bool = False) -> "Plan":
        """Best (i*, j*) over candidates [M, H, 3] by :meth:`selection_scores`: the plan is
        sequence i* truncated at j*.

        ``with_still`` also scores standing still (the all-zero sequence, in the same pass)
        and fills ``Plan.still_distance``: exp(−C̄), C̄ its compatibility averaged over the
        steps. C is trained to −log(d + ε), so this reads as the distance to the goal from
        where the robot stands: the signal of the planner's arrival decision.
        """
        if with_still:
            candidates_still = torch.cat([candidates, torch.zeros_like(candidates[:1])])
            scores, risk = self._selection(obs, goal, candidates_still, contact_weight)
            compatibility = scores[-1] if risk is None else scores[-1] - risk[-1]
            still = float(torch.exp(-compatibility.float().mean()))
            scores, risk = scores[:-1], None if risk is None else risk[:-1]
        else:
            scores, risk = self._selection(obs, goal, candidates, contact_weight)
            still = None
        flat = int(torch.argmax(scores))
        i, j = divmod(flat, scores.shape[1])
        return Plan(candidates[i, : j + 1], candidates[i, j], scores, i, j, risk, still)

    @torch.no_grad()
    def still_compatibility(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """C̄ of standing still (the all-zero sequence, its compatibility averaged over the
        steps) for a batch: obs, goal [B, 3, h, w] → [B]."""
        still = torch.zeros(1, self.cfg.horizon, 3, device=obs.device)
        return self.score(obs, goal, still)[:, 0].mean(dim=-1)

    @torch.no_grad()
    def still_distance(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """exp(−C̄) of standing still for a batch: obs, goal [B, 3, h, w] → [B] (see :meth:`plan`)."""
        return torch.exp(-self.still_compatibility(obs, goal))

    @torch.no_grad()
    def score_with_still(self, obs: torch.Tensor, goal: torch.Tensor, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`score` of candidates [M, H, 3] and :meth:`still_distance`, from one pass (the
        still sequence scored as one more candidate): (C [B, M, H], exp(−C̄) [B])."""
        c = self.score(obs, goal, torch.cat([candidates, torch.zeros_like(candidates[:1])]))
        return c[:, :-1], torch.exp(-c[:, -1].mean(dim=-1))

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss on a batch of :class:`lwmnav.data.samples.WorldModelSamples`
        (design.md §2), weighted by :attr:`loss_cfg`: the compatibility loss of the candidates
        against their distance to the goal pose, plus the goal-pose and contact-event losses
        where their weights are set. Candidate 0 is the ground truth."""
        lc = self.loss_cfg
        wp, mask, steps = batch["waypoints"], batch["mask"], batch["goal_step"]  # [B,M,H,3] [B,M,H] [B,G]
        b, g = steps.shape
        intended = batch.get("event_waypoints")  # [B, H, 3]: the own future as meant, for the event head only
        with_intended = wp if intended is None else torch.cat([wp, intended[:, None]], dim=1)
        out = self(batch["obs"], batch["goal"], with_intended, with_pose=bool(lc.pose_weight), with_events=bool(lc.event_weight))
        scores, pred_pose, hazards = out.scores, out.pose, out.events  # [B, G, M(+1), H], [B, G, 4], [B, G, M(+1), H]
        if intended is not None:
            scores = scores[:, :, : wp.shape[1]]
        goal_pose = wp[:, 0].gather(1, (steps - 1)[..., None].expand(b, g, 3))  # [B, G, 3]
        wp_g = wp[:, None].expand(b, g, *wp.shape[1:])
        d = goal_distances(wp_g, goal_pose[..., :2], lc.yaw_weight, goal_pose[..., 2])
        loss = compatibility_loss(
            scores.flatten(0, 1), d.flatten(0, 1), mask[:, None].expand(b, g, *mask.shape[1:]).flatten(0, 1), steps.flatten(), lc.kind
        )
        logged = {}
        if lc.pose_weight:
            pose = goal_pose.flatten(0, 1)
            target = torch.cat([pose[:, :2] / self.cfg.action_scale, torch.cos(pose[:, 2:]), torch.sin(pose[:, 2:])], dim=1)
            pose_loss = F.smooth_l1_loss(pred_pose.flatten(0, 1), target)
            loss = loss + lc.pose_weight * pose_loss
            logged["pose_loss"] = float(pose_loss.detach())
        if lc.event_weight:
            # Only candidate 0, the observation's own future, has a known outcome (design.md §9).
            contact, known = batch["contact"], batch["contact_mask"]  # [B, H]
            own = hazards[:, :, 0 if intended is None else -1]  # [B, G, H]
            events = event_loss(own, contact[:, None].expand_as(own), known[:, None].expand_as(own))
            loss = loss + lc.event_weight * events
            logged["event_loss"] = float(events.detach())
        return loss, logged


class Plan(NamedTuple):
    waypoints: torch.Tensor  # [j*+1, 3]
    goal_pose: torch.Tensor  # [3] predicted goal pose in the robot frame
    scores: torch.Tensor  # [M, H]
    index: int
    step: int
    risk: torch.Tensor | None = None  # [M, H] the contact term inside scores (None: compatibility alone)
    still_distance: float | None = None  # exp(−C̄) of standing still (``plan(with_still=True)``), else None


# ---------------------------------------------------------------------------------------
# Labels and losses (design.md §2)

LABEL_EPS = 0.01


def wrap_angle_tensor(angle: torch.Tensor) -> torch.Tensor:
    """Radians wrapped to [−π, π), on tensors (differentiable; :func:`lwmnav.actions.wrap_angle`
    is the NumPy one, closed at +π)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def goal_distances(waypoints: torch.Tensor, goal_xy: torch.Tensor, yaw_weight: float = 0.0, goal_yaw: torch.Tensor | None = None) -> torch.Tensor:
    """d_ij = ‖w^i_j[xy] − w^gt_g[xy]‖ (+ λ·|wrap(Δθ)|): waypoints [..., M, H, 3], goal_xy [..., 2]."""
    d = torch.linalg.norm(waypoints[..., :2] - goal_xy[..., None, None, :], dim=-1)
    if yaw_weight and goal_yaw is not None:
        dtheta = wrap_angle_tensor(waypoints[..., 2] - goal_yaw[..., None, None])
        d = d + yaw_weight * dtheta.abs()
    return d


def log_distance_label(d: torch.Tensor, eps: float = LABEL_EPS) -> torch.Tensor:
    """ℓ_ij = −log(d_ij + ε)."""
    return -torch.log(d + eps)


LossKind = Literal["mse_log", "mse", "infonce", "contrastive_ranking"]


def compatibility_loss(
    scores: torch.Tensor,
    distances: torch.Tensor,
    mask: torch.Tensor,
    goal_step: torch.Tensor,
    kind: LossKind = "mse_log",
    margin: float = 0.1,
    ranking_pairs: int = 256,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """scores/distances/mask [B, M, H]; goal_step [B] (1-based step of the ground truth, candidate 0)."""
    maskf = mask.float()
    if kind == "mse_log":
        return ((scores - log_distance_label(distances)) ** 2 * maskf).sum() / maskf.sum().clamp_min(1)
    if kind == "mse":
        return ((scores + distances) ** 2 * maskf).sum() / maskf.sum().clamp_min(1)
    b, m, h = scores.shape
    logits = scores.masked_fill(~mask, float("-inf")).reshape(b, m * h)
    positive = goal_step.long() - 1  # candidate 0, step g
    nce = F.cross_entropy(logits, positive)
    if kind == "infonce":
        return nce
    if kind != "contrastive_ranking":
        raise ValueError(f"unknown loss {kind!r}; expected mse_log, mse, infonce or contrastive_ranking")
    flat_s, flat_d, flat_m = scores.reshape(b, -1), distances.reshape(b, -1), mask.reshape(b, -1)
    a = torch.randint(0, m * h, (b, ranking_pairs), generator=generator, device=scores.device)
    c = torch.randint(0, m * h, (b, ranking_pairs), generator=generator, device=scores.device)
    valid = flat_m.gather(1, a) & flat_m.gather(1, c)
    closer = torch.sign(flat_d.gather(1, c) - flat_d.gather(1, a))  # +1 when a is closer to the goal
    hinge = F.relu(margin - closer * (flat_s.gather(1, a) - flat_s.gather(1, c)))
    rank = (hinge * (valid & (closer != 0))).sum() / (valid & (closer != 0)).sum().clamp_min(1)
    return nce + rank
