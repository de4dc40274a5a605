"""Topomap mode of the benchmark, `lwmnav eval nav --mode topomap` (design.md §10): long-range navigation on maps the world model
builds from a prior traversal of each held-out world.

In every world the simulator's own explorer first drives ``traversals`` clean traversals of
``traversal_m`` (no bump or perturbed legs: a person driving the robot round to record its
map), their keyframe views are rendered as the benchmark renders views, and each
``topomap:RUN`` navigator's map is built from those images by RUN's world model
(:mod:`lwmnav.topomap.build`). The episodes are then drawn as in the standard benchmark,
with the config's path-length range (``configs/nav/topomap.yaml``: 10–40 m); the goal image
is rendered at the goal pose and is not, in general, a map node.

Navigator specs in this mode:

* ``topomap:RUN[:shortcuts=false]``: :class:`lwmnav.topomap.TopologicalNavigator` with RUN's
  LWM planner as local navigator and RUN's world model localising; ``shortcuts=false`` routes
  over the traversals' own edges only (a single-path topomap, as NoMaD deploys).
* ``route:SPEC``: the navigator SPEC with route mode's privileged handover (subgoal images
  every ``route_spacing_m`` along the true shortest path, switched by the simulator's pose).
* any other spec: the goal image only, as in the standard benchmark.

Beyond the standard metrics, topological navigators report localisation error (the distance
from the localised node's recorded pose to the robot's true pose, read here only), the share
of steps lost, re-plans, global searches and steps without a route; every navigator reports
route progress (the share of the shortest path's geodesic distance it closed).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from lwmnav.config import ConfigError, field, to_dict
from lwmnav.eval.benchmark import EvalNavConfig, camera_image, nav_episodes, run_episode
from lwmnav.eval.nav_metrics import (
    breakdowns,
    draw_episode,
    length_table,
    markdown_table,
    nav_metrics,
    sight_table,
)
from lwmnav.arrival import read_rule
from lwmnav.navigate.learned import PlannerNavigator
from lwmnav.navigate.specs import build_navigator, split_name, trailing_option
from lwmnav.io import atomic_write_json, atomic_write_text
from lwmnav.pretrained import run_reference
from lwmnav.runs import RunDir
from lwmnav.sim.episodes import route_subgoals
from lwmnav.sim.explore import ExploreConfig, explore
from lwmnav.sim.render import Renderer
from lwmnav.topomap.build import TopoMapConfig, Traversal, build_map
from lwmnav.topomap.graph import TopoMap
from lwmnav.topomap.navigator import TopologicalNavigator, TopoNavConfig
from lwmnav.topomap.scoring import WorldModelPlaceScorer, node_image
from lwmnav.models.registry import load_scorer
from lwmnav.progress import progress_bar


@dataclass
class TopomapEvalConfig:
    traversals: int = field(2, help="prior traversals recorded per world before its map is built")
    traversal_m: float = field(150.0, help="length (m) of each prior traversal")
    traversal_seed: int = field(0, help="seed of the prior traversals")
    route_spacing_m: float = field(2.0, help="route:SPEC navigators: a privileged subgoal image every this many metres")
    goal_candidates: int = field(16, help="candidates of the place scores that locate the goal's node (once per episode)")
    goal_steps: int = field(16, help="steps of those candidates (the whole horizon: the goal may be metres from any node)")
    save_maps: bool = field(True, help="write the first world's maps to OUT/graphs/ (for `lwmnav map show`)")
    map: TopoMapConfig = field(default_factory=TopoMapConfig, help="how the maps are built")
    navigation: TopoNavConfig = field(default_factory=TopoNavConfig, help="the topological navigator")

    def __post_init__(self) -> None:
        if self.traversals < 1 or self.traversal_m <= 0:
            raise ConfigError(f"need `traversals` ≥ 1 and `traversal_m` > 0. Got {self.traversals}, {self.traversal_m}")
        if self.route_spacing_m <= 0:
            raise ConfigError(f"`route_spacing_m` must be > 0. Got {self.route_spacing_m}")


@dataclass
class TopomapNavConfig(EvalNavConfig):
    """The benchmark's config with topomap mode's section: what :func:`run_topomap_eval` reads
    (``lwmnav eval nav --mode topomap``, dispatched by :mod:`lwmnav.eval_nav`)."""

    topomap: TopomapEvalConfig = field(default_factory=TopomapEvalConfig, help="topomap mode: prior traversals, maps, navigator")


@dataclass
class _Spec:
    name: str
    kind: str  # "topomap", "route" or "plain"
    spec: str  # the inner spec (plain and route) or the run folder (topomap)
    shortcuts: bool = True


def parse_specs(specs: Sequence[str]) -> list[_Spec]:
    out = []
    for raw in specs:
        name, body = split_name(raw)
        kind, _, arg = body.partition(":")
        if kind == "topomap":
            arg, value = trailing_option(arg, "shortcuts")
            shortcuts = True
            if value is not None:
                if value.lower() not in ("true", "false"):
                    raise ConfigError(f"navigator spec {raw!r}: shortcuts must be true or false, got {value!r}")
                shortcuts = value.lower() == "true"
            if not arg:
                raise ConfigError(f"navigator spec {raw!r}: `topomap` needs a world-model run folder (topomap:RUN[:shortcuts=false])")
            out.append(_Spec(name or f"topomap:{Path(arg).name}" + ("" if shortcuts else " (no shortcuts)"), "topomap", arg, shortcuts))
        elif kind == "route":
            if not arg:
                raise ConfigError(f"navigator spec {raw!r}: `route` needs a navigator spec after the colon (route:planner:RUN)")
            out.append(_Spec(name, "route", arg))
        else:
            out.append(_Spec(name, "plain", body))
    return out


def record_traversals(world, renderer, cfg) -> list[Traversal]:
    """The prior traversals of one world, their views as the camera delivers them and their
    world poses (the evaluation's: they score localisation, and stand in for odometry)."""
    explore_cfg = ExploreConfig(bump_share=0.0, perturb_share=0.0)
    out = []
    for t in range(cfg.topomap.traversals):
        rng = np.random.default_rng(np.random.SeedSequence([cfg.topomap.traversal_seed, world.seed, 7919, t]))
        run = explore(world, rng, cfg.topomap.traversal_m, robot_radius=cfg.episodes.robot_radius_m, config=explore_cfg)
        views = np.stack([camera_image(renderer.render(pose), cfg.camera.jpeg_quality) for pose in run.keyframes])
        out.append(Traversal(f"{world.seed}_prior{t}", views, np.arange(len(run.keyframes)), run.keyframes.copy()))
    return out


def topomap_metrics(history_by_episode: Sequence[tuple[list, list[list[float]]]], topomap_poses: Sequence[np.ndarray]) -> dict[str, Any]:
    """Localisation and routing metrics of a topological navigator's episodes.

    ``history_by_episode``: (navigator history, the record's path) per episode; the act at
    step t saw the view at path[t]. ``topomap_poses``: the map's node poses per episode.
    """
    errors, lost, replans, global_searches, no_route, steps = [], 0, 0, 0, 0, 0
    for (history, path), poses in zip(history_by_episode, topomap_poses):
        path = np.asarray(path)
        for t, h in enumerate(history):
            errors.append(float(np.linalg.norm(poses[h.node, :2] - path[t, :2])))
            lost += h.lost
            replans += h.replanned
            global_searches += h.global_search
            no_route += not math.isfinite(h.route_m)
        steps += len(history)
    n = max(len(history_by_episode), 1)
    return {
        "localisation_error_m_median": float(np.median(errors)) if errors else None,
        "localisation_error_m_mean": float(np.mean(errors)) if errors else None,
        "localised_within_1m": float(np.mean(np.asarray(errors) <= 1.0)) if errors else None,
        "lost_step_fraction": lost / steps if steps else None,
        "replans_per_episode": replans / n,
        "global_searches_per_episode": global_searches / n,
        "no_route_step_fraction": no_route / steps if steps else None,
    }


def geodesic_left(world, goal, cfg):
    """Geodesic distance to ``goal`` (x, y) from any point: a function of (x, y), None off the grid."""
    grid = world.nav_grid(cfg.episodes.robot_radius_m, cfg.episodes.margin_m)
    tree = grid.paths_from(grid.nearest_free_cell(*goal[:2]) or grid.cell_of(*goal[:2]))

    def left(x: float, y: float) -> float | None:
        cell = grid.nearest_free_cell(x, y, max_m=1.5)
        return float(tree.distance[cell]) if cell is not None and np.isfinite(tree.distance[cell]) else None

    return left


def route_progress(record, left) -> float:
    """1 − geodesic distance left / shortest path, clipped to [0, 1] (``left``: :func:`geodesic_left` of the episode)."""
    remaining = 0.0 if record.success else left(*record.path[-1][:2])
    remaining = record.shortest_path_m if remaining is None else remaining
    return float(np.clip(1.0 - remaining / max(record.shortest_path_m, 1e-6), 0.0, 1.0))


def run_topomap_eval(cfg: TopomapNavConfig) -> dict[str, Any]:
    """`lwmnav eval nav --mode topomap`."""
    start_time = time.perf_counter()
    specs = parse_specs(cfg.navigators)
    navigators: dict[str, Any] = {}
    topo_runs: dict[str, tuple[WorldModelPlaceScorer, WorldModelPlaceScorer, PlannerNavigator]] = {}
    for s in specs:
        if s.kind == "topomap":
            if s.spec not in topo_runs:
                run = RunDir(s.spec)
                model, _ = load_scorer(s.spec, cfg.precision)
                if not hasattr(model, "cfg"):
                    raise ConfigError(f"navigator {s.name!r}: topomap needs an LWM run (its place scores); {s.spec} is a baseline")
                candidates = run.candidates()
                scorers = [WorldModelPlaceScorer(model, candidates.sequences, run.crop_aspect, count, steps, device=cfg.torch_device)
                           for count, steps in ((cfg.topomap.map.loc_candidates, cfg.topomap.map.loc_steps),
                                                (cfg.topomap.goal_candidates, cfg.topomap.goal_steps))]
                # the local planner stops on the run's own arrival rule (arrival.json) where it has one
                arrival = read_rule(s.spec, "still_compatibility", model)
                topo_runs[s.spec] = (*scorers, PlannerNavigator(model, candidates, cfg.torch_device, run.crop_aspect, arrival=arrival))
            scorer, goal_scorer, local = topo_runs[s.spec]
            nav_cfg = dataclasses.replace(cfg.topomap.navigation, shortcuts=s.shortcuts)
            navigators[s.name] = TopologicalNavigator(local, scorer, nav_cfg, goal_scorer=goal_scorer)
        else:
            name, nav = build_navigator(s.spec, cfg.torch_device, robot_radius_m=cfg.episodes.robot_radius_m, precision=cfg.precision, fov_deg=cfg.camera.fov_deg)
            s.name = s.name or (f"{name} + route handover (privileged)" if s.kind == "route" else name)
            navigators[s.name] = nav
    if len(navigators) != len(specs):
        raise ConfigError("`navigators` must have distinct names (name one with NAME=SPEC)")

    episodes = nav_episodes(cfg)
    records: dict[str, list] = {s.name: [None] * len(episodes) for s in specs}
    histories: dict[str, list] = {s.name: [None] * len(episodes) for s in specs if s.kind == "topomap"}
    maps_info: list[dict[str, Any]] = []
    last_maps: dict[str, TopoMap] = {}  # run folder → the first mapped world's map
    bar = progress_bar(total=len(episodes) * len(specs), desc="eval nav (topomap)", unit="episode", disable=not cfg.progress)
    for w in range(cfg.worlds):
        ks = [k for k in range(len(episodes)) if k % cfg.worlds == w]
        if not ks:
            continue
        world = episodes[ks[0]][0]
        renderer = Renderer(world, cfg.camera.image_size, cfg.camera.camera)
        bar.set_postfix_str(f"recording and mapping world {world.seed}")
        recorded = record_traversals(world, renderer, cfg)
        built: dict[str, TopoMap] = {}
        for run_dir, (scorer, _, _) in topo_runs.items():
            travs = [dataclasses.replace(tr, images=np.stack([node_image(im, scorer.image_size, scorer.crop_aspect) for im in tr.images]))
                     for tr in recorded]
            built[run_dir] = build_map(travs, scorer, cfg.topomap.map, meta={"model_run": run_reference(run_dir), "world_seed": world.seed})
            maps_info.append({"world_seed": world.seed, "run": run_dir, **{k: built[run_dir].meta[k] for k in (
                "nodes", "sequential_edges", "shortcuts", "shortcut_proposals", "seconds")},
                "traversal_m": [float(np.linalg.norm(np.diff(tr.poses[:, :2], axis=0), axis=1).sum()) for tr in recorded]})
        last_maps = last_maps or dict(built)  # the first world's maps, kept for `save_maps`
        for s in specs:
            nav = navigators[s.name]
            if s.kind == "topomap":
                nav.set_map(built[s.spec])
            bar.set_postfix_str(f"{s.name}, world {world.seed}")
            for k in ks:
                episode = episodes[k][1]
                if s.kind == "route":
                    subgoals = route_subgoals(episode.shortest_path, cfg.topomap.route_spacing_m)
                    episode = dataclasses.replace(episode, subgoals=subgoals, subgoal_images=[renderer.render(p) for p in subgoals])
                # run_episode hands over an episode's subgoals whatever the config says: only route:SPEC episodes have them
                rec = run_episode(nav, world, episode, cfg, renderer, s.name, k)
                records[s.name][k] = rec
                if s.kind == "topomap":
                    histories[s.name][k] = (list(nav.history), rec.path, nav.map.poses,
                                            float(np.linalg.norm(nav.map.poses[nav.goal_node, :2] - episode.goal[:2])))
                bar.update(1)
    bar.close()

    lefts = [geodesic_left(world, ep.goal, cfg) for world, ep in episodes]
    drawn = [draw_episode(Path(cfg.out), k, *episodes[k], {s.name: records[s.name][k] for s in specs})
             for k in range(min(cfg.maps, len(episodes)))]
    if cfg.topomap.save_maps:
        for run_dir, topomap in last_maps.items():
            topomap.save(Path(cfg.out) / "graphs" / f"{Path(run_dir).name}_world{topomap.meta['world_seed']}.npz")
    # `map show` draws a graph over its world's walls from the header's world seed
    metrics, topo = {}, {}
    for s in specs:
        recs = records[s.name]
        metrics[s.name] = {**nav_metrics(recs), "geodesic_progress": float(np.mean([route_progress(r, lefts[r.episode]) for r in recs]))}
        if s.kind == "topomap":
            hs = histories[s.name]
            topo[s.name] = {**topomap_metrics([(h[0], h[1]) for h in hs], [h[2] for h in hs]),
                            "goal_node_error_m_median": float(np.median([h[3] for h in hs]))}
    shortcut_effect = _shortcut_effect(specs, records)
    result = {
        "config": to_dict(cfg),
        "mode": "topomap",
        "navigators": [s.name for s in specs],
        "metrics": metrics,
        "topomap": topo,
        "shortcut_effect": shortcut_effect,
        "maps": maps_info,
        "episode_maps": drawn,
        **breakdowns({s.name: records[s.name] for s in specs}, cfg),
        "episodes": [{"episode": k, "world_seed": ep.world_seed, "index": ep.index, "start": ep.start.tolist(), "goal": ep.goal.tolist(),
                      "shortest_path_m": ep.shortest_path_m} for k, (_, ep) in enumerate(episodes)],
        "records": [r.to_json() for s in specs for r in records[s.name]],
        "topomap_steps": {name: [[dataclasses.asdict(h) for h in hist[0]] for hist in hs] for name, hs in histories.items()},
        "seconds": time.perf_counter() - start_time,
    }
    out = Path(cfg.out)
    atomic_write_json(out / "nav.json", result)
    print(write_topomap_markdown(cfg, result, out / "nav.md"))
    return result


def write_topomap_markdown(cfg: TopomapNavConfig, result: Mapping[str, Any], path: Path) -> str:
    """nav.md of a topomap-mode nav.json from what it holds; returns its two main tables."""
    metrics, topo, drawn = result["metrics"], result["topomap"], result.get("episode_maps", [])
    table = markdown_table(metrics)
    text = ["# Long-range navigation on topological maps", "", table, "",
            "SR (%) by shortest-path length:", "", length_table(result["sr_by_length"]), "",
            "Goal in line of sight at the start, occluded, and all episodes:", "", sight_table(result["by_sight"]), "",
            topomap_table(metrics, topo), "", *_shortcut_lines(result["shortcut_effect"]), "", *_map_lines(result["maps"], cfg),
            *([""] + [f"![{Path(m).stem}]({m})" for m in drawn] if drawn else [])]
    atomic_write_text(path, "\n".join(text) + "\n")
    return table + "\n\n" + topomap_table(metrics, topo)


def _shortcut_effect(specs, records) -> list[dict[str, Any]]:
    """Executed path length with and without shortcuts, on the episodes both runs of one model reached."""
    out = []
    by_run: dict[str, dict[bool, str]] = {}
    for s in specs:
        if s.kind == "topomap":
            by_run.setdefault(s.spec, {})[s.shortcuts] = s.name
    for run, names in by_run.items():
        if True in names and False in names:
            a, b = records[names[True]], records[names[False]]
            both = [(x.path_length_m, y.path_length_m) for x, y in zip(a, b) if x.success and y.success]
            out.append({"run": run, "with": names[True], "without": names[False], "episodes_both_reached": len(both),
                        "path_m_with": float(np.mean([p[0] for p in both])) if both else None,
                        "path_m_without": float(np.mean([p[1] for p in both])) if both else None,
                        "sr_with": float(np.mean([r.success for r in a])), "sr_without": float(np.mean([r.success for r in b]))})
    return out


def topomap_table(metrics: Mapping[str, Mapping[str, float]], topo: Mapping[str, Mapping[str, Any]]) -> str:
    def pct(v):
        return "–" if v is None else f"{100 * v:.0f}"

    def m(v):
        return "–" if v is None else f"{v:.2f}"

    lines = ["| navigator | geodesic progress (%) | localisation error median (m) | localised within 1 m (%) | steps lost (%) | "
             "re-plans / ep. | global searches / ep. | steps without a route (%) | goal node error median (m) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, mt in metrics.items():
        t = topo.get(name, {})
        lines.append(f"| {name} | {pct(mt.get('geodesic_progress'))} | {m(t.get('localisation_error_m_median'))} | "
                     f"{pct(t.get('localised_within_1m'))} | {pct(t.get('lost_step_fraction'))} | "
                     f"{m(t.get('replans_per_episode')) if t else '–'} | {m(t.get('global_searches_per_episode')) if t else '–'} | "
                     f"{pct(t.get('no_route_step_fraction'))} | {m(t.get('goal_node_error_m_median'))} |")
    return "\n".join(lines)


def _shortcut_lines(effect: Sequence[Mapping[str, Any]]) -> list[str]:
    lines = []
    for e in effect:
        if e["episodes_both_reached"]:
            change = 100 * (1 - e["path_m_with"] / e["path_m_without"])
            lines.append(f"Shortcuts ({e['run']}): on the {e['episodes_both_reached']} episodes both reached, executed path "
                         f"{e['path_m_with']:.1f} m with shortcuts against {e['path_m_without']:.1f} m without ({change:.0f} % shorter); "
                         f"SR {100 * e['sr_with']:.0f} % against {100 * e['sr_without']:.0f} %.")
        else:
            lines.append(f"Shortcuts ({e['run']}): no episode reached by both; SR {100 * e['sr_with']:.0f} % with, "
                         f"{100 * e['sr_without']:.0f} % without.")
    return lines


def _map_lines(maps_info: Sequence[Mapping[str, Any]], cfg) -> list[str]:
    if not maps_info:
        return []
    nodes = [m["nodes"] for m in maps_info]
    cuts = [m["shortcuts"] for m in maps_info]
    secs = [m["seconds"] for m in maps_info]
    return [f"Maps: {len(maps_info)} (one per world and model), each from {cfg.topomap.traversals} prior traversal(s) of "
            f"{cfg.topomap.traversal_m:g} m; nodes every {cfg.topomap.map.node_spacing_m:g} m: {min(nodes)}–{max(nodes)} nodes, "
            f"{min(cuts)}–{max(cuts)} shortcuts, built in {np.median(secs):.1f} s (median). Localisation error is the distance from "
            f"the localised node's recorded pose to the robot's true pose (evaluation only); a step is lost when the localiser "
            f"will search the whole map next. Geodesic progress: the share of the shortest path's length the robot closed."]


__all__ = ["TopomapEvalConfig", "TopomapNavConfig", "geodesic_left", "parse_specs", "record_traversals",
           "route_progress", "run_topomap_eval", "topomap_metrics", "topomap_table"]
