"""`lwmnav map build` (design.md §10): a topological map from recorded traversals and a world model.

1. Nodes: a traversal's keyframes, one every ``node_spacing_m`` of odometry (every
   ``node_every`` keyframes without it).
2. Sequential edges: node k → node k+1 of one traversal, the direction it was driven. Length:
   the odometry's path length between them, or the world model's estimate.
3. Shortcuts: each node's ``retrieve`` most similar nodes by a small image descriptor (a
   coarse colour layout; the retrieval step of place recognition, which keeps the pairs the
   world model scores linear in the map's size) are scored by the world model in both
   directions. A pair becomes two shortcut edges when both directions put the other view
   within ``max_residual_m`` of reach, the next (or the previous) nodes of both traversals
   are within ``support_residual_m`` of each other both ways too (sequence support), their two
   length estimates agree within ``max_length_mismatch_m`` and, where both poses are in one
   odometry frame (one traversal, or ``shared_frame``), the odometry's straight-line distance
   is no longer than the estimate plus that tolerance. Measured on the demo's world model in
   two held-out worlds (3525 proposals, 19 % of them true: within 1.5 m and in line of
   sight): a residual of 0.3 m alone keeps 569 at 54 % precision, 0.15 m with sequence
   support 116 at 98 %. Pairs within ``min_gap_nodes`` of each other on one
   traversal are joined already and are skipped.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lwmnav.config import ConfigError, field, to_dict
from lwmnav.topomap.graph import SEQUENTIAL, SHORTCUT, TopoMap
from lwmnav.topomap.scoring import PlaceScorer
from lwmnav.data.loader import decode_frame
from lwmnav.data.trajectory import DataError, keyframe_indices, list_trajectory_dirs, read_trajectory
from lwmnav.models.registry import load_model
from lwmnav.pretrained import run_reference
from lwmnav.runs import RunDir
from lwmnav.topomap.scoring import WorldModelPlaceScorer, node_image_config
from lwmnav.models.device import DEVICE_HELP, check_device_name, resolve_device


@dataclass
class TopoMapConfig:
    """How a graph is built from traversals (the module docstring says what each step does)."""

    use_odometry: bool = field(True, help="use the traversals' poses for node spacing, edge lengths and shortcut checks")
    shared_frame: bool = field(False, help="the traversals' poses share one frame (a SLAM map); false: each its own odometry")
    node_spacing_m: float = field(1.0, help="a node every this many metres of odometry")
    node_every: int = field(5, help="without odometry: a node every this many keyframes")
    retrieve: int = field(8, help="shortcut partners per node, retrieved by image similarity, that the world model scores")
    min_gap_nodes: int = field(3, help="a shortcut within one traversal skips at least this many nodes")
    max_residual_m: float = field(0.15, help="a shortcut needs each view within this distance of the other's reach, both ways")
    support_residual_m: float = field(0.3, help="and the next or the previous nodes of both traversals within this, both ways "
                                     "(sequence support; 0: not required)")
    max_length_mismatch_m: float = field(0.5, help="tolerance between the two directions' length estimates, and against odometry")
    loc_candidates: int = field(8, help="candidates of the short set that place scores use")
    loc_steps: int = field(4, help="steps of the short set that place scores use")

    def __post_init__(self) -> None:
        for name in ("node_every", "retrieve", "loc_candidates", "loc_steps", "min_gap_nodes"):
            if getattr(self, name) < 1:
                raise ConfigError(f"`{name}` must be ≥ 1. Got {getattr(self, name)}")
        for name in ("node_spacing_m", "max_residual_m", "max_length_mismatch_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"`{name}` must be > 0. Got {getattr(self, name)}")
        if self.support_residual_m < 0:
            raise ConfigError(f"`support_residual_m` must be ≥ 0 (0: no sequence support). Got {self.support_residual_m}")


@dataclass
class MapBuildConfig(TopoMapConfig):
    """`lwmnav map build`: a graph file from traversals in a GNM-layout folder and a world model."""

    run: str = field("", help="world-model run folder (lwmnav train wm) that scores places")
    data: str = field("", help="GNM-layout folder with the traversals (trajectory folders of N.jpg + traj_data.pkl)")
    trajectories: list[str] = field(default_factory=list, help="trajectory folder names to use (empty: all)")
    out: str = field("map.npz", help="graph file to write")
    device: str = field("auto", help=DEVICE_HELP)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_device_name(self.device)


@dataclass
class Traversal:
    """One recorded drive: node-ready images (:func:`lwmnav.topomap.scoring.node_image`) of its
    keyframes, their keyframe indices, and odometry poses [T, 3] (None: none recorded)."""

    name: str
    images: np.ndarray  # uint8 [T, h, w, 3]
    keyframes: np.ndarray  # int [T]
    poses: np.ndarray | None = None


def node_indices(poses: np.ndarray | None, count: int, spacing_m: float, every: int) -> np.ndarray:
    """Which keyframes of a traversal become nodes."""
    if poses is None:
        return np.arange(0, count, every, dtype=np.int64)
    return keyframe_indices(np.asarray(poses)[:, :2], spacing_m)


def image_descriptors(images: np.ndarray, cells: int = 8) -> np.ndarray:
    """Unit-norm, zero-mean colour layouts [N, cells² · 3] (block means): the retrieval descriptor."""
    images = np.asarray(images, dtype=np.float32)
    n, h, w, _ = images.shape
    hc, wc = max(1, h // cells), max(1, w // cells)
    blocks = images[:, : hc * cells, : wc * cells].reshape(n, cells, hc, cells, wc, 3).mean(axis=(2, 4)).reshape(n, -1)
    blocks -= blocks.mean(axis=1, keepdims=True)
    return blocks / np.maximum(np.linalg.norm(blocks, axis=1, keepdims=True), 1e-6)


def build_map(traversals: Sequence[Traversal], scorer: PlaceScorer, cfg: TopoMapConfig, meta: dict[str, Any] | None = None,
              progress: bool = False) -> TopoMap:
    """The graph of ``traversals`` (see the module docstring)."""
    if not traversals:
        raise ConfigError("map build needs at least one traversal")
    start_time = time.perf_counter()
    images, trav, keyf, poses = [], [], [], []
    for t, tr in enumerate(traversals):
        if len(tr.images) == 0:
            raise ConfigError(f"traversal {tr.name!r} has no images")
        use_poses = tr.poses if cfg.use_odometry else None
        keep = node_indices(use_poses, len(tr.images), cfg.node_spacing_m, cfg.node_every)
        images.append(np.asarray(tr.images)[keep])
        trav.append(np.full(len(keep), t, dtype=np.int64))
        keyf.append(np.asarray(tr.keyframes)[keep])
        poses.append(np.asarray(use_poses, dtype=np.float64)[keep] if use_poses is not None else np.full((len(keep), 3), np.nan))
    images_a, trav_a, keyf_a, poses_a = (np.concatenate(x) for x in (images, trav, keyf, poses))
    n = len(images_a)
    prepared = scorer.prepare(images_a)
    offsets = np.cumsum([0] + [len(x) for x in images])

    edges: list[tuple[int, int]] = []
    lengths: list[float] = []
    kinds: list[int] = []
    # Sequential edges.
    estimate_pairs = []
    for t, tr in enumerate(traversals):
        first, last = int(offsets[t]), int(offsets[t + 1])
        for u in range(first, last - 1):
            edges.append((u, u + 1))
            kinds.append(SEQUENTIAL)
            if np.isfinite(poses_a[u]).all():  # NaN: no odometry recorded, or `use_odometry` false
                k0, k1 = np.searchsorted(tr.keyframes, [keyf_a[u], keyf_a[u + 1]])
                lengths.append(float(np.linalg.norm(np.diff(np.asarray(tr.poses)[k0 : k1 + 1, :2], axis=0), axis=1).sum()))
            else:
                lengths.append(np.nan)
                estimate_pairs.append(len(edges) - 1)
    if estimate_pairs:
        us = np.array([edges[e][0] for e in estimate_pairs])
        vs = np.array([edges[e][1] for e in estimate_pairs])
        est = scorer.compare(prepared[us], prepared[vs])
        for e, length in zip(estimate_pairs, est.length_m):
            lengths[e] = float(length)

    # Shortcut proposals: retrieval, then the world model both ways.
    descriptors = image_descriptors(images_a)
    similarity = descriptors @ descriptors.T
    position = np.arange(n) - offsets[trav_a]  # node index within its traversal
    same = trav_a[:, None] == trav_a[None, :]
    too_close = same & (np.abs(position[:, None] - position[None, :]) <= cfg.min_gap_nodes)
    similarity[too_close] = -np.inf
    k = min(cfg.retrieve, n - 1)
    pairs: set[tuple[int, int]] = set()
    if k > 0:
        partners = np.argsort(-similarity, axis=1)[:, :k]
        for u in range(n):
            for v in partners[u]:
                if np.isfinite(similarity[u, v]):
                    pairs.add((min(u, int(v)), max(u, int(v))))
    proposals = sorted(pairs)
    kept = 0
    if proposals:
        us = np.array([p[0] for p in proposals])
        vs = np.array([p[1] for p in proposals])
        forward = scorer.compare(prepared[us], prepared[vs])
        backward = scorer.compare(prepared[vs], prepared[us])
        supported = _sequence_support(us, vs, trav_a, prepared, scorer, cfg.support_residual_m,
                                      np.maximum(forward.residual_m, backward.residual_m) <= cfg.max_residual_m)
        for idx, (u, v) in enumerate(proposals):
            if not supported[idx]:
                continue
            r_f, r_b = forward.residual_m[idx], backward.residual_m[idx]
            l_f, l_b = forward.length_m[idx], backward.length_m[idx]
            if r_f > cfg.max_residual_m or r_b > cfg.max_residual_m or abs(l_f - l_b) > cfg.max_length_mismatch_m:
                continue
            length = 0.5 * (l_f + l_b)
            one_frame = trav_a[u] == trav_a[v] or cfg.shared_frame
            if one_frame and np.isfinite(poses_a[[u, v], :2]).all():
                if np.linalg.norm(poses_a[u, :2] - poses_a[v, :2]) > length + cfg.max_length_mismatch_m:
                    continue
            edges += [(u, v), (v, u)]
            lengths += [length, length]
            kinds += [SHORTCUT, SHORTCUT]
            kept += 1
    info = {
        **(meta or {}),
        "traversals": [tr.name for tr in traversals],
        "shared_frame": bool(cfg.shared_frame),
        "build": to_dict(TopoMapConfig(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(TopoMapConfig)})),
        "nodes": n,
        "sequential_edges": int(sum(kd == SEQUENTIAL for kd in kinds)),
        "shortcuts": kept,
        "shortcut_proposals": len(proposals),
        "seconds": round(time.perf_counter() - start_time, 2),
    }
    return TopoMap(images_a, trav_a, keyf_a, poses_a, np.array(edges, dtype=np.int64).reshape(-1, 2), np.array(lengths),
                   np.array(kinds, dtype=np.int64), info)


def _sequence_support(us: np.ndarray, vs: np.ndarray, traversal: np.ndarray, prepared, scorer: PlaceScorer, limit_m: float,
                      candidates: np.ndarray) -> np.ndarray:
    """Which of the pairs (us, vs) that pass their own check (``candidates``) also have their
    next nodes, or their previous nodes, on both traversals within ``limit_m`` of each other
    both ways: a revisited place is a stretch of matching views, not one lucky match (as
    SeqSLAM matches sequences). ``limit_m`` 0: every candidate is supported."""
    if not limit_m:
        return candidates.copy()
    n = len(traversal)
    supported = np.zeros(len(us), dtype=bool)
    idx = np.flatnonzero(candidates)
    if not len(idx):
        return supported
    for step in (1, -1):
        a, b = us[idx] + step, vs[idx] + step
        inside = (a >= 0) & (a < n) & (b >= 0) & (b < n)
        a, b = np.clip(a, 0, n - 1), np.clip(b, 0, n - 1)
        inside &= (traversal[a] == traversal[us[idx]]) & (traversal[b] == traversal[vs[idx]]) & (a != b)
        if not inside.any():
            continue
        forward = scorer.compare(prepared[a[inside]], prepared[b[inside]])
        backward = scorer.compare(prepared[b[inside]], prepared[a[inside]])
        ok = np.maximum(forward.residual_m, backward.residual_m) <= limit_m
        supported[idx[inside][ok]] = True
    return supported


def read_traversals(data: str | Path, names: Sequence[str], size: int, crop_aspect: float | None) -> list[Traversal]:
    """Traversals from a GNM-layout folder (all its trajectory folders, or ``names``), their
    frames decoded as a map stores them."""
    root = Path(data)
    if not root.is_dir():
        raise DataError(f"{root}: no such dataset folder")
    dirs = list_trajectory_dirs(root)
    if names:
        by_name = {d.name: d for d in dirs}
        missing = [nm for nm in names if nm not in by_name]
        if missing:
            raise DataError(f"{root}: no trajectory folder named {missing}; it has {sorted(by_name)[:10]}…")
        dirs = [by_name[nm] for nm in names]
    if not dirs:
        raise DataError(f"{root}: no trajectory folders (N.jpg + traj_data.pkl)")
    image = node_image_config(size, crop_aspect)
    out = []
    for d in dirs:
        traj = read_trajectory(d)
        frames = np.stack([decode_frame(traj.image_path(i), image) for i in range(len(traj))])
        poses = np.concatenate([traj.position, traj.yaw[:, None]], axis=1)
        out.append(Traversal(d.name, frames, np.arange(len(traj)), poses))
    return out


def map_build(cfg: MapBuildConfig) -> TopoMap:
    """`lwmnav map build`: read the traversals, score them with the run's world model, write the graph file."""
    if not cfg.run or not cfg.data:
        raise ConfigError("map build needs --run (a world-model run folder) and --data (a GNM-layout folder)")
    run = RunDir(cfg.run)
    model = load_model(Path(cfg.run), "world_model")
    scorer = WorldModelPlaceScorer(model, run.candidates().sequences, run.crop_aspect, cfg.loc_candidates, cfg.loc_steps,
                                   device=str(resolve_device(cfg.device)))
    traversals = read_traversals(cfg.data, cfg.trajectories, model.image_size, run.crop_aspect)
    topomap = build_map(traversals, scorer, cfg, meta={"model_run": run_reference(cfg.run), "data": str(Path(cfg.data).resolve()),
                                                       "image_size": model.image_size, "crop_aspect": run.crop_aspect})
    topomap.save(cfg.out)
    m = topomap.meta
    print(f"{cfg.out}: {m['nodes']} nodes from {len(traversals)} traversal(s), {m['sequential_edges']} sequential edges, "
          f"{m['shortcuts']} shortcuts kept of {m['shortcut_proposals']} proposed, built in {m['seconds']:.1f} s")
    return topomap


__all__ = ["MapBuildConfig", "TopoMapConfig", "Traversal", "build_map", "image_descriptors", "map_build", "node_indices", "read_traversals"]
