"""The topological map (design.md §10): keyframe images as nodes, directed edges with lengths, and
the graph file a laptop writes and a robot reads.

Nodes are keyframes of recorded traversals, kept as the world model takes them (centre-cropped
to the model's aspect, resized). Edges are directed: ``sequential`` ones follow a traversal in
the direction it was driven (a node's image faces that way), ``shortcut`` ones join places the
world model found reachable from each other in both directions (:mod:`lwmnav.topomap.build`)
and come in pairs u → v, v → u.

The file is a NumPy ``.npz`` archive read with ``allow_pickle=False`` (nothing in it can run
code), with a JSON header naming the format, its version and the model run that built it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lwmnav.errors import LwmnavError
from lwmnav.io import atomic_path

MAP_FORMAT = "lwmnav-topomap"
MAP_VERSION = 1
EDGE_KINDS = ("sequential", "shortcut")
SEQUENTIAL, SHORTCUT = 0, 1


class MapError(LwmnavError, ValueError):
    """A graph file that cannot be read, or a graph that breaks its own invariants."""


@dataclass
class TopoMap:
    """A directed graph over keyframe images.

    Attributes:
        images: uint8 [N, h, w, 3], each node's image as the world model takes it.
        traversal: int [N], the traversal a node comes from (index into ``meta["traversals"]``).
        keyframe: int [N], the node's keyframe index within its traversal.
        poses: float [N, 3] (x, y, yaw) in the traversal's odometry frame; NaN where the
            recording had none. Frames of different traversals agree only when
            ``meta["shared_frame"]`` is true.
        edges: int [E, 2], directed (u, v).
        lengths: float [E], metres: odometry for sequential edges where known, otherwise the
            world model's estimate.
        kinds: int [E], SEQUENTIAL or SHORTCUT.
        meta: what built the map (model run, thresholds, traversal names, …).
    """

    images: np.ndarray
    traversal: np.ndarray
    keyframe: np.ndarray
    poses: np.ndarray
    edges: np.ndarray
    lengths: np.ndarray
    kinds: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.images = np.asarray(self.images)
        self.traversal = np.asarray(self.traversal, dtype=np.int64)
        self.keyframe = np.asarray(self.keyframe, dtype=np.int64)
        self.poses = np.asarray(self.poses, dtype=np.float64)
        self.edges = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        self.lengths = np.asarray(self.lengths, dtype=np.float64).reshape(-1)
        self.kinds = np.asarray(self.kinds, dtype=np.int64).reshape(-1)
        self.validate()
        self._adjacency = None

    # -- invariants -----------------------------------------------------------------------

    def validate(self, where: str = "topological map") -> None:
        n = len(self.images)
        if self.images.dtype != np.uint8 or self.images.ndim != 4 or self.images.shape[-1] != 3:
            raise MapError(f"{where}: `images` must be uint8 [N, h, w, 3]; got {self.images.dtype} {list(self.images.shape)}")
        if n == 0:
            raise MapError(f"{where}: the map has no nodes")
        for name in ("traversal", "keyframe"):
            if getattr(self, name).shape != (n,):
                raise MapError(f"{where}: `{name}` must have one entry per node ({n}); got shape {list(getattr(self, name).shape)}")
        if self.poses.shape != (n, 3):
            raise MapError(f"{where}: `poses` must be [N, 3] = [{n}, 3]; got {list(self.poses.shape)}")
        e = len(self.edges)
        if self.lengths.shape != (e,) or self.kinds.shape != (e,):
            raise MapError(f"{where}: `lengths` and `kinds` must have one entry per edge ({e}); "
                           f"got {list(self.lengths.shape)} and {list(self.kinds.shape)}")
        if e and (self.edges.min() < 0 or self.edges.max() >= n):
            raise MapError(f"{where}: an edge names node {int(self.edges.max() if self.edges.max() >= n else self.edges.min())}; "
                           f"nodes are 0…{n - 1}")
        if e and (self.edges[:, 0] == self.edges[:, 1]).any():
            raise MapError(f"{where}: an edge joins a node to itself")
        if e and (~np.isfinite(self.lengths) | (self.lengths < 0)).any():
            raise MapError(f"{where}: edge lengths must be finite and ≥ 0")
        if e and not np.isin(self.kinds, (SEQUENTIAL, SHORTCUT)).all():
            raise MapError(f"{where}: edge kinds must be 0 (sequential) or 1 (shortcut)")

    # -- queries --------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.images)

    @property
    def shortcut_count(self) -> int:
        return int((self.kinds == SHORTCUT).sum())

    def without_shortcuts(self) -> "TopoMap":
        """The single-path map of the same traversals (NoMaD's topomap): sequential edges only."""
        keep = self.kinds == SEQUENTIAL
        return TopoMap(self.images, self.traversal, self.keyframe, self.poses, self.edges[keep], self.lengths[keep],
                       self.kinds[keep], {**self.meta, "shortcuts_removed": True})

    def adjacency(self):
        """The graph as a scipy CSR matrix of edge lengths (the shortest of parallel edges)."""
        if self._adjacency is None:
            from scipy.sparse import csr_matrix

            n = len(self)
            # csr_matrix sums duplicates and treats 0 as no edge: keep the shortest, floor at 1 mm.
            best: dict[tuple[int, int], float] = {}
            for (u, v), length in zip(self.edges.tolist(), self.lengths.tolist()):
                best[(u, v)] = min(best.get((u, v), np.inf), max(length, 1e-3))
            rows = np.array([k[0] for k in best], dtype=np.int64)
            cols = np.array([k[1] for k in best], dtype=np.int64)
            self._adjacency = csr_matrix((np.array(list(best.values())), (rows, cols)), shape=(n, n))
        return self._adjacency

    def routes_to(self, goal: int) -> "RouteTree":
        """Shortest routes from every node to ``goal`` (one Dijkstra run on the reversed graph)."""
        from scipy.sparse.csgraph import dijkstra

        if not 0 <= goal < len(self):
            raise IndexError(f"goal node {goal} is not in the map (0…{len(self) - 1})")
        distance, predecessor = dijkstra(self.adjacency().T.tocsr(), directed=True, indices=goal, return_predecessors=True)
        return RouteTree(goal, distance, predecessor)

    def route(self, start: int, goal: int) -> list[int] | None:
        """The shortest route start → goal as node ids (start first), or None when there is none."""
        return self.routes_to(goal).route(start)

    def hop_neighbourhood(self, hops: int) -> list[np.ndarray]:
        """For every node, the nodes within ``hops`` edges of it in either direction (itself included)."""
        n = len(self)
        neighbours: list[set[int]] = [set() for _ in range(n)]
        for u, v in self.edges.tolist():
            neighbours[u].add(v)
            neighbours[v].add(u)
        out = []
        for start in range(n):
            seen = {start}
            frontier = {start}
            for _ in range(hops):
                frontier = {w for u in frontier for w in neighbours[u]} - seen
                seen |= frontier
            out.append(np.array(sorted(seen), dtype=np.int64))
        return out

    # -- file -----------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write the graph file atomically (``.npz``)."""
        path = Path(path)
        header = {"format": MAP_FORMAT, "version": MAP_VERSION, **self.meta}
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, header=np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8),
                                    images=self.images, traversal=self.traversal, keyframe=self.keyframe, poses=self.poses,
                                    edges=self.edges, lengths=self.lengths, kinds=self.kinds)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "TopoMap":
        """Read a graph file written by :meth:`save`; anything else gives a :class:`MapError`
        that names the file and what is wrong."""
        path = Path(path)
        if not path.is_file():
            raise MapError(f"{path}: no such graph file")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except Exception as exc:  # noqa: BLE001 - zip, npy or pickle refusal: the same user error
            raise MapError(f"{path}: not a readable graph file of `lwmnav map build` ({type(exc).__name__}: {exc})") from None
        if "header" not in arrays:
            raise MapError(f"{path}: not a graph file of `lwmnav map build` (no header; keys {sorted(arrays)})")
        try:
            header = json.loads(arrays.pop("header").tobytes().decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise MapError(f"{path}: the graph file's header is not JSON ({exc})") from None
        if not isinstance(header, dict) or header.get("format") != MAP_FORMAT:
            raise MapError(f"{path}: header format {header.get('format') if isinstance(header, dict) else header!r}; "
                           f"expected {MAP_FORMAT!r} (a graph file of `lwmnav map build`)")
        if header.get("version") != MAP_VERSION:
            raise MapError(f"{path}: graph file version {header.get('version')!r}; this lwmnav reads version {MAP_VERSION}")
        missing = {"images", "traversal", "keyframe", "poses", "edges", "lengths", "kinds"} - set(arrays)
        if missing:
            raise MapError(f"{path}: the graph file lacks {sorted(missing)}")
        meta = {k: v for k, v in header.items() if k not in ("format", "version")}
        try:
            return cls(**{k: arrays[k] for k in ("images", "traversal", "keyframe", "poses", "edges", "lengths", "kinds")}, meta=meta)
        except MapError as exc:
            raise MapError(f"{path}: {exc}") from None


@dataclass
class RouteTree:
    """Shortest routes from every node to one goal node."""

    goal: int
    distance: np.ndarray  # [N] metres to the goal (inf: no route)
    predecessor: np.ndarray  # [N] next node towards the goal on the reversed graph (-9999: none)

    def reachable(self, node: int) -> bool:
        return bool(np.isfinite(self.distance[node]))

    def route(self, start: int) -> list[int] | None:
        if not self.reachable(start):
            return None
        route = [int(start)]
        while route[-1] != self.goal:
            route.append(int(self.predecessor[route[-1]]))
        return route


__all__ = ["EDGE_KINDS", "MAP_FORMAT", "MAP_VERSION", "MapError", "RouteTree", "SEQUENTIAL", "SHORTCUT", "TopoMap"]
