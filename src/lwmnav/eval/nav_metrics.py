"""Navigation metrics, tables and maps (``docs/design.md``, "The benchmark's rules"), computed
from episode records.

Metrics per navigator: SR under the run's success rule (by default a STOP within 1 m of the
goal); SPL = success · L* / max(L*, path taken) (Habitat's), L* the episode's shortest-path
length on the navigation grid; the reach rate (within 0.5 m at any moment, the paper's rule);
the STOPs' precision (the share of STOPs within 1 m), early stops (STOP beyond 1 m) and
arrivals without a STOP (timed out after being within 1 m); mean final distance to the goal; collisions per
episode (contacts: ticks that collide after one that did not); SSIM of the last view to the
goal image; median and p90 time of one ``act`` call; with an LPIPS backbone given
(:mod:`lwmnav.eval.lpips_metric`), the paper's LPIPS: each successful episode's smallest LPIPS
of a view to the goal image, averaged (absent from the metrics without a backbone).

The records (:class:`EpisodeRecord`, defined here) come from :mod:`lwmnav.eval.benchmark`,
which imports this module; nothing here imports it back.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from lwmnav.eval.breakdowns import bin_members
from lwmnav.sim.episodes import Episode
from lwmnav.sim.layout import World



@dataclass
class EpisodeRecord:
    """What happened in one episode (poses world frame, metres and radians)."""

    navigator: str
    episode: int  # position in the benchmark's episode list
    world_seed: int
    index: int  # episode index within its world
    start: list[float]
    goal: list[float]
    shortest_path_m: float
    start_distance_m: float
    success: bool
    spl: float
    steps: int
    path_length_m: float
    final_distance_m: float
    collisions: int  # contacts: ticks that collide after one that did not
    collision_steps: int  # control steps that ended in a collision
    ssim: float
    act_ms_median: float
    act_ms_p90: float
    path: list[list[float]]  # pose after every control step, the start first
    subgoals: int = 0  # route mode: subgoals before the goal
    subgoals_reached: int = 0
    plans_checked: int = 0  # answers given with the robot clear of obstacles
    plans_blocked: int = 0  # of those, answers whose first PLAN_CHECK_M pass through an obstacle
    goal_in_sight: bool | None = None  # no wall or landmark on the line from start to goal (None: older records)
    ended_in_contact: bool | None = None  # the last control step ended against an obstacle
    lpips_min: float | None = None  # smallest LPIPS of any view to the goal image (None: no backbone given)
    stopped: bool | None = None  # the navigator said STOP (None: records older than STOP)
    closest_m: float | None = None  # nearest the robot came to the goal at any controller tick
    straight: bool | None = None  # NRNS's straight episode: geodesic/Euclidean < 1.2, goal view within 45° of the start heading
    success_rule: str = "reach"  # the rule `success` was judged by (records older than the rule: reach)
    # the navigator's own reading of the goal's distance with every answer (Answer.goal_distance_m: the
    # signal its arrival decision thresholds), None where it has none; empty: records older than it
    goal_distances: list[float | None] = dataclasses.field(default_factory=list)
    act_ms: list[float] = dataclasses.field(default_factory=list, repr=False)

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("act_ms")
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "EpisodeRecord":
        """A record as ``nav.json`` (or a resumed benchmark's ``partial/``) holds it; keys that are
        not fields (from newer or older files) are left out, missing optional fields take their defaults."""
        return cls(**{k: v for k, v in d.items() if k in _RECORD_FIELDS})


_RECORD_FIELDS = frozenset(f.name for f in dataclasses.fields(EpisodeRecord))

#: the reach rate's radius (the paper's rule) and the STOP radius (Habitat's ImageNav)
REACH_M = 0.5
STOP_M = 1.0


def closest_m(record: EpisodeRecord) -> float:
    """Nearest the robot came to the goal: at any controller tick, or for records older than
    that field at the end of a control step."""
    if record.closest_m is not None:
        return float(record.closest_m)
    return float(np.linalg.norm(np.asarray(record.path)[:, :2] - np.asarray(record.goal[:2]), axis=1).min())


def stop_metrics(records: Sequence[EpisodeRecord], reach_m: float = REACH_M, stop_m: float = STOP_M) -> dict[str, float | None]:
    """The reach rate, the share of episodes ended by STOP, the STOPs' precision (None without
    a STOP), early stops and arrivals without a STOP, as fractions of the episodes."""
    stopped = np.array([bool(r.stopped) for r in records])
    final_near = np.array([r.final_distance_m <= stop_m for r in records])
    came_near = np.array([closest_m(r) <= stop_m for r in records])
    return {
        "reach_rate": float(np.mean([closest_m(r) <= reach_m for r in records])),
        "stop_rate": float(stopped.mean()),
        "stop_precision": float(final_near[stopped].mean()) if stopped.any() else None,
        "early_stop_rate": float((stopped & ~final_near).mean()),
        "arrived_no_stop_rate": float((~stopped & came_near).mean()),
    }


def nav_metrics(records: Sequence[EpisodeRecord], reach_m: float = REACH_M, stop_m: float = STOP_M) -> dict[str, float]:
    """SR, SPL, the STOP metrics (:func:`stop_metrics`), final distance, collisions, SSIM and
    act time of one navigator's episodes, and LPIPS when the records carry it (None when no
    episode succeeded)."""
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
        **stop_metrics(records, reach_m, stop_m),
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
FAILURE_KINDS = ("early_stop", "pinned", "near_goal", "out_of_view", "wandered")
SIGHT_CLASSES = ("in_sight", "occluded", "all")


def failure_kind(record: EpisodeRecord) -> str | None:
    """Why an episode failed (None for a success), the first that applies of:

    - ``early_stop``: the navigator said STOP away from the goal;
    - ``pinned``: the last control step ended against an obstacle, or ≥ PINNED_STEP_SHARE of
      the steps did;
    - ``near_goal``: timed out after coming within NEAR_GOAL_M of the goal;
    - ``out_of_view``: the goal was hidden behind a wall or landmark at the start;
    - ``wandered``: timed out away from a goal it could see from the start.
    """
    if record.success:
        return None
    if record.stopped:
        return "early_stop"
    if record.ended_in_contact or record.collision_steps >= PINNED_STEP_SHARE * max(record.steps, 1):
        return "pinned"
    if closest_m(record) <= NEAR_GOAL_M:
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


SHAPE_CLASSES = ("straight", "curved")


def shape_metrics(records: Sequence[EpisodeRecord]) -> dict[str, dict[str, float | int | None]]:
    """SR and SPL of NRNS's straight episodes (a blind robot solves them) and of the curved
    ones (only vision does); records older than the mark are left out."""
    out = {}
    for name, want in (("straight", True), ("curved", False)):
        recs = [r for r in records if r.straight is want]
        out[name] = {"episodes": len(recs), "sr": float(np.mean([r.success for r in recs])) if recs else None,
                     "spl": float(np.mean([r.spl for r in recs])) if recs else None}
    return out


def shape_table(by_shape: Mapping[str, Mapping[str, Mapping[str, float | int | None]]], floor: str = "") -> str:
    """SR / SPL per navigator on straight and curved episodes (with ``floor``, SR against its row)."""
    first = next(iter(by_shape.values()))
    heads = [f"{cls} ({first[cls]['episodes']} ep.): SR % / SPL" for cls in SHAPE_CLASSES]
    lines = ["| navigator | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for name, classes in by_shape.items():
        cells = []
        for cls in SHAPE_CLASSES:
            m = classes[cls]
            if not m["episodes"]:
                cells.append("—")
                continue
            ratio = _ratio(m["sr"], by_shape.get(floor, {}).get(cls, {}).get("sr")) if floor and name != floor else ""
            cells.append(f"{100 * m['sr']:.0f} / {m['spl']:.2f}{ratio}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _ratio(sr: float | None, floor_sr: float | None) -> str:
    """` (N.N× floor)`, or ` (floor 0)` when the floor's SR is 0."""
    if sr is None or floor_sr is None:
        return ""
    return f" ({sr / floor_sr:.1f}× floor)" if floor_sr > 0 else " (floor 0)"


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
    lines = ["| navigator | failed | early STOP | pinned | near goal, no STOP | goal out of view | wandered off |", "|---|---|---|---|---|---|---|"]
    for name, f in failures.items():
        lines.append(f"| {name} | {f['failed']} | " + " | ".join(str(f[k]) for k in FAILURE_KINDS) + " |")
    return "\n".join(lines)


