"""`lwmnav eval nav`: the command above the standard benchmark (:mod:`lwmnav.eval.benchmark`)
and its topomap mode (:mod:`lwmnav.topomap.benchmark`), which it dispatches by ``mode``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from lwmnav.config import ConfigError, field
from lwmnav.eval.benchmark import EvalNavConfig, eval_nav
from lwmnav.topomap.benchmark import TopomapNavConfig, run_topomap_eval


@dataclass
class EvalNavModesConfig(TopomapNavConfig):
    """`lwmnav eval nav`: the standard benchmark, or long-range navigation on topological maps."""

    mode: Literal["standard", "topomap"] = field("standard", help="standard: the benchmark; topomap: maps from prior traversals of "
                                                 "each world, topomap:RUN and route:SPEC navigators (preset configs/nav/topomap.yaml)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mode not in ("standard", "topomap"):
            raise ConfigError(f"`mode` must be standard or topomap. Got {self.mode!r}")
        if self.mode == "topomap" and self.route.subgoal_spacing_m > 0:
            raise ConfigError("topomap mode gives route handover per navigator (route:SPEC, `topomap.route_spacing_m`); "
                              "leave `route.subgoal_spacing_m` at 0")


def eval_nav_modes(cfg: EvalNavModesConfig) -> dict[str, Any]:
    """`lwmnav eval nav` in either mode."""
    if cfg.mode == "topomap":
        return run_topomap_eval(cfg)
    return eval_nav(EvalNavConfig(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(EvalNavConfig)}))


__all__ = ["EvalNavModesConfig", "eval_nav_modes"]
