"""Localisation on a topological map by place scores (design.md §10).

Each step the current view is scored against the nodes within ``window_hops`` edges of the
last estimate (either direction), as ViNT searches a window of its topomap; the best one is
the new estimate. When its residual stays above ``lost_residual_m`` for ``lost_steps``
steps in a row the robot is lost and the whole map is searched, every ``global_every``-th
step (a windowed search around the latest guess in between), until a node comes within
``found_residual_m`` (below the lost threshold: hysteresis, so one good score does not end a
search that one bad score started). The first step searches the whole map.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from lwmnav.config import ConfigError, field
from lwmnav.topomap.graph import TopoMap
from lwmnav.topomap.scoring import PlaceScorer


@dataclass
class LocaliseConfig:
    window_hops: int = field(3, help="nodes within this many edges of the last estimate are searched each step")
    lost_residual_m: float = field(0.8, help="a windowed best residual above this counts towards being lost")
    lost_steps: int = field(3, help="consecutive such steps before the whole map is searched")
    found_residual_m: float = field(0.4, help="a global search ends once a node's residual is below this")
    global_every: int = field(4, help="while lost, the whole map is searched every this many steps (the others search the "
                              "window): a global search over 500 nodes takes about a second, four control steps")

    def __post_init__(self) -> None:
        if self.window_hops < 0 or self.lost_steps < 1 or self.global_every < 1:
            raise ConfigError(f"need `window_hops` ≥ 0, `lost_steps` ≥ 1 and `global_every` ≥ 1. "
                              f"Got {self.window_hops}, {self.lost_steps}, {self.global_every}")
        if not 0 < self.found_residual_m <= self.lost_residual_m:
            raise ConfigError("need 0 < `found_residual_m` ≤ `lost_residual_m` (hysteresis). "
                              f"Got {self.found_residual_m}, {self.lost_residual_m}")


class Estimate(NamedTuple):
    node: int
    residual_m: float
    lost: bool  # the robot counts as lost after this step (the next one searches the whole map)
    searched: int  # nodes scored this step
    global_search: bool


class Localiser:
    """Windowed localisation with a global fallback. The map's images are prepared for the
    scorer once, here; a separate ``goal_scorer`` prepares its own on the first goal."""

    def __init__(self, topomap: TopoMap, scorer: PlaceScorer, cfg: LocaliseConfig | None = None,
                 goal_scorer: PlaceScorer | None = None):
        self.map = topomap
        self.scorer = scorer
        # The goal is located once per task: a scorer with longer reach (more candidates, more
        # steps) finds the node it can be reached from even when no node sits right at it.
        self.goal_scorer = goal_scorer or scorer
        self.cfg = cfg or LocaliseConfig()
        self.nodes = scorer.prepare(topomap.images)
        self._goal_nodes = self.nodes if goal_scorer is None else None
        self.windows = topomap.hop_neighbourhood(self.cfg.window_hops)
        self.reset()

    def reset(self) -> None:
        self.node: int | None = None
        self.lost = True  # nothing known yet: the first step searches the whole map
        self._bad_steps = 0
        self._lost_steps = 0  # steps since the last global search while lost

    def locate(self, image: np.ndarray, candidates: np.ndarray | None = None) -> tuple[int, float]:
        """The best of ``candidates`` (node ids; None: the whole map) for one view, without
        touching the tracking state: (node, residual)."""
        view = self.scorer.prepare(np.asarray(image)[None])
        candidates = np.arange(len(self.map)) if candidates is None else np.asarray(candidates)
        scores = self.scorer.compare(view[np.zeros(len(candidates), dtype=np.int64)], self.nodes[candidates])
        best = int(np.argmin(scores.residual_m))
        return int(candidates[best]), float(scores.residual_m[best])

    def step(self, image: np.ndarray) -> Estimate:
        global_search = self.node is None or (self.lost and self._lost_steps % self.cfg.global_every == 0)
        self._lost_steps = self._lost_steps + 1 if self.lost else 0
        candidates = np.arange(len(self.map)) if global_search else self.windows[self.node]
        node, residual = self.locate(image, candidates)
        self.node = node
        if global_search or self.lost:
            self.lost = residual > self.cfg.found_residual_m
            self._bad_steps = 0
        else:
            self._bad_steps = self._bad_steps + 1 if residual > self.cfg.lost_residual_m else 0
            self.lost = self._bad_steps >= self.cfg.lost_steps
        return Estimate(node, residual, self.lost, len(candidates), global_search)

    def locate_goal(self, image: np.ndarray) -> tuple[int, float]:
        """The node from which the goal view is nearest in reach (score node → goal over the
        whole map): (node, residual)."""
        if self._goal_nodes is None:
            self._goal_nodes = self.goal_scorer.prepare(self.map.images)
        goal = self.goal_scorer.prepare(np.asarray(image)[None])
        scores = self.goal_scorer.compare(self._goal_nodes, goal[np.zeros(len(self.map), dtype=np.int64)])
        best = int(np.argmin(scores.residual_m))
        return best, float(scores.residual_m[best])


__all__ = ["Estimate", "LocaliseConfig", "Localiser"]