FAILURE_NOTE = (
    "Failure classes, the first that applies: *early STOP* (the navigator said STOP away from the goal); *pinned* (the last control step ended against an obstacle, or at least "
    f"{PINNED_STEP_SHARE:.0%} of the steps did); *near goal, no STOP* (timed out after coming within {NEAR_GOAL_M:g} m); *goal out "
    "of view* (a wall or landmark stood on the line from start to goal); *wandered off* (timed out away from a goal it "
    "could see). Goal in sight / occluded: the line from start to goal crosses no wall or landmark (simulator geometry, "
    "evaluation only)."
)


def length_bins(cfg: Any) -> list[tuple[float, float]]:
    """The shortest-path-length bins of a benchmark config (its ``episodes.min_m``,
    ``episodes.max_m`` and ``length_edges_m``): ``min_m``, the inner edges inside (min_m, max_m), ``max_m``."""
    lo, hi = cfg.episodes.min_m, cfg.episodes.max_m
    edges = [lo, *[e for e in cfg.length_edges_m if lo < e < hi], hi]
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


#: names of the strata when there are three (the Gibson ImageNav test set's bins)
STRATA = ("easy", "medium", "hard")


def breakdowns(records: Mapping[str, Sequence[EpisodeRecord]], cfg: Any) -> dict[str, dict[str, Any]]:
    """nav.json's per-navigator breakdowns of a benchmark config's records: SR per stratum,
    by line of sight, by NRNS shape, and the failure classes."""
    bins = length_bins(cfg)
    return {
        "sr_by_length": {name: sr_by_length(recs, bins) for name, recs in records.items()},
        "by_sight": {name: sight_metrics(recs) for name, recs in records.items()},
        "by_shape": {name: shape_metrics(recs) for name, recs in records.items()},
        "failures": {name: failure_taxonomy(recs) for name, recs in records.items()},
    }


