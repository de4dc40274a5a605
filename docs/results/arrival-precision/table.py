"""The arrival-precision study's tables (README.md), from run.sh's OUT or the committed records.

1. Each pairs rule replayed on the watched rollouts in training worlds (selection.json): the
   selection, made there.
2. The benchmark's row with the chosen rule (OUT/nav-chosen) against the shipped rule's row of
   the 6 000-step demo (../pretrained/demo-6000/nav/), paired over the same 200 episodes.
3. With OUT/nav-watched (the planner watched on the benchmark's own episodes), every rule replayed
   there: how the training-world choice carries over, read after the choice was made.
Usage: python docs/results/arrival-precision/table.py [ROOT]  (default: the committed records/)"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from lwmnav.arrival import ArrivalRule, replay_rule, replay_successes
from lwmnav.eval.benchmark import nav_json_file, read_nav_json
from lwmnav.eval.calibrate import watched_traces
from lwmnav.eval.nav_metrics import paired_text, row_successes

HERE = Path(__file__).resolve().parent
SHIPPED_ROW = (HERE.parent / "pretrained" / "demo-6000" / "nav" / "nav.json.gz", "LWM planner + reflex")


def row(file: Path, name: str) -> tuple[dict, np.ndarray]:
    return row_successes(read_nav_json(file), name)



def main(root: Path) -> None:
    selection = json.loads((root / "selection.json").read_text())
    print(f"**In training worlds** ({selection['episodes']} watched rollouts, worlds 0–9, episode seed 1; ceiling "
          f"{100 * selection['ceiling_sr']:.1f} %):\n")
    print("| target precision (pairs) | threshold | recall (pairs, %) | SR (%) | STOP precision (%) | early STOPs (%) | |")
    print("|---|---|---|---|---|---|---|")
    for r in selection["rules"]:
        mark = "**chosen**" if r["file"] == selection["chosen"] else ""
        print(f"| {r['target_precision']:.2f} | {r['threshold']:.3f} | {100 * r['pairs_recall']:.1f} | {100 * r['sr']:.1f} | "
              f"{100 * r['stop_precision']:.0f} | {100 * r['early_stop_rate']:.0f} | {mark} |")
    e = selection["episodes_rule"]
    print(f"| (episodes search) | {e['threshold']:.3f}, {e['consecutive']} in a row | — | {100 * e['sr']:.1f} | "
          f"{100 * e['stop_precision']:.0f} | {100 * e['early_stop_rate']:.0f} | |")

    chosen_metrics, chosen = row(root / "nav-chosen", "LWM planner + reflex")
    shipped_metrics, shipped = row(*SHIPPED_ROW)
    print("\n**The benchmark** (200 episodes, held-out worlds 0–9, episode seed 0):\n")
    print("| rule | SR (%) | SPL | STOP precision (%) | early STOPs (%) | final dist. (m) | paired against the shipped rule (95 % interval) |")
    print("|---|---|---|---|---|---|---|")
    for name, m, s in (("shipped (0.90)", shipped_metrics, shipped), (f"chosen ({selection['chosen']})", chosen_metrics, chosen)):
        print(f"| {name} | {100 * m['sr']:.1f} | {m['spl']:.3f} | {100 * m['stop_precision']:.0f} | {100 * m['early_stop_rate']:.0f} | "
              f"{m['final_distance_m']:.2f} | {'—' if s is shipped else paired_text(s - shipped)} |")

    watched = root / "nav-watched"
    if nav_json_file(watched) is None:
        return
    records = sorted((r for r in read_nav_json(watched)["records"] if r["navigator"] == "watched"), key=lambda r: r["episode"])
    signals, distances = watched_traces(records)
    ceiling = float((np.nan_to_num(distances, nan=np.inf) <= 1.0).any(axis=1).mean())
    print(f"\n**Diagnostic, read after the choice**: every rule replayed on the planner watched on the benchmark's own "
          f"{len(records)} episodes (the same weights and motion; ceiling {100 * ceiling:.1f} %):\n")
    print("| target precision (pairs) | threshold | SR (%) | STOP precision (%) | early STOPs (%) | paired against 0.90 (95 % interval) |")
    print("|---|---|---|---|---|---|")
    e = selection["episodes_rule"]
    rules = {r["file"]: (f"{r['target_precision']:.2f} | {r['threshold']:.3f}", ArrivalRule("still_compatibility", r["threshold"]))
             for r in selection["rules"]}
    rules["episodes"] = (f"(episodes search) | {e['threshold']:.3f}, {e['consecutive']} in a row",
                         ArrivalRule("still_compatibility", e["threshold"], e["consecutive"]))
    outcomes = {key: replay_successes(rule, signals, distances) for key, (_, rule) in rules.items()}
    base = outcomes.get("arrival-p0.90.json")
    for key, (cells, rule) in rules.items():
        o = replay_rule(rule, signals, distances)
        gain = "—" if base is None or key == "arrival-p0.90.json" else paired_text(outcomes[key].astype(float) - base)
        print(f"| {cells} | {100 * o['sr']:.1f} | {100 * o['stop_precision']:.0f} | {100 * o['early_stop_rate']:.0f} | {gain} |")
    same = int((outcomes[selection["chosen"]] == chosen.astype(bool)).sum())
    print(f"\nThe chosen rule replayed there and its own row (step 5) agree on {same} of {len(chosen)} episodes.")

if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "records")
