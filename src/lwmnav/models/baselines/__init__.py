"""Baseline navigation policies trained on ground-truth actions of half A (design.md §5).

* :mod:`~lwmnav.models.baselines.bc`: ViNT/GNM-like behaviour cloning (and the context
  encoder both baselines share).
* :mod:`~lwmnav.models.baselines.nomad`: NoMaD, a goal-masked diffusion policy.

Both answer :class:`lwmnav.models.policy_api.WaypointPolicy`'s ``predict(obs, goal)`` and
``predict_distance(obs, goal)`` (temporal distance in keyframes).
"""

from lwmnav.models.baselines.bc import BCConfig, BCPolicy, ContextEncoder, ContextEncoderConfig
from lwmnav.models.baselines.nomad import NoMaDConfig, NoMaDPolicy

__all__ = ["BCConfig", "BCPolicy", "ContextEncoder", "ContextEncoderConfig", "NoMaDConfig", "NoMaDPolicy"]

# Baseline world models (design.md §4): both answer the world models' ``score(obs, goal, candidates)``.
from lwmnav.models.baselines.dino_wm import DinoWM, DinoWMConfig
from lwmnav.models.baselines.nwm import NWM, NWMConfig

__all__ += ["NWM", "DinoWM", "DinoWMConfig", "NWMConfig"]
