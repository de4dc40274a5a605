"""Choose the shipped set's training seed in training worlds (ship.sh, step 3).

Each seed's planner + reflex ran on the same 200 episodes of training worlds 0-9 (episode seed 1,
the benchmark's rules: OUT/selection/nav.json, rows "seed N"). The seed of most successes is
chosen; a tie goes to the lower PE of its world model on the demo's test samples
(OUT/wm-correlation-soft-sN/eval_wm.json). The benchmark's own episodes (held-out worlds, episode
seed 0) play no part. Writes OUT/selection.json and prints the chosen seed.
Usage: python docs/results/pretrained/choose_seed.py OUT"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from lwmnav.eval.benchmark import read_nav_json
from lwmnav.eval.nav_metrics import paired_interval, row_successes
from lwmnav.io import atomic_write_json

ROW_PREFIX = "seed "


def choose(out: Path) -> dict:
    result = read_nav_json(out / "selection")
    if result["config"].get("held_out", True):
        raise ValueError(f"{out / 'selection'}: these rollouts ran in held-out worlds; the seed is chosen in training worlds")
    rows = []
    for name in result["metrics"]:
        if not name.startswith(ROW_PREFIX):
            continue
        seed = int(name[len(ROW_PREFIX):])
        metrics, won = row_successes(result, name)
        wm_eval = json.loads((out / f"wm-correlation-soft-s{seed}" / "eval_wm.json").read_text())["metrics"]
        rows.append({"seed": seed, "episodes": len(won), "successes": int(won.sum()), "sr": metrics["sr"], "pe_m": wm_eval["pe"],
                     "won": won})
    if not rows:
        raise KeyError(f"{out / 'selection'}: no row named '{ROW_PREFIX}N'; its rows: {list(result['metrics'])}")
    best = min(rows, key=lambda r: (-r["successes"], r["pe_m"]))
    for r in rows:
        r["paired_against_chosen"] = None if r is best else list(paired_interval(r["won"] - best["won"]))
    selection = {"rollouts": str(out / "selection"), "rule": "most successes in training worlds; a tie: lower PE on the demo's test samples",
                 "chosen": best["seed"], "seeds": [{k: v for k, v in r.items() if k != "won"} for r in rows]}
    atomic_write_json(out / "selection.json", selection)
    return selection


if __name__ == "__main__":
    selection = choose(Path(sys.argv[1]))
    for r in selection["seeds"]:
        print(f"seed {r['seed']}: {r['successes']}/{r['episodes']} in training worlds, world model PE {r['pe_m']:.3f} m", file=sys.stderr)
    print(selection["chosen"])
