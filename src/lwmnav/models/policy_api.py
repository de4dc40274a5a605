"""What every navigation policy returns, and the one method evaluators and navigators call.

The LWM token policy, BC and NoMaD all answer ``predict(obs, goal)`` with a
:class:`PolicyOutput`: metric waypoints in the robot frame of the observation (x forward,
y left, yaw counter-clockwise, the convention of :mod:`lwmnav.actions`), padded to a common
length, and how many of them are real. ``eval policy`` scores the last real waypoint against
the goal pose; a navigator executes the first few.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import torch


class PolicyOutput(NamedTuple):
    waypoints: torch.Tensor  # [B, K, 3] metric (x, y, yaw) in the observation's robot frame
    lengths: torch.Tensor  # [B] int64: waypoints[b, :lengths[b]] are real, the rest padding (≥ 1)

    def final(self) -> torch.Tensor:
        """[B, 3]: the last real waypoint of each sample (the policy's goal estimate)."""
        idx = (self.lengths.clamp(min=1) - 1).view(-1, 1, 1).expand(-1, 1, 3)
        return self.waypoints.gather(1, idx)[:, 0]

    def at_step(self, steps: torch.Tensor) -> torch.Tensor:
        """[B, 3]: waypoint at 1-based step ``steps[b]``, clamped to the real ones."""
        idx = (torch.minimum(steps.clamp(min=1), self.lengths.clamp(min=1)) - 1).view(-1, 1, 1).expand(-1, 1, 3)
        return self.waypoints.gather(1, idx.long())[:, 0]


@runtime_checkable
class WaypointPolicy(Protocol):
    """obs, goal: normalised image tensors [B, 3, image_size, image_size] (:func:`lwmnav.data.loader.to_tensor`)."""

    image_size: int

    def predict(self, obs: torch.Tensor, goal: torch.Tensor) -> PolicyOutput: ...
