"""Free space and shortest paths on a world's floor: the clearance grid, the navigation grid
of one robot size (8-connected, Dijkstra through scipy's ``csgraph``) and its path trees.

The world (:class:`lwmnav.sim.layout.World`) builds and caches these grids from its clearance
grid; this module knows nothing of the world, and the layout module imports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Sequence

import numpy as np

# Clearances are exact up to this distance (m); beyond it only "far enough" matters.
CLEARANCE_CAP_M = 1.0


@dataclass
class ClearanceGrid:
    """Clearance (m) at the centres of a regular grid: distance to the nearest wall or landmark
    footprint, capped at ``CLEARANCE_CAP_M``; negative off the floor or inside a landmark.

    Cell ``[i, j]`` has its centre at ``(origin_x + (j + ½)·cell, origin_y + (i + ½)·cell)``.
    """

    origin_x: float
    origin_y: float
    cell: float
    values: np.ndarray  # [ny, nx] float64

    @property
    def shape(self) -> tuple[int, int]:
        return self.values.shape  # type: ignore[return-value]

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return int((y - self.origin_y) / self.cell), int((x - self.origin_x) / self.cell)

    def center(self, i: int, j: int) -> tuple[float, float]:
        return self.origin_x + (j + 0.5) * self.cell, self.origin_y + (i + 0.5) * self.cell


# ---------------------------------------------------------------------------------------
# Navigation grid


class NavGrid:
    """8-connected grid of the cells where a robot of ``robot_radius`` fits (with ``margin_m``
    to spare), with shortest paths (Dijkstra) and connected components.

    Diagonal steps are allowed only when both cells they cut past are free, so a path never
    squeezes between two obstacles touching at a corner.
    """

    def __init__(self, clearance: ClearanceGrid, robot_radius: float, margin_m: float = 0.05):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        if not 0 < robot_radius + margin_m < CLEARANCE_CAP_M - clearance.cell:
            raise ValueError(
                f"robot radius + margin must be in (0, {CLEARANCE_CAP_M - clearance.cell:.2f}) m. "
                f"Got {robot_radius + margin_m}"
            )
        self.robot_radius = float(robot_radius)
        self.margin_m = float(margin_m)
        self.clearance = clearance
        self.cell = self.clearance.cell
        self.free = self.clearance.values >= robot_radius + margin_m
        ny, nx = self.free.shape
        self.cells = np.flatnonzero(self.free.ravel())
        self.node_of = np.full(ny * nx, -1, dtype=np.int64)
        self.node_of[self.cells] = np.arange(self.cells.size)
        node = self.node_of.reshape(ny, nx)
        sources, targets, weights = [], [], []
        ii, jj = np.nonzero(self.free)
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            ti, tj = ii + di, jj + dj
            ok = (ti < ny) & (tj >= 0) & (tj < nx)
            ok[ok] = self.free[ti[ok], tj[ok]]
            if di and dj:
                ok[ok] &= self.free[ti[ok], jj[ok]] & self.free[ii[ok], tj[ok]]
            sources.append(node[ii[ok], jj[ok]])
            targets.append(node[ti[ok], tj[ok]])
            weights.append(np.full(int(ok.sum()), self.cell * math.hypot(di, dj)))
        n = self.cells.size
        self._edges = (np.concatenate(sources), np.concatenate(targets), np.concatenate(weights))
        self.graph = coo_matrix((self._edges[2], (self._edges[0], self._edges[1])), shape=(n, n)).tocsr()
        self._comfort_graphs: dict[tuple[float, float], Any] = {}
        self.n_components, labels = connected_components(self.graph, directed=False)
        self.component = np.full((ny, nx), -1, dtype=np.int64)
        self.component.ravel()[self.cells] = labels
        sizes = np.bincount(labels, minlength=1) if n else np.zeros(1, dtype=np.int64)
        self.largest_component = int(np.argmax(sizes)) if n else -1

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return self.clearance.cell_of(x, y)

    def center(self, i: int, j: int) -> tuple[float, float]:
        return self.clearance.center(i, j)

    def is_free_cell(self, i: int, j: int) -> bool:
        ny, nx = self.free.shape
        return 0 <= i < ny and 0 <= j < nx and bool(self.free[i, j])

    def nearest_free_cell(self, x: float, y: float, max_m: float = 1.0) -> tuple[int, int] | None:
        """The free cell whose centre is nearest to (x, y), within ``max_m``."""
        i, j = self.cell_of(x, y)
        if self.is_free_cell(i, j):
            return i, j
        reach = int(math.ceil(max_m / self.cell))
        ny, nx = self.free.shape
        i0, i1, j0, j1 = max(0, i - reach), min(ny, i + reach + 1), max(0, j - reach), min(nx, j + reach + 1)
        ii, jj = np.nonzero(self.free[i0:i1, j0:j1])
        if ii.size == 0:
            return None
        cx = self.clearance.origin_x + (jj + j0 + 0.5) * self.cell
        cy = self.clearance.origin_y + (ii + i0 + 0.5) * self.cell
        k = int(np.argmin(np.hypot(cx - x, cy - y)))
        return int(ii[k] + i0), int(jj[k] + j0)

    def paths_from(self, cell: tuple[int, int], comfort_m: float = 0.0, wall_cost: float = 4.0) -> "PathTree":
        """All shortest paths from a free ``cell`` (one Dijkstra run).

        With ``comfort_m`` > 0, steps through cells closer than ``robot_radius + comfort_m``
        to a wall cost up to ``1 + wall_cost`` times their length, so paths keep to the middle
        of doorways and corridors; ``distance`` is then that weighted cost, not metres.
        """
        from scipy.sparse.csgraph import dijkstra

        nx = self.free.shape[1]
        source = int(self.node_of[cell[0] * nx + cell[1]])
        if source < 0:
            raise ValueError(f"cell {cell} is not free")
        graph = self.graph if comfort_m <= 0 else self._comfort_graph(comfort_m, wall_cost)
        dist, pred = dijkstra(graph, directed=False, indices=source, return_predecessors=True)
        return PathTree(self, cell, dist, pred)

    def _comfort_graph(self, comfort_m: float, wall_cost: float) -> Any:
        from scipy.sparse import coo_matrix

        key = (float(comfort_m), float(wall_cost))
        if key not in self._comfort_graphs:
            clearance = self.clearance.values.ravel()[self.cells]
            shortfall = np.clip((self.robot_radius + comfort_m - clearance) / comfort_m, 0.0, 1.0)
            sources, targets, lengths = self._edges
            weights = lengths * (1.0 + wall_cost * 0.5 * (shortfall[sources] + shortfall[targets]))
            n = self.cells.size
            self._comfort_graphs[key] = coo_matrix((weights, (sources, targets)), shape=(n, n)).tocsr()
        return self._comfort_graphs[key]

    def distance_field(self, cell: tuple[int, int]) -> np.ndarray:
        """Shortest-path distance (m) from ``cell`` to every cell; inf where unreachable."""
        return self.paths_from(cell).distance

    def shortest_path(self, start: tuple[int, int], goal: tuple[int, int]) -> tuple[np.ndarray, float]:
        """Cell centres [K, 2] from ``start`` to ``goal`` and the path length (m).

        Raises ValueError when the goal cannot be reached.
        """
        return self.paths_from(start).path_to(goal)

    def line_of_sight(self, a: Sequence[float], b: Sequence[float], min_clearance: float | None = None) -> bool:
        """Whether the straight segment a→b stays on free cells (sampled every half cell), or
        on cells with at least ``min_clearance`` when given."""
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        n = max(2, int(math.ceil(length / (0.5 * self.cell))) + 1)
        t = np.linspace(0.0, 1.0, n)
        xs = a[0] + t * (b[0] - a[0])
        ys = a[1] + t * (b[1] - a[1])
        ii = ((ys - self.clearance.origin_y) / self.cell).astype(np.int64)
        jj = ((xs - self.clearance.origin_x) / self.cell).astype(np.int64)
        ny, nx = self.free.shape
        if ii.min() < 0 or jj.min() < 0 or ii.max() >= ny or jj.max() >= nx:
            return False
        if min_clearance is None:
            return bool(self.free[ii, jj].all())
        return bool((self.clearance.values[ii, jj] >= min_clearance).all())

    def shortcut(self, points: np.ndarray, min_clearance: float | None = None) -> np.ndarray:
        """Drop the intermediate points of a path wherever a straight line stays free (or keeps
        ``min_clearance``); consecutive points are always kept."""
        if len(points) <= 2:
            return points
        kept = [0]
        anchor = 0
        while anchor < len(points) - 1:
            reach = anchor + 1
            while reach + 1 < len(points) and self.line_of_sight(points[anchor], points[reach + 1], min_clearance):
                reach += 1
            kept.append(reach)
            anchor = reach
        return points[kept]

    def random_free_cell(self, rng: np.random.Generator, component: int | None = None) -> tuple[int, int]:
        """A uniformly drawn free cell (of ``component``; default: the largest one)."""
        component = self.largest_component if component is None else component
        candidates = np.flatnonzero(self.component.ravel() == component)
        if candidates.size == 0:
            raise ValueError("the navigation grid has no free cell")
        flat = int(candidates[rng.integers(candidates.size)])
        return divmod(flat, self.free.shape[1])


class PathTree:
    """Shortest paths from one source cell of a :class:`NavGrid` to every other cell."""

    def __init__(self, grid: NavGrid, source: tuple[int, int], node_distance: np.ndarray, predecessors: np.ndarray):
        self.grid = grid
        self.source = source
        self._node_distance = node_distance
        self._predecessors = predecessors

    @cached_property
    def distance(self) -> np.ndarray:
        """[ny, nx] distance (m) from the source; inf where unreachable."""
        out = np.full(self.grid.free.size, np.inf)
        out[self.grid.cells] = self._node_distance
        return out.reshape(self.grid.free.shape)

    def path_to(self, goal: tuple[int, int]) -> tuple[np.ndarray, float]:
        """Cell centres [K, 2] from the source to ``goal`` and the path length (m)."""
        grid = self.grid
        nx = grid.free.shape[1]
        goal_node = int(grid.node_of[goal[0] * nx + goal[1]])
        if goal_node < 0 or not np.isfinite(self._node_distance[goal_node]):
            raise ValueError(f"no path from cell {self.source} to cell {goal}")
        nodes = [goal_node]
        while self._predecessors[nodes[-1]] >= 0:
            nodes.append(int(self._predecessors[nodes[-1]]))
        ii, jj = np.divmod(grid.cells[np.asarray(nodes[::-1])], nx)
        points = np.stack(
            [grid.clearance.origin_x + (jj + 0.5) * grid.cell, grid.clearance.origin_y + (ii + 0.5) * grid.cell], axis=1
        )
        return points, float(self._node_distance[goal_node])
