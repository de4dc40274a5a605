"""Rescoring a saved ``nav.json`` (``lwmnav report nav PATH``): the metrics recomputed from
its episode records, for runs older than a metric, in either of ``eval nav``'s modes. It sits
above the benchmark (:mod:`lwmnav.eval.benchmark`) and the topomap mode
(:mod:`lwmnav.topomap.benchmark`), which both write such files.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

from lwmnav.config import from_dict
from lwmnav.data.trajectory import DataError
from lwmnav.eval.benchmark import EvalNavConfig, read_nav_json, write_nav_markdown
from lwmnav.eval.nav_metrics import EpisodeRecord, breakdowns, nav_metrics
from lwmnav.io import atomic_write_bytes, atomic_write_json
from lwmnav.sim.layout import World, generate_world
from lwmnav.eval_nav import EvalNavModesConfig
from lwmnav.topomap.benchmark import write_topomap_markdown


def rescore_nav(path: str | Path) -> dict[str, Any]:
    """Recompute the metrics of a saved ``nav.json`` from its episode records and rewrite it
    and ``nav.md`` beside it (for runs older than a metric; no episode is run again).

    The records keep each episode's median and p90 ``act`` time, not every call, so the
    step-time columns are carried over from the file as they were.
    """
    path = Path(path)
    try:
        result = read_nav_json(path)
        topomap_mode = result.get("mode") == "topomap"
        cfg = from_dict(EvalNavModesConfig if topomap_mode else EvalNavConfig, result["config"])
        records = {name: [EpisodeRecord.from_json(r) for r in result["records"] if r["navigator"] == name]
                   for name in result["navigators"]}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DataError(f"{path}: not a readable nav.json of `lwmnav eval nav` ({type(exc).__name__}: {exc})") from None
    worlds: dict[int, World] = {}
    for recs in records.values():
        for r in recs:
            if r.goal_in_sight is None:  # older than the mark: the world's geometry gives it
                world = worlds.setdefault(r.world_seed, generate_world(r.world_seed, cfg.world))
                r.goal_in_sight = world.line_of_sight(r.start, r.goal)
    for name, recs in records.items():
        old = result["metrics"].get(name, {})
        # Step times are not in the records, and a topomap run's geodesic progress needs the
        # world's geodesics: both are carried over as they were.
        kept = ("step_ms_median", "step_ms_p90", "geodesic_progress")
        result["metrics"][name] = {**nav_metrics(recs, cfg.success.reach_radius_m, cfg.success.stop_radius_m), **{k: old[k] for k in kept if k in old}}
    result.update(breakdowns(records, cfg))
    result["records"] = [r.to_json() for recs in records.values() for r in recs]
    if path.suffix == ".gz":
        atomic_write_bytes(path, gzip.compress(json.dumps(result, indent=2).encode("utf-8") + b"\n", mtime=0))
    else:
        atomic_write_json(path, result)
    write = write_topomap_markdown if topomap_mode else write_nav_markdown
    print(write(cfg, result, path.with_name("nav.md")))
    return result


__all__ = ["rescore_nav"]
