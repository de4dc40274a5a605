"""The arrival study's table (README.md): each model's benchmark row under its pairs rule (the
committed rows earlier results published) and under its episodes rule (run.sh's), on the same
200 episodes, with the paired difference per model and over the study's seeds.
Usage: python docs/results/arrival/table.py [ROOT]  (ROOT: run.sh's runs/arrival, or the
committed copies, docs/results/arrival/records, the default)"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from lwmnav.eval.benchmark import read_nav_json
from lwmnav.eval.nav_metrics import paired_interval, row_successes

ROOT = Path(__file__).resolve().parents[3]

#: model → (its pairs-rule benchmark file, the row in it); run.sh's copies name the models
PAIRS_ROWS = {
    "demo-wm": ("docs/results/demos/a53ae2b/nav/nav.json.gz", "LWM planner + reflex"),
    "demo-bc": ("docs/results/demos/a53ae2b/nav/nav.json.gz", "BC + reflex"),
    **{f"soft-s{s}": (f"docs/results/correlation/records/nav-correlation-soft-s{s}/nav.json.gz", None) for s in range(3)},
}
COLUMNS = (("sr", "SR (%)", 100, "{:.1f}"), ("spl", "SPL", 1, "{:.3f}"), ("stop_precision", "STOP precision (%)", 100, "{:.0f}"),
           ("early_stop_rate", "early STOPs (%)", 100, "{:.0f}"), ("arrived_no_stop_rate", "arrived, no STOP (%)", 100, "{:.0f}"),
           ("final_distance_m", "final dist. (m)", 1, "{:.2f}"))


def _nav(path: Path, row: str | None) -> tuple[dict, np.ndarray]:
    """(metrics, successes by episode) of one row of a nav.json (or nav.json.gz)."""
    file = next((f for f in (path, Path(f"{path}.gz"), Path(str(path).removesuffix(".gz"))) if f.is_file()), None)
    if file is None:
        raise FileNotFoundError(path)
    nav = read_nav_json(file)
    return row_successes(nav, row or next(iter(nav["metrics"])))


def _paired(gain: np.ndarray) -> str:
    return "{:+.1f} points (95 % bootstrap interval over the episodes {:+.1f} to {:+.1f})".format(*paired_interval(gain))


def main(root: Path) -> None:
    head = "| model | rule | threshold, answers in a row | SR in training worlds (%) | " + " | ".join(h for _, h, _, _ in COLUMNS) + " |"
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
    gains = {}
    for model, (pairs_file, row) in PAIRS_ROWS.items():
        run = root / model
        rule_file = run / "arrival.json"
        if not rule_file.is_file():
            continue
        rule = json.loads(rule_file.read_text())
        if rule["calibration"].get("source") != "episodes":
            continue
        pairs = json.loads((run / "arrival-pairs.json").read_text())
        try:
            ep_metrics, ep_success = _nav(root / f"nav-{model}" / "nav.json", None)
            pr_metrics, pr_success = _nav(ROOT / pairs_file, row)
        except FileNotFoundError:
            continue
        replayed = rule["calibration"]["previous_rule"]
        for name, r, metrics, train_sr in (("pairs", pairs, pr_metrics, replayed["sr"]), ("episodes", rule, ep_metrics, rule["calibration"]["sr"])):
            cells = " | ".join(fmt.format(scale * metrics[key]) if metrics.get(key) is not None else "—" for key, _, scale, fmt in COLUMNS)
            lines.append(f"| {model} | {name} | ≤ {r['threshold']:.3f}, {r['consecutive']} | {100 * train_sr:.1f} | {cells} |")
        gains[model] = ep_success - pr_success
    print("\n".join(lines))
    print()
    for model, gain in gains.items():
        print(f"* {model}: episodes rule against pairs rule, the same {len(gain)} episodes: SR {_paired(gain)}.")
    seeds = [gains[m] for m in gains if m.startswith("soft-s")]
    if len(seeds) > 1:
        per_seed = [100 * g.mean() for g in seeds]
        print(f"* correlation-soft world models, {len(seeds)} seeds: SR gain {np.mean(per_seed):+.1f} ± {np.std(per_seed, ddof=1):.1f} "
              f"points (per seed {', '.join(f'{g:+.1f}' for g in per_seed)}); episodes pooled: {_paired(np.mean(seeds, axis=0))}.")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "results" / "arrival" / "records")
