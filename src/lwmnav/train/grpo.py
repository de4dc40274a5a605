"""`lwmnav train grpo`: reinforce a token policy inside a frozen world model (design.md §6).

For each (observation, goal) pair of half B (frames only, no poses): sample ``group_size``
sequences from the policy at ``temperature``; the reward of a sequence is the frozen world
model's selection score at its last step (compatibility, minus the contact risk when it has an event head, design.md §9); advantages are normalised within the group; the loss
is the clipped sequence-level ratio objective plus β·KL to the frozen initial policy (k3
estimator, per token).

One optimiser step per sampled batch (TRL's GRPO default, one iteration per generation): the
sampling policy is the policy before the step, so the ratio is 1 in value (its gradient is
the policy gradient) and the clip bounds nothing yet; re-using a batch for several steps is
not built. It runs in the project's one trainer (DDP, checkpoints, resume, TensorBoard); the
caller may pass an ``evaluate`` that reports the true PE on test samples (poses read by the
evaluation only) beside the reward, so that reward hacking shows.
"""

from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from lwmnav.config import ConfigError, field, save_config
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import FrameContext, ImageConfig, context_of
from lwmnav.data.samples import UnlabeledPairs
from lwmnav.arrival import ArrivalRule
from lwmnav.models.policy import LWMPolicy
from lwmnav.runs import RunDir
from lwmnav.train.policy import load_policy
from lwmnav.train.trainer import TrainConfig, check_run_dir, train
from lwmnav.arrival import ArrivalError, read_rule
from lwmnav.train.wm import load_world_model


@dataclass
class GRPOConfig:
    group_size: int = field(8, help="M_gen: sequences sampled per (observation, goal) pair")
    temperature: float = field(1.0, help="τ: sampling temperature")
    clip_eps: float = field(0.2, help="ε: ratio clip range [1-ε, 1+ε]")
    kl_beta: float = field(0.01, help="β: weight of the KL to the initial policy (k3 estimator)")
    stop_reward: float = field(1.0, help="a policy with a STOP token: where the reward model's arrival rule places the goal within reach a STOP earns the best candidate's score plus this, elsewhere standing still's compatibility minus this")

    def __post_init__(self) -> None:
        if self.group_size < 2:
            raise ConfigError(f"`group_size` must be ≥ 2 (advantages are normalised within a group). Got {self.group_size}")
        if self.temperature <= 0 or self.clip_eps <= 0 or self.kl_beta < 0:
            raise ConfigError(f"need `temperature` > 0, `clip_eps` > 0, `kl_beta` ≥ 0. Got {self.temperature}, {self.clip_eps}, {self.kl_beta}")


@dataclass
class GRPODataConfig:
    dataset: str = field("", help="dataset folder")
    split: str = field("train_b", help="video split the pairs come from (poses are not read)")
    gap_min: int = field(1, help="smallest goal gap in keyframes (1: the last metre before a goal is in the data)")
    gap_max: int = field(16, help="largest goal gap in keyframes (≤ the world model's horizon)")
    stride: int = field(1, help="an observation every `stride` keyframes")


@dataclass
class GRPOEvalConfig:
    samples: int = field(128, help="standard test samples scored for the true PE every `train.eval_every` steps (0: off)")


@dataclass
class GRPORun:
    """Everything `lwmnav train grpo` needs; saved as the run's config.yaml."""

    policy: str = field("", help="initial policy run folder (any LWM token policy)")
    reward_model: str = field("", help="world-model run folder used as the frozen reward model")
    data: GRPODataConfig = field(default_factory=GRPODataConfig, help="data")
    grpo: GRPOConfig = field(default_factory=GRPOConfig, help="GRPO")
    eval: GRPOEvalConfig = field(default_factory=GRPOEvalConfig, help="true-PE tracking")
    train: TrainConfig = field(
        default_factory=lambda: TrainConfig(lr=1e-5, epochs=1, batch_size=8, warmup_fraction=0.0, eval_every=50), help="optimisation"
    )

    def __post_init__(self) -> None:
        if not self.policy or not self.reward_model or not self.data.dataset:
            raise ConfigError("`policy`, `reward_model` and `data.dataset` must all be given")
        if not self.train.out:
            raise ConfigError("`train.out` must name a run folder. Got ''")


def group_advantages(rewards: torch.Tensor) -> torch.Tensor:
    """rewards [B, G] → (r − mean) / (std + 1e-6) within each group (row)."""
    mean = rewards.mean(dim=1, keepdim=True)
    std = rewards.std(dim=1, keepdim=True, unbiased=False)
    return (rewards - mean) / (std + 1e-6)


