"""`lwmnav map show`: a graph file drawn as a PNG.

Nodes sit at their recorded poses when every node has one (odometry, or the simulator: a map
built in a simulator world, whose header names the world's seed, is drawn over that world's
walls), and otherwise at a layout of the graph (classical multidimensional scaling of the
route distances, so nodes close by route are close on the page). Sequential edges are grey,
shortcuts red; each traversal's nodes have their own colour.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lwmnav.config import field
from lwmnav.io import atomic_path
from lwmnav.topomap.graph import SHORTCUT, TopoMap
from lwmnav.sim.layout import generate_world


@dataclass
class MapShowConfig:
    map: str = field("map.npz", help="graph file of `lwmnav map build`")
    out: str = field("map.png", help="PNG to write")
    layout: str = field("auto", help="auto: recorded poses when every node has one, else a graph layout; poses; graph")


def graph_layout(topomap: TopoMap) -> np.ndarray:
    """[N, 2] positions by classical MDS of the undirected route distances (components side by side)."""
    from scipy.sparse.csgraph import shortest_path

    adjacency = topomap.adjacency()
    dist = shortest_path(adjacency.maximum(adjacency.T), directed=False)
    n = len(topomap)
    finite = np.isfinite(dist)
    far = dist[finite].max() if finite.any() else 1.0
    dist = np.where(finite, dist, 2 * far + 1.0)  # separate components
    centring = np.eye(n) - 1.0 / n
    gram = -0.5 * centring @ (dist**2) @ centring
    values, vectors = np.linalg.eigh(gram)
    order = np.argsort(values)[::-1][:2]
    return vectors[:, order] * np.sqrt(np.maximum(values[order], 0.0))


def show_map(cfg: MapShowConfig) -> Path:
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    topomap = TopoMap.load(cfg.map)
    if cfg.layout not in ("auto", "poses", "graph"):
        raise ValueError(f"`layout` must be auto, poses or graph. Got {cfg.layout!r}")
    have_poses = bool(np.isfinite(topomap.poses[:, :2]).all())
    if cfg.layout == "poses" and not have_poses:
        raise ValueError(f"{cfg.map}: some nodes have no recorded pose; use --layout graph")
    use_poses = have_poses and cfg.layout != "graph"
    xy = topomap.poses[:, :2] if use_poses else graph_layout(topomap)
    fig = Figure(figsize=(9, 8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    seed = topomap.meta.get("world_seed")
    if use_poses and seed is not None:
        for seg in generate_world(int(seed)).walls:
            ax.plot(seg[:, 0], seg[:, 1], color="0.25", linewidth=1.2, zorder=1)
    for (u, v), kind in zip(topomap.edges.tolist(), topomap.kinds.tolist()):
        shortcut = kind == SHORTCUT
        ax.plot(*xy[[u, v]].T, color="red" if shortcut else "0.6", linewidth=1.2 if shortcut else 0.7, zorder=3 if shortcut else 2)
    colours = matplotlib.colormaps["tab10"]
    names = topomap.meta.get("traversals", [])
    for t in np.unique(topomap.traversal):
        sel = topomap.traversal == t
        label = names[t] if t < len(names) else f"traversal {t}"
        ax.scatter(*xy[sel].T, s=8, color=colours(int(t) % 10), label=label, zorder=4)
    ax.plot([], [], color="red", label=f"shortcuts ({topomap.shortcut_count // 2} pairs)")
    ax.legend(fontsize=7, loc="upper right", framealpha=0.8)
    ax.set_aspect("equal")
    where = "recorded poses" + (f" over world {seed}" if seed is not None else "") if use_poses else "graph layout (route distances)"
    ax.set_title(f"{Path(cfg.map).name}: {len(topomap)} nodes, {int((topomap.kinds != SHORTCUT).sum())} sequential edges, "
                 f"{topomap.shortcut_count // 2} shortcut pairs; {where}", fontsize=9)
    fig.tight_layout()
    out = Path(cfg.out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    print(f"{out}: {len(topomap)} nodes, {topomap.shortcut_count // 2} shortcut pairs ({where})")
    return out


__all__ = ["MapShowConfig", "graph_layout", "show_map"]
