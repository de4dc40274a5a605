"""Navigation metrics, tables and maps (SPEC §7), computed from episode records.

Metrics per navigator: SR; SPL = success · L* / max(L*, path taken), L* the episode's
shortest-path length on the navigation grid; mean final distance to the goal; collisions per
episode (contacts: ticks that collide after one that did not); SSIM of the last view to the
goal image; median and p90 time of one ``act`` call; with an LPIPS backbone given
(:mod:`lwmnav.eval.lpips_metric`), the paper's LPIPS: each successful episode's smallest LPIPS
of a view to the goal image, averaged (absent from the metrics without a backbone).

The records come from :mod:`lwmnav.eval.episode`, which imports this module; this module
names the record and config types in annotations only, so nothing here imports it back.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from lwmnav.eval.wm_metrics import bin_members
from lwmnav.sim.episodes import Episode
from lwmnav.sim.layout import World

if TYPE_CHECKING:
    from lwmnav.eval.episode import EpisodeRecord, NavConfig


def nav_metrics(records: Sequence[EpisodeRecord]) -> dict[str, float]:
    """SR, SPL, final distance, collisions, SSIM and act time of one navigator's episodes, and
    LPIPS when the records carry it (None when no episode succeeded)."""
    if not records:
        raise ValueError("no episodes to score")
    times = [t for r in records for t in r.act_ms]
    goal_distance = [np.linalg.norm(np.asarray(r.path)[:, :2] - np.asarray(r.goal[:2]), axis=1) for r in records]
    lpips = {}
    if any(r.lpips_min is not None for r in records):
        reached = [r.lpips_min for r in records if r.success and r.lpips_min is not None]
        lpips = {"lpips": float(np.mean(reached)) if reached else None}
    return {
        "episodes": len(records),
        "sr": float(np.mean([r.success for r in records])),
        "spl": float(np.mean([r.spl for r in records])),
        "final_distance_m": float(np.mean([r.final_distance_m for r in records])),
        "start_distance_m": float(np.mean([r.start_distance_m for r in records])),
        "collisions_per_episode": float(np.mean([r.collisions for r in records])),
        # how failures look: pinned against an obstacle, or never near the goal
        "contact_step_fraction": float(np.mean([r.collision_steps / max(r.steps, 1) for r in records])),
        "closest_distance_m": float(np.mean([d.min() for d in goal_distance])),
        # answers (given clear of obstacles) whose first PLAN_CHECK_M run into one
        # (None for records older than the check)
        "blocked_plan_fraction": (sum(r.plans_blocked for r in records) / checked) if (checked := sum(r.plans_checked for r in records)) else None,
        "ssim": float(np.mean([r.ssim for r in records])),
        "path_length_m": float(np.mean([r.path_length_m for r in records])),
        "steps": float(np.mean([r.steps for r in records])),
        "step_ms_median": float(np.median(times)) if times else 0.0,
        "step_ms_p90": float(np.percentile(times, 90)) if times else 0.0,
        # route mode: subgoals and the goal reached, as a fraction of all of them
        "route_progress": float(np.mean([(r.subgoals_reached + r.success) / (r.subgoals + 1) for r in records])),
        **lpips,
    }


#: a failed episode ended within this distance of the goal at some control step: "near goal"
NEAR_GOAL_M = 1.0
#: a failed episode whose last step ended in contact, or that spent at least this share of its
#: steps in contact, is "pinned"
PINNED_STEP_SHARE = 0.5
#: failure classes in the order they are tested: the first that applies names the failure
FAILURE_KINDS = ("pinned", "near_goal", "out_of_view", "wandered")
SIGHT_CLASSES = ("in_sight", "occluded", "all")


def failure_kind(record: EpisodeRecord) -> str | None:
    """Why an episode failed (None for a success), the first that applies of:

    - ``pinned``: the last control step ended against an obstacle, or ≥ PINNED_STEP_SHARE of
      the steps did;
    - ``near_goal``: timed out after coming within NEAR_GOAL_M of the goal;
    - ``out_of_view``: the goal was hidden behind a wall or landmark at the start;
    - ``wandered``: timed out away from a goal it could see from the start.
    """
    if record.success:
        return None
    if record.ended_in_contact or record.collision_steps >= PINNED_STEP_SHARE * max(record.steps, 1):
        return "pinned"
    closest = float(np.linalg.norm(np.asarray(record.path)[:, :2] - np.asarray(record.goal[:2]), axis=1).min())
    if closest <= NEAR_GOAL_M:
        return "near_goal"
    if record.goal_in_sight is False:
        return "out_of_view"
    return "wandered"


def failure_taxonomy(records: Sequence[EpisodeRecord]) -> dict[str, int]:
    """Episodes per failure class (and ``failed`` in all) of one navigator."""
    kinds = [failure_kind(r) for r in records]
    return {"failed": sum(k is not None for k in kinds), **{kind: kinds.count(kind) for kind in FAILURE_KINDS}}


def sight_metrics(records: Sequence[EpisodeRecord]) -> dict[str, dict[str, float | int | None]]:
    """SR, SPL and share of control steps in contact for episodes whose goal was in line of
    sight at the start, for those where it was hidden, and for all (None for an empty class;
    records older than the line-of-sight mark count in ``all`` only)."""
    groups = {
        "in_sight": [r for r in records if r.goal_in_sight is True],
        "occluded": [r for r in records if r.goal_in_sight is False],
        "all": list(records),
    }
    out = {}
    for name, recs in groups.items():
        out[name] = {
            "episodes": len(recs),
            "sr": float(np.mean([r.success for r in recs])) if recs else None,
            "spl": float(np.mean([r.spl for r in recs])) if recs else None,
            "contact_step_fraction": float(np.mean([r.collision_steps / max(r.steps, 1) for r in recs])) if recs else None,
        }
    return out


def sight_table(by_sight: Mapping[str, Mapping[str, Mapping[str, float | int | None]]]) -> str:
    """SR / SPL / steps in contact per navigator, for goal in sight, occluded and all."""
    first = next(iter(by_sight.values()))
    heads = [f"{cls.replace('_', ' ')} ({first[cls]['episodes']} ep.): SR % / SPL / contact %" for cls in SIGHT_CLASSES]
    lines = ["| navigator | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for name, classes in by_sight.items():
        cells = []
        for cls in SIGHT_CLASSES:
            m = classes[cls]
            cells.append("—" if not m["episodes"] else f"{100 * m['sr']:.0f} / {m['spl']:.2f} / {100 * m['contact_step_fraction']:.0f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def failure_table(failures: Mapping[str, Mapping[str, int]]) -> str:
    """Failed episodes per navigator by class (:func:`failure_kind`)."""
    lines = ["| navigator | failed | pinned | near goal | goal out of view | wandered off |", "|---|---|---|---|---|---|"]
    for name, f in failures.items():
        lines.append(f"| {name} | {f['failed']} | " + " | ".join(str(f[k]) for k in FAILURE_KINDS) + " |")
    return "\n".join(lines)


FAILURE_NOTE = (
    "Failure classes, the first that applies: *pinned* (the last control step ended against an obstacle, or at least "
    f"{PINNED_STEP_SHARE:.0%} of the steps did); *near goal* (timed out after coming within {NEAR_GOAL_M:g} m); *goal out "
    "of view* (a wall or landmark stood on the line from start to goal); *wandered off* (timed out away from a goal it "
    "could see). Goal in sight / occluded: the line from start to goal crosses no wall or landmark (simulator geometry, "
    "evaluation only)."
)


def length_bins(cfg: NavConfig) -> list[tuple[float, float]]:
    """The shortest-path-length bins: ``min_m``, the inner edges inside (min_m, max_m), ``max_m``."""
    edges = [cfg.min_m, *[e for e in cfg.length_edges_m if cfg.min_m < e < cfg.max_m], cfg.max_m]
    return list(zip(edges[:-1], edges[1:]))


def sr_by_length(records: Sequence[EpisodeRecord], bins: Sequence[tuple[float, float]]) -> list[dict[str, float]]:
    """SR per shortest-path-length bin [lo, hi) (the last bin includes hi); None for an empty bin
    (nav.json stays valid JSON, as for ``blocked_plan_fraction``)."""
    success = np.array([r.success for r in records], dtype=np.float64)
    rows = []
    for (lo, hi), inside in zip(bins, bin_members([r.shortest_path_m for r in records], bins)):
        rows.append({"min_m": lo, "max_m": hi, "episodes": int(inside.sum()),
                     "sr": float(success[inside].mean()) if inside.any() else None})
    return rows


def length_table(by_length: Mapping[str, Sequence[Mapping[str, float]]]) -> str:
    """SR (%) per navigator and shortest-path-length bin, with the episodes per bin."""
    first = next(iter(by_length.values()))
    heads = [f"{b['min_m']:g}–{b['max_m']:g} m ({b['episodes']} ep.)" for b in first]
    lines = ["| navigator | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for name, rows in by_length.items():
        lines.append(f"| {name} | " + " | ".join("—" if not b["episodes"] else f"{100 * b['sr']:.0f}" for b in rows) + " |")
    return "\n".join(lines)


def _percent(fraction: float | None) -> str:
    return "—" if fraction is None else f"{100 * fraction:.0f}"


def markdown_table(metrics: Mapping[str, Mapping[str, float]], route: bool = False) -> str:
    """One row per navigator: SR, SPL, final and closest distance, collisions, steps spent in
    contact, SSIM, LPIPS where the metrics have it, time per control step (and with ``route``,
    the fraction of subgoals and goal reached)."""
    with_lpips = any("lpips" in m for m in metrics.values())
    lines = [
        "| navigator | SR (%) | SPL | final dist. (m) | closest dist. (m) | collisions / ep. | steps in contact (%) "
        "| plans into obstacles (%) | SSIM |" + (" LPIPS (min, successes) |" if with_lpips else "")
        + " step ms (median) | step ms (p90) |" + (" route progress (%) |" if route else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if with_lpips else "") + ("---|" if route else ""),
    ]
    for name, m in metrics.items():
        lpips = m.get("lpips")
        lines.append(
            f"| {name} | {100 * m['sr']:.1f} | {m['spl']:.3f} | {m['final_distance_m']:.2f} | {m['closest_distance_m']:.2f} | "
            f"{m['collisions_per_episode']:.2f} | {100 * m['contact_step_fraction']:.0f} | "
            f"{_percent(m.get('blocked_plan_fraction'))} | {m['ssim']:.3f} | "
            + (("— | " if lpips is None else f"{lpips:.3f} | ") if with_lpips else "")
            + f"{m['step_ms_median']:.1f} | {m['step_ms_p90']:.1f} |"
            + (f" {100 * m['route_progress']:.1f} |" if route else "")
        )
    return "\n".join(lines)


def draw_episode(out: Path, k: int, world: World, episode: Episode, recs: Mapping[str, EpisodeRecord]) -> str:
    """Top-down map of episode ``k`` under ``out``/maps with every navigator's path and the
    shortest one; returns its path relative to ``out`` (as nav.md links it)."""
    from lwmnav.sim.topdown import render_world_map

    paths = {name: np.asarray(r.path)[:, :2] for name, r in recs.items()}
    paths["shortest path"] = episode.shortest_path
    outcome = ", ".join(f"{name} {'reached' if r.success else 'failed'}" for name, r in recs.items())
    rel = f"maps/episode_{k:03d}.png"
    render_world_map(world, out / rel, paths, dpi=90,
                     title=f"episode {k} (world {world.seed}, #{episode.index}), shortest path "
                           f"{episode.shortest_path_m:.1f} m: {outcome}")
    return rel


__all__ = [
    "FAILURE_KINDS",
    "FAILURE_NOTE",
    "draw_episode",
    "failure_kind",
    "failure_table",
    "failure_taxonomy",
    "sight_metrics",
    "sight_table",
    "length_bins",
    "length_table",
    "markdown_table",
    "nav_metrics",
    "sr_by_length",
]
