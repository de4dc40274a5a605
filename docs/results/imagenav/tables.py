"""The study's `eval nav` runs (one per episode set) as benchmark.md: per set the main table
against the vision-free floor, SR per stratum, per NRNS shape, per line of sight, and the
failure classes (lwmnav.eval.benchmark.nav_tables), rows in a fixed order.

    .venv/bin/python docs/results/imagenav/tables.py docs/results/imagenav runs/demo/nav

The standard set is the demo's own nav run (DEMO_NAV: its rows, 200 episodes) joined with
``standard-extra`` (the rows without the reflex, the same episodes).
"""

from __future__ import annotations

import sys
from pathlib import Path

from lwmnav.config import from_dict
from lwmnav.eval.benchmark import EvalNavConfig, nav_tables, read_nav_json
from lwmnav.eval.nav_metrics import markdown_table

SETS = {"standard": "standard held-out worlds (10 worlds, the demo's)", "worlds10-49": "held-out worlds 10–49 (40 worlds)"}
KEYS = ("metrics", "sr_by_length", "by_shape", "by_sight", "failures")


def loaded(set_dir: Path) -> tuple[EvalNavConfig, dict]:
    result = read_nav_json(set_dir)
    return from_dict(EvalNavConfig, result["config"]), result


def joined(*folders: Path) -> tuple[EvalNavConfig, dict]:
    """Runs on the same episodes as one (the first's config, every run's rows)."""
    runs = [loaded(f) for f in folders]
    cfg, result = runs[0]
    for folder, (_, other) in zip(folders[1:], runs[1:]):
        if [e["start"] for e in result["episodes"]] != [e["start"] for e in other["episodes"]]:
            raise SystemExit(f"{folders[0]} and {folder} ran different episodes")
        result = {**result, **{key: {**result[key], **other[key]} for key in KEYS}, "seconds": result["seconds"] + other["seconds"],
                  "records": result["records"] + other["records"]}
    return cfg, result


STOP_BINS = ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 99.0))


def stop_table(result: dict) -> str:
    """Where each row's STOPs left the robot: shares of its STOPs by final distance, the step
    they came at, and how many came with the bumper pressed."""
    lines = ["| navigator | STOPs | " + " | ".join(f"{lo:g}–{hi:g} m" if hi < 99 else f"> {lo:g} m" for lo, hi in STOP_BINS)
             + " | median step | in contact |", "|---|---|" + "---|" * len(STOP_BINS) + "---|---|"]
    for name in result["metrics"]:
        stops = [r for r in result["records"] if r["navigator"] == name and r.get("stopped")]
        if not stops:
            continue
        d = [r["final_distance_m"] for r in stops]
        shares = [sum(lo <= x < hi for x in d) / len(d) for lo, hi in STOP_BINS]
        steps = sorted(r["steps"] for r in stops)
        contact = sum(bool(r.get("ended_in_contact")) for r in stops)
        lines.append(f"| {name} | {len(stops)} | " + " | ".join(f"{100 * v:.0f} %" for v in shares)
                     + f" | {steps[len(steps) // 2]} | {contact} |")
    return "\n".join(lines)


def main(out: Path, demo_nav: Path) -> None:
    lines = ["# Image-goal benchmark: the demo's models under the benchmark's rules", "",
             "Made by `docs/results/imagenav/run.sh` (see README.md here for the question, commit, command and conclusion).", ""]
    for name, title in SETS.items():
        if name == "standard":
            if not (demo_nav.is_dir() and (out / "standard-extra").is_dir()):
                continue
            extra = [out / "standard-extra"] + ([out / "standard-strict"] if (out / "standard-strict").is_dir() else [])
            cfg, result = joined(demo_nav, *extra)
        elif (out / name).is_dir():
            cfg, result = joined(*sorted(p for p in out.glob(f"{name}*") if p.is_dir()))
        else:
            continue
        order = ["oracle", "LWM planner + reflex", "LWM policy + GRPO + reflex", "BC + reflex", "LWM planner + search + reflex", "LWM planner + reflex (STOP 2 in a row)",
                 "LWM planner + reflex (97 % STOP precision on pairs)",
                 "LWM planner", "LWM policy + GRPO", "BC", "blind + reflex", "blind",
                 "LWM planner (no vision)", "LWM policy + GRPO (no vision)", "BC (no vision)"]
        rank = {n: k for k, n in enumerate(order)}
        for key in KEYS:
            result[key] = dict(sorted(result[key].items(), key=lambda kv: rank.get(kv[0], len(order))))
        table = markdown_table(result["metrics"], floor=cfg.floor)
        lines += [f"## {title}", "",
                  f"{len(result['episodes'])} episodes per row, seed {cfg.episodes.seed}, worlds {cfg.first_world}–{cfg.first_world + cfg.worlds - 1} "
                  f"of the held-out range; {result['seconds'] / 60:.1f} min of `eval nav` in all.", "",
                  table, "", *nav_tables(cfg, result),
                  "Where the STOPs left the robot (final distance to the goal), when they came and how many with the bumper pressed:",
                  "", stop_table(result), ""]
    path = out / "benchmark.md"
    path.write_text("\n".join(lines) + "\n")
    print(path.read_text())


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/results/imagenav"), Path(sys.argv[2] if len(sys.argv) > 2 else "runs/demo/nav"))
