"""Learned navigators: they see nothing but the images (``docs/design.md``, "Navigators").

* :class:`PlannerNavigator`: a world model planning every step (LWM, DINO-WM, NWM); an LWM
  with a calibrated arrival rule stops on its compatibility of standing still.
* :class:`PolicyNavigator`: any waypoint policy (LWM token policy, BC, NoMaD); the token
  policy stops on its STOP token, BC and NoMaD on their distance head with a calibrated rule.
* :class:`lwmnav.navigate.onnx.OnnxNavigator`: a file from ``lwmnav export onnx`` run by
  onnxruntime (torch-free, for a robot's computer).

Each also answers :meth:`goal_distance` for a view where its model can (its own reading of
how far the goal is from there), which goal search (:mod:`lwmnav.navigate.search`) compares
across headings.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from lwmnav.actions import CandidateSet
from lwmnav.data.loader import context_of, prepare_image
from lwmnav.images import check_image
from lwmnav.models.policy_api import WaypointPolicy
from lwmnav.navigate.api import Answer, Navigator
from lwmnav.arrival import ArrivalDecision, ArrivalRule
from lwmnav.navigate.goal_memory import GoalMemory


class ViewHistory:
    """The views of a navigator's last control steps, for a model with past frames
    (``cfg.frame_context``, :class:`lwmnav.data.loader.FrameContext`): one view per step, each
    step driving about ``context_stride`` keyframes."""

    def __init__(self, frames: int):
        self.frames = int(frames)
        self._past: list[torch.Tensor] = []  # the last `frames` views, oldest first

    @classmethod
    def of(cls, model: object) -> "ViewHistory":
        return cls(context_of(model).frames)

    def clear(self) -> None:
        self._past = []

    def observation(self, view: torch.Tensor, remember: bool = True) -> torch.Tensor:
        """``view`` [3, h, w] with the past ones stacked after it, newest first: [3·(1 + frames), h, w]
        (the oldest repeated until there are enough, as the training data clamps at a
        trajectory's first frame). The view then joins the history, unless ``remember`` is false."""
        if not self.frames:
            return view
        past = self._past[::-1] or [view]
        stacked = torch.cat([view] + [past[min(k, len(past) - 1)] for k in range(self.frames)])
        if remember:
            self._past = (self._past + [view])[-self.frames:]
        return stacked


def _decision(arrival: ArrivalRule | ArrivalDecision | None) -> ArrivalDecision | None:
    """The running decision of a rule; a decision (:class:`lwmnav.arrival.WatchOnly`) as it is."""
    if arrival is None or isinstance(arrival, ArrivalDecision):
        return arrival
    return ArrivalDecision(arrival)


class PlannerNavigator(Navigator):
    """A world model planning every step: the best (i*, j*) of the candidate sequences
    (``plan`` of the LWM, DINO-WM or NWM), i.e. candidate i* up to step j*.

    Images are resized to the model's ``image_size`` (centre-cropped first to
    ``crop_aspect`` when the model was trained so). The goal image is prepared once per
    :meth:`reset`; :attr:`last_plan` keeps the latest plan (scores included). With an
    ``arrival`` rule (an LWM's ``arrival.json``, signal ``still_compatibility``) every plan
    also scores standing still, and the navigator says STOP when that reads near enough
    (:class:`lwmnav.arrival.WatchOnly` in its place: it scores it and never stops).
    """

    def __init__(self, world_model: torch.nn.Module, candidates: CandidateSet | np.ndarray | torch.Tensor,
                 device: str = "cpu", crop_aspect: float | None = None, contact_weight: float | None = None,
                 memory: GoalMemory | None = None, arrival: ArrivalRule | ArrivalDecision | None = None):
        self.model = world_model.to(device).eval()
        # λ of contact-aware selection (design.md, "Contact events") for an LWM with an event head; None: the model's own
        self.contact_weight = contact_weight
        # the goal remembered by odometry while it is out of view (lwmnav.navigate.goal_memory)
        self.memory = memory
        seqs = candidates.sequences if isinstance(candidates, CandidateSet) else candidates
        seqs = torch.as_tensor(np.asarray(seqs) if not isinstance(seqs, torch.Tensor) else seqs).float()
        if seqs.dim() != 3 or seqs.shape[-1] != 3:
            raise ValueError(f"candidates must be [M, H, 3]; got {list(seqs.shape)}")
        if arrival is not None and not hasattr(world_model, "still_distance"):
            raise ValueError(f"an arrival rule reads an LWM's compatibility of standing still; a {type(world_model).__name__} has none")
        self.candidates = seqs.to(device)
        self.device = device
        self.crop_aspect = crop_aspect
        self.image_size = int(world_model.image_size)
        self.arrival = _decision(arrival)
        self._goal: torch.Tensor | None = None
        self.last_plan = None
        self.last_goal_distance: float | None = None  # goal_distance of the last view act answered
        self.history = ViewHistory.of(world_model)

    def _tensor(self, image: np.ndarray) -> torch.Tensor:
        return prepare_image(image, self.image_size, self.crop_aspect).to(self.device)

    def sense_odometry(self, pose: Sequence[float]) -> None:
        if self.memory is not None:
            self.memory.sense_odometry(pose)

    def reset(self, goal_image: np.ndarray) -> None:
        """A new run towards ``goal_image``: past views and the goal memory start afresh."""
        self.history.clear()
        self.next_goal(goal_image)

    def next_goal(self, goal_image: np.ndarray) -> None:
        """The next goal of the same run: the past views stay (the robot has not moved), the
        goal memory, which held the previous goal, and the arrival decision start afresh."""
        self._goal = self._tensor(check_image(goal_image, "goal_image"))
        if self.memory is not None:
            self.memory.reset()
        if self.arrival is not None:
            self.arrival.reset()

    def _plan(self, image: np.ndarray, remember: bool = True):
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        options = {} if self.contact_weight is None else {"contact_weight": self.contact_weight}
        if self.arrival is not None:
            options["with_still"] = True
        return self.model.plan(self.history.observation(self._tensor(image), remember), self._goal, self.candidates, **options)

    def goal_distance(self, image: np.ndarray) -> float:
        """How far the model places the goal from this view: exp(−C) of the best candidate
        step (C ≈ −log d), without changing the navigator's state."""
        plan = self._plan(image, remember=False)
        return float(torch.exp(-plan.scores.max()))

    def act(self, image: np.ndarray) -> Answer:
        plan = self._plan(image)
        self.last_plan = plan
        self.last_goal_distance = float(torch.exp(-plan.scores.max()))
        if self.arrival is not None and self.arrival.update(plan.still_distance):
            return Answer.halt(plan.still_distance)
        remembered = None if self.memory is None else self.memory.recall()
        if remembered is None:
            if self.memory is not None:
                self.memory.observe(plan.goal_pose[:2].detach().cpu().double().numpy())
            waypoints = plan.waypoints
        else:
            waypoints = self._towards(remembered, plan)
        return Answer(waypoints.detach().cpu().double().numpy(), False, plan.still_distance)

    def _towards(self, goal_xy: np.ndarray, plan) -> torch.Tensor:
        """The candidate prefix (i, j) ending nearest ``goal_xy`` (robot frame), less its contact
        term where the plan has one: the remembered goal in place of the view's."""
        target = torch.as_tensor(goal_xy, dtype=self.candidates.dtype, device=self.candidates.device)
        scores = -torch.linalg.vector_norm(self.candidates[..., :2] - target, dim=-1)
        if plan.risk is not None:
            scores = scores + plan.risk.to(scores)
        i, j = divmod(int(torch.argmax(scores)), scores.shape[1])
        return self.candidates[i, : j + 1]


class PolicyNavigator(Navigator):
    """Any :class:`lwmnav.models.policy_api.WaypointPolicy` (LWM policy, BC, NoMaD): its
    real waypoints ``waypoints[0, :lengths[0]]`` for the current view and the goal.

    A policy that answers no waypoint at all (``lengths[0] == 0``: the LWM token policy's
    STOP token) stops. A policy with a distance head (``predict_distance``: BC, NoMaD) and an
    ``arrival`` rule (signal ``distance_head``) stops when its predicted distance is near enough.

    ``seed`` (a diffusion policy, NoMaD: ``noise_shape``): every :meth:`act` draws its reverse
    process's noise from ``np.random.default_rng(seed)`` (standard normal float32 [K, 2, H]),
    before the arrival check, exactly as :class:`lwmnav.navigate.onnx.OnnxNavigator` draws it
    for an exported NoMaD, so the same seed gives both the same noise, view by view. None: the
    policy samples from torch's RNG.
    """

    def __init__(self, policy: WaypointPolicy, device: str = "cpu", crop_aspect: float | None = None,
                 arrival: ArrivalRule | ArrivalDecision | None = None, seed: int | None = None):
        if not isinstance(policy, WaypointPolicy):
            raise TypeError(f"policy must have `image_size` and `predict(obs, goal)`; got {type(policy).__name__}")
        if arrival is not None and not hasattr(policy, "predict_distance"):
            raise ValueError(f"an arrival rule reads a policy's distance head; a {type(policy).__name__} has none")
        if seed is not None and not hasattr(policy, "noise_shape"):
            raise ValueError(f"seed draws a diffusion policy's noise; a {type(policy).__name__} samples none")
        self.noise_rng = None if seed is None else np.random.default_rng(seed)
        if isinstance(policy, torch.nn.Module):
            policy = policy.to(device).eval()
        self.policy = policy
        self.device = device
        self.crop_aspect = crop_aspect
        self.arrival = _decision(arrival)
        self._goal: torch.Tensor | None = None
        self.last_goal_distance: float | None = None  # the distance head's reading of the last view act answered
        self.history = ViewHistory.of(policy)

    def _tensor(self, image: np.ndarray) -> torch.Tensor:
        return prepare_image(image, int(self.policy.image_size), self.crop_aspect).to(self.device)

    def reset(self, goal_image: np.ndarray) -> None:
        """A new run towards ``goal_image``: past views start afresh."""
        self.history.clear()
        self.next_goal(goal_image)

    def next_goal(self, goal_image: np.ndarray) -> None:
        self._goal = self._tensor(check_image(goal_image, "goal_image"))[None]
        if self.arrival is not None:
            self.arrival.reset()

    def _distance(self, obs: torch.Tensor) -> float | None:
        if not hasattr(self.policy, "predict_distance"):
            return None
        with torch.no_grad():
            return float(self.policy.predict_distance(obs, self._goal)[0])

    def goal_distance(self, image: np.ndarray) -> float:
        """The distance head's reading for this view (keyframes), without changing the state."""
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        if not hasattr(self.policy, "predict_distance"):
            raise TypeError(f"a {type(self.policy).__name__} has no distance head to score a view with")
        return self._distance(self.history.observation(self._tensor(image), remember=False)[None])

    def act(self, image: np.ndarray) -> Answer:
        if self._goal is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        obs = self.history.observation(self._tensor(image))[None]
        # drawn on every act, STOP or not, as the ONNX navigator feeds its graph every act
        noise = None if self.noise_rng is None else torch.from_numpy(
            self.noise_rng.standard_normal(tuple(self.policy.noise_shape), dtype=np.float32))[None].to(self.device)
        with torch.no_grad():
            if hasattr(self.policy, "predict_with_distance"):  # BC: waypoints and distance from one pass
                out, d = self.policy.predict_with_distance(obs, self._goal)
                distance = float(d[0])
            else:
                out, distance = None, self._distance(obs)
        self.last_goal_distance = distance
        if self.arrival is not None and self.arrival.update(distance):
            return Answer.halt(distance)
        if out is None:
            with torch.no_grad():
                out = self.policy.predict(obs, self._goal) if noise is None else self.policy.predict(obs, self._goal, noise=noise)
        n = int(out.lengths[0])
        if n == 0:
            return Answer.halt(distance)
        return Answer(out.waypoints[0, :n].detach().cpu().double().numpy(), False, distance)


__all__ = ["PlannerNavigator", "PolicyNavigator", "ViewHistory", "prepare_image"]
