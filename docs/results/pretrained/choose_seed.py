"""Choose the shipped set's training seed in training worlds (ship.sh, step 3).

Each seed's planner + reflex ran on the same 200 episodes of training worlds 0-9 (episode seed 1,
the benchmark's rules: OUT/selection-sN/nav.json, row "seed N"; one folder per seed, so that a
seed's rollouts can run while another seed still trains). The seed of most successes is chosen; a
tie goes to the lower PE of its world model on the demo's test samples
(OUT/wm-correlation-soft-sN/eval_wm.json). The benchmark's own episodes (held-out worlds, episode
seed 0) play no part. Writes OUT/selection.json and prints the chosen seed.
Usage: python docs/results/pretrained/choose_seed.py OUT SEED..."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from lwmnav.eval.benchmark import read_nav_json
from lwmnav.eval.nav_metrics import paired_interval, row_successes
from lwmnav.eval.nav_resume import UNKEYED_FIELDS
from lwmnav.io import atomic_write_json

ROW_PREFIX = "seed "


def episodes_of(result: dict) -> str:
    """What makes two rollouts the same episodes and rules: their whole benchmark config but for the
    navigators and the fields a resumed benchmark may change (workers, progress, out, maps: the
    benchmark's own UNKEYED_FIELDS)."""
    ignored = {*UNKEYED_FIELDS, "navigators"}
    return json.dumps({k: v for k, v in result["config"].items() if k not in ignored}, sort_keys=True)


def choose(out: Path, seeds: list[int]) -> dict:
    rows, episodes = [], {}
    for seed in seeds:
        folder, name = out / f"selection-s{seed}", f"{ROW_PREFIX}{seed}"
        result = read_nav_json(folder)
        if result["config"].get("held_out", True):
            raise ValueError(f"{folder}: these rollouts ran in held-out worlds; the seed is chosen in training worlds")
        if name not in result["metrics"]:
            raise KeyError(f"{folder}: no row named {name!r}; its rows: {list(result['metrics'])}")
        episodes[seed] = episodes_of(result)
        metrics, won = row_successes(result, name)
        wm_eval = json.loads((out / f"wm-correlation-soft-s{seed}" / "eval_wm.json").read_text())["metrics"]
        rows.append({"seed": seed, "episodes": len(won), "successes": int(won.sum()), "sr": metrics["sr"], "pe_m": wm_eval["pe"],
                     "won": won})
    if not rows:
        raise ValueError("no seed to choose from")
    if len(set(episodes.values())) > 1:
        raise ValueError(f"{out}: the seeds' rollouts are not the same episodes (episodes, worlds, rules differ between "
                         f"{', '.join(f'selection-s{s}' for s in seeds)}); run them again with ship.sh's command")
    best = min(rows, key=lambda r: (-r["successes"], r["pe_m"]))
    for r in rows:
        r["paired_against_chosen"] = None if r is best else list(paired_interval(r["won"] - best["won"]))
    selection = {"rollouts": [str(out / f"selection-s{seed}") for seed in seeds],
                 "rule": "most successes in training worlds; a tie: lower PE on the demo's test samples",
                 "chosen": best["seed"], "seeds": [{k: v for k, v in r.items() if k != "won"} for r in rows]}
    atomic_write_json(out / "selection.json", selection)
    return selection


if __name__ == "__main__":
    selection = choose(Path(sys.argv[1]), [int(seed) for seed in sys.argv[2:]])
    for r in selection["seeds"]:
        print(f"seed {r['seed']}: {r['successes']}/{r['episodes']} in training worlds, world model PE {r['pe_m']:.3f} m", file=sys.stderr)
    print(selection["chosen"])
