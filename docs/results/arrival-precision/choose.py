"""Choose the shipped planner's arrival precision in training worlds (run.sh, step 4).

Every pairs rule of run.sh (OUT/arrival-pP.json) is replayed on the planner's watched rollouts
in training worlds (OUT/sim-lwm/arrival-rollouts/nav.json: its motion does not depend on the
rule, so each replays exactly); the precision of most successes there is chosen, ties to the
higher precision. Writes OUT/selection.json and OUT/arrival-chosen.json (a copy of that rule).
Usage: python docs/results/arrival-precision/choose.py OUT"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from lwmnav.arrival import ArrivalRule, replay_rule, rule_from_dict
from lwmnav.eval.benchmark import read_nav_json
from lwmnav.eval.calibrate import ROLLOUTS_DIR, watched_traces
from lwmnav.io import atomic_write_json


def read_rule(path: Path) -> ArrivalRule:
    return rule_from_dict(json.loads(path.read_text()))


def main(out: Path) -> dict:
    rollouts = out / "sim-lwm" / ROLLOUTS_DIR / "nav.json"
    records = [r for r in read_nav_json(rollouts)["records"] if r["navigator"] == "watched"]
    signals, distances = watched_traces(records)
    rows = []
    for path in sorted(out.glob("arrival-p*.json")):
        rule = read_rule(path)
        c = rule.calibration
        rows.append({"file": path.name, "target_precision": c["target_precision"], "threshold": rule.threshold,
                     "pairs_precision": c["precision"], "pairs_recall": c["recall"], **replay_rule(rule, signals, distances)})
    if not rows:
        raise FileNotFoundError(f"{out}: no arrival-p*.json (run.sh's step 2)")
    best = max(rows, key=lambda r: (r["sr"], r["target_precision"]))
    episodes = read_rule(out / "arrival-episodes.json")
    result = {"rollouts": str(rollouts), "episodes": len(records), "ceiling_sr": float((distances <= 1.0).any(axis=1).mean()),
              "rules": rows, "chosen": best["file"],
              "episodes_rule": {"threshold": episodes.threshold, "consecutive": episodes.consecutive,
                                **replay_rule(episodes, signals, distances)}}
    atomic_write_json(out / "selection.json", result)
    shutil.copyfile(out / best["file"], out / "arrival-chosen.json")
    print(f"{len(records)} watched rollouts in training worlds (ceiling {result['ceiling_sr']:.1%}):")
    for r in rows:
        print(f"  precision {r['target_precision']:.2f}: threshold {r['threshold']:.4f}, training-world SR {r['sr']:.1%}, STOP precision "
              f"{r['stop_precision']:.1%}, early STOPs {r['early_stop_rate']:.1%}" + ("  <- chosen" if r is best else ""))
    e = result["episodes_rule"]
    print(f"  (the episodes search's own rule: ≤ {e['threshold']:.4f}, {e['consecutive']} in a row, SR {e['sr']:.1%})")
    return result


if __name__ == "__main__":
    main(Path(sys.argv[1]))
