"""Tables of docs/results/topomap/README.md from the runs of topomap.sh (and the demo's nav.json for the
goal-image navigators on the same standard episodes).

    .venv/bin/python docs/results/topomap/topomap_table.py runs/topomap runs/demo/nav/nav.json > tables.md
    .venv/bin/python docs/results/topomap/topomap_table.py docs/results/topomap docs/results/topomap/demo-bf3261c/nav/nav.json.gz

Each run folder's ``nav.json`` is read, or its ``nav.json.gz`` where only that is kept.
"""

from __future__ import annotations

import sys
from pathlib import Path

from lwmnav.eval.benchmark import read_nav_json
from lwmnav.eval.nav_metrics import sight_table
from lwmnav.topomap.benchmark import topomap_table


def pct(v):
    return "–" if v is None else f"{100 * v:.0f}"


def main() -> None:
    root, demo_nav = Path(sys.argv[1]), Path(sys.argv[2])
    long = read_nav_json(root / "long")
    print("### 10–40 m episodes\n")
    print("| navigator | episodes | SR (%) | SPL | geodesic progress (%) | final dist. (m) | path (m) | steps in contact (%) | step ms (median) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, m in long["metrics"].items():
        print(f"| {name} | {m['episodes']} | {pct(m['sr'])} | {m['spl']:.3f} | {pct(m['geodesic_progress'])} | {m['final_distance_m']:.1f} | "
              f"{m['path_length_m']:.1f} | {pct(m['contact_step_fraction'])} | {m['step_ms_median']:.0f} |")
    print("\nSR (%) by shortest-path length:\n")
    bins = next(iter(long["sr_by_length"].values()))
    print("| navigator | " + " | ".join(f"{b['min_m']:g}–{b['max_m']:g} m ({b['episodes']} ep.)" for b in bins) + " |")
    print("|---|" + "---|" * len(bins))
    for name, rows in long["sr_by_length"].items():
        print(f"| {name} | " + " | ".join(pct(r["sr"]) for r in rows) + " |")
    print("\nLocalisation and routing:\n")
    print(topomap_table(long["metrics"], long["topomap"]))
    for e in long["shortcut_effect"]:
        if e["episodes_both_reached"]:
            paths = f"executed path {e['path_m_with']:.1f} m with shortcuts against {e['path_m_without']:.1f} m without"
        else:
            paths = "no episode reached both with and without them, so no path lengths to compare"
        print(f"\nShortcuts ({e['episodes_both_reached']} episodes reached by both): {paths}; SR {pct(e['sr_with'])} % with, "
              f"{pct(e['sr_without'])} % without; geodesic progress {pct(long['metrics'][e['with']]['geodesic_progress'])} % "
              f"against {pct(long['metrics'][e['without']]['geodesic_progress'])} %.")
    maps = long["maps"]
    print(f"\nMaps: {len(maps)}, {min(m['nodes'] for m in maps)}–{max(m['nodes'] for m in maps)} nodes, "
          f"{min(m['shortcuts'] for m in maps)}–{max(m['shortcuts'] for m in maps)} shortcut pairs "
          f"(of {min(m['shortcut_proposals'] for m in maps)}–{max(m['shortcut_proposals'] for m in maps)} proposed), "
          f"built in {sorted(m['seconds'] for m in maps)[len(maps) // 2]:.1f} s median. Run: {long['seconds'] / 60:.1f} min.")
    standard = read_nav_json(root / "standard")
    demo = read_nav_json(demo_nav)
    keep = {(e["world_seed"], e["index"]) for e in standard["episodes"]}
    from lwmnav.eval.nav_metrics import EpisodeRecord, sight_metrics

    by_sight = dict(standard["by_sight"])
    for name in demo["navigators"]:
        if name == "oracle":
            continue
        recs = [EpisodeRecord.from_json(r) for r in demo["records"]
                if r["navigator"] == name and (r["world_seed"], r["index"]) in keep]
        by_sight[f"{name} (demo run, goal image only)"] = sight_metrics(recs)
    print(f"\n### The standard benchmark's first {len(standard['episodes'])} episodes (2–8 m)\n")
    print(sight_table(by_sight))
    print("\n" + topomap_table(standard["metrics"], standard["topomap"]))
    print(f"\nRun: {standard['seconds'] / 60:.1f} min.")


if __name__ == "__main__":
    main()
