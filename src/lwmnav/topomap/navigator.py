"""Long-range navigation on a topological map (design.md §10), behind the :class:`Navigator` API.

    nav = TopologicalNavigator(local, scorer, topomap=TopoMap.load("map.npz"))
    nav.reset(goal_image)               # localise the goal on the map, routes to it
    while not arrived:
        waypoints = nav.act(image)      # localise, next node's image → the local navigator

:meth:`reset` finds the goal's node (the node from which the goal view is nearest in reach)
and the shortest route from every node to it (one Dijkstra run). :meth:`act` localises the
view (:class:`lwmnav.topomap.localise.Localiser`), takes the node ``lookahead`` hops ahead on
the route from there and hands its image to the local navigator (any :class:`Navigator`: LWM
planner, policy, BC). Leaving the route needs no special case: the route is read afresh
from wherever the robot localises, and a step whose node is not on the previous route counts
as a re-plan. Once the goal's node is within ``lookahead`` hops (or ``final_m`` of route) the
goal image itself goes to the local navigator, and stays there until the route back to it
grows beyond ``release_m``. With no route from the robot's node (a one-way chain that does
not lead there) the goal image goes to the local navigator as well.

Nothing here reads the simulator: the episode runner's evaluation reads :attr:`history`
afterwards to score localisation against the true poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lwmnav.config import ConfigError, field
from lwmnav.navigate.api import Answer, Navigator, as_answer
from lwmnav.images import check_image
from lwmnav.topomap.graph import RouteTree, TopoMap
from lwmnav.topomap.localise import LocaliseConfig, Localiser
from lwmnav.topomap.scoring import PlaceScorer

GOAL = -1  # the subgoal is the goal image itself


@dataclass
class TopoNavConfig:
    lookahead: int = field(2, help="the subgoal is the node this many hops ahead on the route")
    final_m: float = field(2.0, help="within this much route of the goal's node, the goal image is the subgoal")
    release_m: float = field(4.0, help="the goal image stays the subgoal until the route to the goal's node exceeds this")
    shortcuts: bool = field(True, help="route over shortcut edges (false: a single-path topomap, as NoMaD)")
    localise: LocaliseConfig = field(default_factory=LocaliseConfig, help="localisation")

    def __post_init__(self) -> None:
        if self.lookahead < 1:
            raise ConfigError(f"`lookahead` must be ≥ 1. Got {self.lookahead}")
        if not 0 <= self.final_m <= self.release_m:
            raise ConfigError(f"need 0 ≤ `final_m` ≤ `release_m`. Got {self.final_m}, {self.release_m}")


@dataclass
class TopoStep:
    """What one :meth:`TopologicalNavigator.act` did."""

    node: int
    residual_m: float
    lost: bool
    global_search: bool
    searched: int
    subgoal: int  # node id, or GOAL
    route_m: float  # route length from the node to the goal's node (inf: no route)
    replanned: bool


class TopologicalNavigator(Navigator):
    """Localise on a map, follow its shortest route with a local navigator (module docstring)."""

    def __init__(self, local: Navigator, scorer: PlaceScorer, cfg: TopoNavConfig | None = None, topomap: TopoMap | None = None,
                 goal_scorer: PlaceScorer | None = None):
        self.local = local
        self.scorer = scorer
        self.goal_scorer = goal_scorer
        self.cfg = cfg or TopoNavConfig()
        self.map: TopoMap | None = None
        self.history: list[TopoStep] = []
        self.goal_node: int | None = None
        if topomap is not None:
            self.set_map(topomap)

    def set_map(self, topomap: TopoMap) -> None:
        """Use ``topomap`` from the next :meth:`reset` on (its images are prepared once here)."""
        self.map = topomap if self.cfg.shortcuts else topomap.without_shortcuts()
        self.localiser = Localiser(self.map, self.scorer, self.cfg.localise, goal_scorer=self.goal_scorer)

    def sense_contact(self, bumper: float | None) -> None:
        self.local.sense_contact(bumper)  # a local navigator with a bumper reflex hears it

    def reset(self, goal_image: np.ndarray) -> None:
        if self.map is None:
            raise RuntimeError("TopologicalNavigator needs a map: pass topomap= or call set_map first")
        self.goal_image = check_image(goal_image, "goal_image")
        self.goal_node, _ = self.localiser.locate_goal(self.goal_image)
        self.tree: RouteTree = self.map.routes_to(self.goal_node)
        self.localiser.reset()
        self.history = []
        self._route: list[int] | None = None
        self._subgoal: int | None = None

    def _choose_subgoal(self, node: int) -> tuple[int, bool]:
        route = self.tree.route(node)
        replanned = self._route is not None and node not in self._route
        if route is None:
            return GOAL, replanned
        self._route = route
        remaining = float(self.tree.distance[node])
        if self._subgoal == GOAL and remaining <= self.cfg.release_m:
            return GOAL, replanned
        if len(route) - 1 <= self.cfg.lookahead or remaining <= self.cfg.final_m:
            return GOAL, replanned
        return route[self.cfg.lookahead], replanned

    def act(self, image: np.ndarray) -> Answer:
        if self.goal_node is None:
            raise RuntimeError("call reset(goal_image) before act(image)")
        estimate = self.localiser.step(check_image(image))
        subgoal, replanned = self._choose_subgoal(estimate.node)
        if subgoal != self._subgoal:
            self.local.reset(self.goal_image if subgoal == GOAL else self.map.images[subgoal])
            self._subgoal = subgoal
        self.history.append(TopoStep(estimate.node, estimate.residual_m, estimate.lost, estimate.global_search, estimate.searched,
                                     subgoal, float(self.tree.distance[estimate.node]), replanned))
        answer = as_answer(self.local.act(image), type(self.local).__name__)
        if answer.stop and subgoal != GOAL:
            # the local navigator arrived at a subgoal, not the goal: hold still while the
            # localiser moves on to the next node
            return Answer(answer.waypoints, False, answer.goal_distance_m)
        return answer


__all__ = ["GOAL", "TopoNavConfig", "TopoStep", "TopologicalNavigator"]
