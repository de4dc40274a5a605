"""The planner target of issue #37 (README.md): each shipped set's `LWM planner + reflex` on the
demo's 200 benchmark episodes, paired episode by episode against the demo's planner when the
issue was filed (the stacked-encoder demo, ../imagenav/standard-main/), against today's demo
(../demo/: it took the issue's levers that paid within its budget) and against the set shipped
before. The 12 000-step recipe's two seeds both count (the seed was chosen in training
worlds, selection.json), and so does their mean.
Usage: python docs/results/pretrained/planner_rows.py"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lwmnav.eval.benchmark import read_nav_json
from lwmnav.eval.nav_metrics import paired_text, row_successes

HERE = Path(__file__).resolve().parent
PLANNER = "LWM planner + reflex"
#: (label, nav.json, row)
ISSUE = ("the demo's planner when #37 was filed (stacked encoder)", HERE.parent / "imagenav" / "standard-main" / "nav.json.gz", PLANNER)
TODAY = ("today's demo (3 000-step encoder, ../demo/)", HERE.parent / "demo" / "nav" / "nav.json.gz", PLANNER)
BEFORE = ("6 000-step set (shipped before, demo-6000/)", HERE / "demo-6000" / "nav" / "nav.json.gz", PLANNER)
SEEDS = (("12 000-step seed 1 (chosen, shipped; demo/)", HERE / "demo" / "nav" / "nav.json.gz", PLANNER),
         ("12 000-step seed 0 (benchmark-s0/)", HERE / "benchmark-s0" / "nav.json.gz", "seed 0"))


def episodes(result) -> list[tuple]:
    """Each episode's world, start and goal: rows pair only over the same episodes."""
    return sorted({(r["episode"], r["world_seed"], tuple(r["start"]), tuple(r["goal"])) for r in result["records"]})



def main() -> None:
    results = {label: (read_nav_json(file), name) for label, file, name in (ISSUE, TODAY, BEFORE, *SEEDS)}
    reference = episodes(results[ISSUE[0]][0])
    for label, (result, _) in results.items():
        if episodes(result) != reference:
            raise SystemExit(f"{label}: not the episodes of {ISSUE[1]}; rows pair only over the same episodes")
    rows = {label: row_successes(result, name) for label, (result, name) in results.items()}
    bases = [rows[label][1] for label, _, _ in (ISSUE, TODAY, BEFORE)]
    print("| set | SR (%) | SPL | STOP precision (%) | early STOPs (%) | final dist. (m) | paired against #37's demo (95 % interval) "
          "| against today's demo | against the 6 000-step set |")
    print("|---|---|---|---|---|---|---|---|---|")
    for i, (label, (m, s)) in enumerate(rows.items()):
        against = " | ".join(paired_text(s - b) if j < i else "—" for j, b in enumerate(bases))
        print(f"| {label} | {100 * m['sr']:.1f} | {m['spl']:.3f} | {100 * m['stop_precision']:.0f} | {100 * m['early_stop_rate']:.0f} | "
              f"{m['final_distance_m']:.2f} | {against} |")
    mean = np.mean([rows[label][1] for label, _, _ in SEEDS], axis=0)
    print(f"| 12 000-step recipe, mean of its {len(SEEDS)} seeds | {100 * mean.mean():.1f} | | | | | "
          + " | ".join(paired_text(mean - b) for b in bases) + " |")


if __name__ == "__main__":
    main()