def clipped_objective(ratio: torch.Tensor, advantages: torch.Tensor, eps: float) -> torch.Tensor:
    """mean_i min(ρ_i A_i, clip(ρ_i, 1−ε, 1+ε) A_i) (to be maximised)."""
    return torch.minimum(ratio * advantages, ratio.clamp(1 - eps, 1 + eps) * advantages).mean()


def k3_kl(log_p: torch.Tensor, log_ref: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Unbiased, non-negative k3 estimate of KL(π ‖ π_ref) per token, averaged over ``mask``."""
    d = (log_ref - log_p).masked_fill(~mask, 0.0)
    kl = torch.exp(d) - d - 1
    return (kl * mask).sum() / mask.sum().clamp(min=1)


def _batch_seed(seed: int, index: torch.Tensor) -> int:
    digest = hashlib.sha256(np.asarray([seed, *index.tolist()], dtype=np.int64).tobytes()).digest()
    return int.from_bytes(digest[:7], "little")


class GRPOObjective:
    """The per-batch GRPO step around ``policy``, an objective of the shared trainer
    (``loss(batch)``, :class:`lwmnav.train.trainer.Objective`): the reward model and the
    reference stay frozen, the trainer updates and saves the policy."""

    def __init__(self, policy: LWMPolicy, reward_model: torch.nn.Module, reference: LWMPolicy, cfg: GRPOConfig, seed: int,
                 stop_rule: ArrivalRule | None = None, candidates: torch.Tensor | None = None):
        self.policy = policy
        self.reward_model = reward_model.eval().requires_grad_(False)
        self.reference = reference.eval().requires_grad_(False)
        self.cfg = cfg
        self.seed = seed
        # the reward model's arrival rule and candidate set, for a policy that can answer STOP
        self.stop_rule = stop_rule
        if stop_rule is not None and candidates is None:
            raise ValueError("a STOP reward needs the reward model's candidate set (the best motion it is compared with)")
        self.candidates = candidates

    def stop_rewards(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """What a STOP earns for each pair [B]. Where the reward model's arrival rule says the
        goal is within reach (exp(−C̄) ≤ its threshold, C̄ standing still's compatibility), the
        best selection score of its candidate set plus ``stop_reward``: arriving beats every
        motion. Elsewhere C̄ minus ``stop_reward``: stopping short costs."""
        still = self.reward_model.still_compatibility(obs, goal)
        arrived = torch.exp(-still) <= self.stop_rule.threshold
        best = self.reward_model.selection_scores(obs, goal, self.candidates.to(obs.device)).flatten(1).max(dim=1).values
        return torch.where(arrived, best + self.cfg.stop_reward, still - self.cfg.stop_reward)

    def rewards(self, obs: torch.Tensor, goal: torch.Tensor, waypoints: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """The planner's selection score at each sequence's last step: compatibility, and with
        an event head C + λ·log(1 − p + ε), p = P(contact by that step) (design.md §9), so the
        policy is rewarded for what the planner would choose. waypoints [B, G, L, 3],
        lengths [B, G] → [B, G]."""
        horizon = self.reward_model.cfg.horizon
        if waypoints.shape[2] > horizon:
            raise ConfigError(f"policy sequences of {waypoints.shape[2]} steps exceed the reward model's horizon {horizon}")
        pad = waypoints[:, :, -1:].expand(-1, -1, horizon - waypoints.shape[2], -1)  # never read: the model is causal
        selection = self.reward_model.selection_scores(obs, goal, torch.cat([waypoints, pad], dim=2))  # [B, G, H]
        return selection.gather(2, (lengths.clamp(min=1) - 1)[..., None])[..., 0]

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        policy = self.policy
        # The pairs carry the past frames the policy or the reward model reads (context_frames,
        # one stride): each takes its own leading share of the stack.
        frames, goal = batch["obs"], batch["goal"]
        obs = frames[:, : context_of(policy).channels]
        frames = frames[:, : context_of(self.reward_model).channels]
        b, g = obs.shape[0], self.cfg.group_size
        self.reward_model.to(obs.device)
        self.reference.to(obs.device)
        obs_g, goal_g = obs.repeat_interleave(g, 0), goal.repeat_interleave(g, 0)
        generator = torch.Generator(device=obs.device).manual_seed(_batch_seed(self.seed, batch["index"]))
        with torch.no_grad():
            was_training = policy.training
            policy.eval()  # sample from the policy as it acts (no dropout)
            gen = policy.generate(obs_g, goal_g, temperature=self.cfg.temperature, generator=generator)
            policy.train(was_training)
            decoded = policy.decode(gen.tokens[:, :-1])  # the last position can only be [END]
            rewards = self.rewards(frames, goal, decoded.waypoints.view(b, g, -1, 3), decoded.lengths.view(b, g))
            if self.stop_rule is not None:
                stops = decoded.lengths.view(b, g) == 0
                rewards = torch.where(stops, self.stop_rewards(frames, goal)[:, None].expand(b, g), rewards)
            advantages = group_advantages(rewards).flatten()
            ref_logits = self.reference(obs_g, goal_g, self.reference.teacher_inputs(gen.tokens))
            ref_lp, _ = self.reference.token_log_probs(ref_logits, gen.tokens, self.cfg.temperature)
        logits = policy(obs_g, goal_g, policy.teacher_inputs(gen.tokens))
        lp, entropy = policy.token_log_probs(logits, gen.tokens, self.cfg.temperature)
        mask = gen.tokens != policy.pad
        ratio = torch.exp(lp.sum(1) - gen.log_probs.sum(1))
        objective = clipped_objective(ratio, advantages, self.cfg.clip_eps)
        kl = k3_kl(lp, ref_lp, mask)
        loss = -objective + self.cfg.kl_beta * kl
        clipped = ((ratio - 1).abs() > self.cfg.clip_eps).float().mean()
        return loss, {
            "reward": float(rewards.mean()),
            "reward_std": float(rewards.std(dim=1, unbiased=False).mean()),
            "kl": float(kl.detach()),
            "clip_fraction": float(clipped),
            "entropy": float((entropy.detach() * mask).sum() / mask.sum()),
            "steps": float(decoded.lengths.float().mean()),
            "stops": float((decoded.lengths == 0).float().mean()),
        }


def shared_context(policy: FrameContext, reward: FrameContext) -> FrameContext:
    """One stack of past frames that holds both models' (each reads its leading share): they
    must be as far apart, where both have any."""
    if policy.frames and reward.frames and policy.stride != reward.stride:
        raise ConfigError(f"the policy's past frames are {policy.stride} keyframes apart and the reward model's {reward.stride}: "
                          "GRPO feeds both from one stack, so the strides must match")
    return FrameContext(max(policy.frames, reward.frames), policy.stride if policy.frames else reward.stride)


def train_grpo(run: GRPORun, evaluate: Callable[[torch.nn.Module], dict[str, float]] | None = None) -> dict:
    policy = load_policy(run.policy)
    reference = copy.deepcopy(policy)
    reward_model = load_world_model(run.reward_model)
    if run.data.gap_max > reward_model.cfg.horizon:
        raise ConfigError(f"`data.gap_max` ({run.data.gap_max}) exceeds the reward model's horizon {reward_model.cfg.horizon}")
    if policy.cfg.horizon > reward_model.cfg.horizon:
        raise ConfigError(f"the policy's horizon {policy.cfg.horizon} exceeds the reward model's {reward_model.cfg.horizon}")
    size = policy.image_size
    if reward_model.cfg.encoder.image_size != size:
        raise ConfigError(f"the policy sees {size}-px images but the reward model {reward_model.cfg.encoder.image_size}-px")
    ds = NavDataset(run.data.dataset)
    pairs = UnlabeledPairs(ds.unlabeled(run.data.split), ImageConfig(size=(size, size)), run.data.gap_min, run.data.gap_max, run.data.stride, run.train.seed,
                           context=shared_context(context_of(policy), context_of(reward_model)))
    out = Path(run.train.out)
    check_run_dir(run.train, run)  # before the run folder gets the policy config
    out.mkdir(parents=True, exist_ok=True)
    save_config(policy.cfg, RunDir(out).model_config_file("policy"))
    stop_rule = None
    if policy.cfg.stop_token:
        stop_rule = read_rule(run.reward_model, "still_compatibility", reward_model) if hasattr(reward_model, "still_distance") else None
        if stop_rule is None:
            raise ArrivalError(f"the policy answers STOP (model.stop_token), and its reward needs the reward model's arrival rule; "
                               f"{run.reward_model} has no LWM arrival.json (`lwmnav calibrate arrival --run {run.reward_model} --dataset DATA`)")
    candidates = torch.as_tensor(RunDir(run.reward_model).candidates().sequences).float() if stop_rule is not None else None
    objective = GRPOObjective(policy, reward_model, reference, run.grpo, run.train.seed, stop_rule, candidates)
    summary = train(run.train, policy, pairs, run_config=run, progress_desc="train grpo", evaluate=evaluate, objective=objective)
    summary["train_samples"] = len(pairs)
    return summary