def length_table(by_length: Mapping[str, Sequence[Mapping[str, float]]], floor: str = "") -> str:
    """SR (%) per navigator and shortest-path-length bin (easy / medium / hard when there are
    three), with the episodes per bin; with ``floor``, SR against that row."""
    first = next(iter(by_length.values()))
    names = [f"{n} " for n in STRATA] if len(first) == len(STRATA) else [""] * len(first)
    heads = [f"{n}{b['min_m']:g}–{b['max_m']:g} m ({b['episodes']} ep.)" for n, b in zip(names, first)]
    lines = ["| navigator | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    floor_rows = by_length.get(floor)
    for name, rows in by_length.items():
        cells = []
        for k, b in enumerate(rows):
            if not b["episodes"]:
                cells.append("—")
                continue
            ratio = _ratio(b["sr"], floor_rows[k]["sr"]) if floor_rows and name != floor else ""
            cells.append(f"{100 * b['sr']:.0f}{ratio}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _percent(fraction: float | None) -> str:
    return "—" if fraction is None else f"{100 * fraction:.0f}"


def markdown_table(metrics: Mapping[str, Mapping[str, float]], route: bool = False, floor: str = "") -> str:
    """One row per navigator: SR (against the ``floor`` row where one is named), SPL, the
    reach rate, the STOP metrics, final and closest distance, collisions, steps spent in
    contact, SSIM, LPIPS where the metrics have it, time per control step (and with
    ``route``, the fraction of subgoals and goal reached)."""
    with_lpips = any("lpips" in m for m in metrics.values())
    floor_sr = metrics[floor]["sr"] if floor in metrics else None
    lines = [
        "| navigator | SR (%) |" + (" SR / floor |" if floor_sr is not None else "") + " SPL | reach (%) | STOPs (%) "
        "| STOP precision (%) | early STOPs (%) | arrived, no STOP (%) | final dist. (m) | closest dist. (m) | collisions / ep. "
        "| steps in contact (%) | plans into obstacles (%) | SSIM |" + (" LPIPS (min, successes) |" if with_lpips else "")
        + " step ms (median) | step ms (p90) |" + (" route progress (%) |" if route else ""),
        "|---|---|" + ("---|" if floor_sr is not None else "") + "---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        + ("---|" if with_lpips else "") + ("---|" if route else ""),
    ]
    for name, m in metrics.items():
        lpips = m.get("lpips")
        versus = ""
        if floor_sr is not None:
            versus = "floor | " if name == floor else ("— | " if not floor_sr else f"{m['sr'] / floor_sr:.1f}× | ")
        lines.append(
            f"| {name} | {100 * m['sr']:.1f} | {versus}{m['spl']:.3f} | {_percent(m.get('reach_rate'))} | {_percent(m.get('stop_rate'))} | "
            f"{_percent(m.get('stop_precision'))} | {_percent(m.get('early_stop_rate'))} | {_percent(m.get('arrived_no_stop_rate'))} | "
            f"{m['final_distance_m']:.2f} | {m['closest_distance_m']:.2f} | "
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


# ---------------------------------------------------------------------------------------
# Comparing rows of saved results (nav.json): the studies under docs/results


def row_successes(result: Mapping[str, Any], name: str) -> tuple[Mapping[str, Any], np.ndarray]:
    """(metrics, success per episode in episode order) of the row ``name`` of an ``eval nav``
    result (what ``nav.json`` holds): rows of one benchmark then pair episode by episode."""
    if name not in result["metrics"]:
        raise KeyError(f"no row {name!r} in this result; its rows: {list(result['metrics'])}")
    records = sorted((r for r in result["records"] if r["navigator"] == name), key=lambda r: r["episode"])
    return result["metrics"][name], np.array([float(r["success"]) for r in records])


def paired_interval(gain: np.ndarray, resamples: int = 10000, seed: int = 0) -> tuple[float, float, float]:
    """The mean of per-episode differences ``gain`` (successes of one row minus another's on the
    same episodes) and its 95 % bootstrap interval over the episodes, in SR points."""
    gain = np.asarray(gain, dtype=np.float64)
    boot = np.random.default_rng(seed).choice(gain, (resamples, len(gain))).mean(axis=1)
    lo, hi = np.percentile(100 * boot, [2.5, 97.5])
    return float(100 * gain.mean()), float(lo), float(hi)



def paired_text(gain: np.ndarray) -> str:
    """:func:`paired_interval` as a table cell, in SR points: "+2.5 (-4.0 to +9.0)"."""
    return "{:+.1f} ({:+.1f} to {:+.1f})".format(*paired_interval(gain))


__all__ = [
    "EpisodeRecord",
    "paired_interval",
    "paired_text",
    "row_successes",
    "breakdowns",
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
    "REACH_M",
    "STOP_M",
    "STRATA",
    "closest_m",
    "shape_metrics",
    "shape_table",
    "stop_metrics",
    "sr_by_length",
]
