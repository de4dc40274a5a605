"""The graphs ``lwmnav export onnx`` traces (:mod:`lwmnav.deploy.export`): each wraps a trained
model so that its ``forward`` takes what the runtime feeds, uint8 images [S, S, 3] (and a
NoMaD graph's noise), normalises them itself and returns the outputs the runtime reads by
name (``output_names``, :data:`lwmnav.deploy.runtime.OUTPUT_NAMES`)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from lwmnav.models.baselines.bc import decode_actions
from lwmnav.models.baselines.nomad import decode_increments
from lwmnav.models.events import CONTACT_EPS
from lwmnav.data.loader import mirror_waypoints
from lwmnav.models.world_model import mean_of_views, with_mirror_images


class Normalise(nn.Module):
    """uint8 [S, S, 3] → float [1, 3, S, S], (x/255 − mean)/std as :func:`lwmnav.data.loader.to_tensor`."""

    def __init__(self, mean, std):
        super().__init__()
        std_t = torch.tensor(std, dtype=torch.float32)
        self.register_buffer("scale", (1.0 / (255.0 * std_t)).view(1, 3, 1, 1))
        self.register_buffer("offset", (-torch.tensor(mean, dtype=torch.float32) / std_t).view(1, 3, 1, 1))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return image.permute(2, 0, 1)[None].float() * self.scale + self.offset


class PlannerGraph(nn.Module):
    """An LWM's selection scores [M, H] for one fixed candidate set; with ``still`` (a run with
    an arrival rule) also standing still's exp(−C̄), ``still_distance`` [1], from the same pass
    (``WorldModel.plan(with_still=True)``)."""

    def __init__(self, model, candidates: torch.Tensor, contact_weight: float, mean, std, still: bool = False):
        super().__init__()
        self.model = model
        self.normalise = Normalise(mean, std)
        self.contact_weight = float(contact_weight)
        self.still = still
        self.output_names = ["scores", "still_distance"] if still else ["scores"]
        if still:
            candidates = torch.cat([candidates, torch.zeros_like(candidates[:1])])
        self.mirror = bool(model.cfg.mirror_average)
        with torch.no_grad():
            # What WorldModel._shared_candidate_tokens remembers between PyTorch calls; with
            # mirror averaging the mirrored candidates' tokens form a second row, for the flipped pair.
            sets = torch.stack([candidates, mirror_waypoints(candidates)]) if self.mirror else candidates[None]
            self.register_buffer("tokens", model.predictor.attend_first(model.actions(sets)).detach().clone())

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        m = self.model
        obs, goal = self.normalise(observation), self.normalise(goal)
        if self.mirror:
            obs, goal = with_mirror_images(obs, goal)
        ctx = m.encode(obs, goal)
        z = m.predictor(self.tokens, ctx.obs, first_attended=True)
        c = m.discriminate(z, ctx.goal)
        # 1 − p = Π(1 − σ(l)) = exp(Σ log σ(−l)): log(1 − p + ε) as contact_aware(contact_probability(·))
        # gives it, without expm1/log1p, which ONNX lacks.
        survival = torch.exp(torch.cumsum(F.logsigmoid(-m.event_logits(z)), dim=-1)) if self.contact_weight else None
        if self.mirror:  # WorldModel._score averages C and p over both views
            c, survival = mean_of_views(c, 1), mean_of_views(survival, 1)
        raw = c
        if survival is not None:
            c = c + self.contact_weight * torch.log(CONTACT_EPS + survival)
        if not self.still:
            return c[0]
        return c[0, :-1], torch.exp(-raw[0, -1].mean())[None]


class WaypointGraph(nn.Module):
    """A BC policy's metric waypoints [H, 3]; with ``distance`` (a run with an arrival rule)
    also its distance head's reading, ``distance`` [1] (keyframes)."""

    def __init__(self, policy, mean, std, distance: bool = False):
        super().__init__()
        self.policy = policy
        self.normalise = Normalise(mean, std)
        self.distance = distance
        self.output_names = ["waypoints", "distance"] if distance else ["waypoints"]

    def forward(self, observation: torch.Tensor, goal: torch.Tensor):
        actions, distance = self.policy(self.normalise(observation), self.normalise(goal))
        waypoints = decode_actions(actions, self.policy.cfg.action_scale)[0]
        return (waypoints, distance) if self.distance else waypoints


class TokenPolicyGraph(nn.Module):
    """The LWM token policy's greedy decoding (``LWMPolicy.predict``) unrolled over its H + 1
    positions: waypoints [H + 1, 3] and how many are real, length [1].

    One graph call instead of H + 1 from Python. Every position is decoded, where ``generate``
    stops once [END] is out: the positions after it are [PAD] either way.
    """

    output_names = ["waypoints", "length"]

    def __init__(self, policy, mean, std):
        super().__init__()
        self.policy = policy
        self.normalise = Normalise(mean, std)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        p = self.policy
        memory = p.encode(self.normalise(observation), self.normalise(goal))
        inputs = torch.full((1, 1), p.start, dtype=torch.long)
        done = torch.zeros(1, dtype=torch.bool)
        tokens = []
        for pos in range(p.cfg.horizon + 1):
            # generate's own masking rules, not a copy of them
            logits = p._allowed(p.logits(memory, inputs)[:, -1].float(), pos)
            nxt = torch.where(done, torch.full((1,), p.pad, dtype=torch.long), logits.argmax(dim=-1))
            tokens.append(nxt)
            done = done | (nxt == p.end)
            inputs = torch.cat([inputs, nxt[:, None]], dim=1)
        out = p.decode(torch.stack(tokens, dim=1))
        return out.waypoints[0], out.lengths


class NoMaDGraph(WaypointGraph):
    """NoMaD's goal-conditioned sampling (``NoMaDPolicy.predict`` with its noise given) as one
    graph: the images and the reverse process's noise [K, 2, H] (``noise_shape``: x_K, then
    what each step adds) → waypoints [H, 3]; with ``distance`` (a run with an arrival rule)
    also its distance head's reading, ``distance`` [1], from the same context.

    Why the K steps are unrolled in the graph with the noise as an input, rather than the
    U-Net exported alone and DDPM's step run in numpy beside it: one file stays the whole
    navigator (the scheduler's coefficients are constants of the graph, not a second
    implementation of the scheduler in the runtime that could drift from diffusers'), one
    onnxruntime call answers a view instead of K + 1, and the only randomness, the noise, is
    an input, so a given noise gives the same waypoints in ONNX Runtime as in PyTorch and the
    export's parity check can hold both to the same tolerance as the other graphs. The graph
    covers the goal-conditioned navigation the benchmark runs (goal mask off): NoMaD's
    exploration mode (goal masked) is not exported.
    """

    def __init__(self, policy, mean, std, distance: bool = False):
        super().__init__(policy, mean, std, distance)
        self.extra_inputs = {"noise": torch.zeros(policy.noise_shape)}

    def forward(self, observation: torch.Tensor, goal: torch.Tensor, noise: torch.Tensor):
        p = self.policy
        ctx = p.context(self.normalise(observation), self.normalise(goal))  # no goal mask: goal-conditioned
        waypoints = decode_increments(p.denormalise(p.denoise(ctx, noise[None]).transpose(1, 2)))[0]
        return (waypoints, p.distance_head(ctx).squeeze(-1)) if self.distance else waypoints


__all__ = ["NoMaDGraph", "Normalise", "PlannerGraph", "TokenPolicyGraph", "WaypointGraph"]
