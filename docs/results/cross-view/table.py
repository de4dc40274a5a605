"""The cross-view study's tables (README.md): the pose-pretrained cross-view arm (run.sh) against
the correlation encoder with soft matches at the same steps (3 000 + 1 300, ../long-recipe/'s
three seeds), offline on both sample sets and in closed loop, paired over the same episodes.
Usage: python docs/results/cross-view/table.py [ROOT]  (ROOT: run.sh's runs/cross-view, or the
committed copies, docs/results/cross-view/records, the default)"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from lwmnav.eval.benchmark import nav_json_file, read_nav_json
from lwmnav.eval.nav_metrics import paired_interval, row_successes

HERE = Path(__file__).resolve().parent
BASELINE = HERE.parent / "long-recipe" / "records" / "loc-long"
SETS = (("demo test samples (training worlds)", ""), ("held-out worlds", "_heldout"))


def arms(root: Path) -> list[tuple[str, str, Path, Path, Path]]:
    """(arm, seed, encoder run, world-model run, nav folder) of each run with its records."""
    found = []
    for enc in sorted(root.glob("enc-s[0-9]*")):
        seed = enc.name.rsplit("-s", 1)[1]
        found.append(("cross-view", seed, enc, root / f"wm-s{seed}", root / f"nav-s{seed}"))
    for enc in sorted(BASELINE.glob("enc-correlation-soft-s[0-9]*")):
        seed = enc.name.rsplit("-s", 1)[1]
        found.append(("correlation-soft", seed, enc, BASELINE / f"wm-correlation-soft-s{seed}", BASELINE / f"nav-correlation-soft-s{seed}"))
    return found


def offline(rows, kind: str, suffix: str) -> list[str]:
    lines = ["| arm | seed | PE (m) | × prior | ACC3 (%) | 0–15° | 15–45° | 45–90° | 90–180° | steps |", "|---|---|---|---|---|---|---|---|---|---|"]
    for arm, seed, enc, wm, _ in rows:
        run = enc if kind == "policy" else wm
        file = run / f"eval_{kind}{suffix}.json"
        if not file.is_file():
            continue
        m = json.loads(file.read_text())["metrics"]
        # eval policy has no prior control: both rows read the world model's on the same samples
        prior = json.loads((wm / f"eval_wm{suffix}.json").read_text())["metrics"]["pe_prior"]
        ratio = f"{m['pe'] / prior:.2f}"
        acc3 = f"{100 * m['acc3']:.1f}" if m.get("acc3") is not None else "—"
        bins = " | ".join(f"{b['pe']:.3f}" for b in m["by_goal_bearing"])
        steps = json.loads((run / "summary.json").read_text())["steps"]
        lines.append(f"| {arm} | {seed} | {m['pe']:.3f} | {ratio} | {acc3} | {bins} | {steps} |")
    return lines


def closed_loop(rows) -> list[str]:
    lines = ["| arm | seed | SR (%) | SPL | STOP precision (%) | early STOPs (%) | final dist. (m) |", "|---|---|---|---|---|---|---|"]
    successes: dict[tuple[str, str], np.ndarray] = {}
    for arm, seed, _, _, nav in rows:
        if nav_json_file(nav) is None:
            continue
        result = read_nav_json(nav)
        m, s = row_successes(result, next(iter(result["metrics"])))
        successes[arm, seed] = s
        lines.append(f"| {arm} | {seed} | {100 * m['sr']:.1f} | {m['spl']:.3f} | {100 * m['stop_precision']:.0f} | "
                     f"{100 * m['early_stop_rate']:.0f} | {m['final_distance_m']:.2f} |")
    base = [s for (arm, _), s in successes.items() if arm == "correlation-soft"]
    for (arm, seed), s in successes.items():
        if arm != "cross-view":
            continue
        if ("correlation-soft", seed) in successes:
            lines.append("\ncross-view seed {} against correlation-soft seed {} (the same 200 episodes): {:+.1f} points "
                         "(95 % interval {:+.1f} to {:+.1f})".format(seed, seed, *paired_interval(s - successes["correlation-soft", seed])))
        if base:
            lines.append("cross-view seed {} against the mean of correlation-soft's {} seeds: {:+.1f} points "
                         "(95 % interval {:+.1f} to {:+.1f})".format(seed, len(base), *paired_interval(s - np.mean(base, axis=0))))
    return lines


def main(root: Path) -> None:
    rows = arms(root)
    for title, suffix in SETS:
        print(f"\n**The encoder alone (`eval policy`), {title}:**\n")
        print("\n".join(offline(rows, "policy", suffix)))
        print(f"\n**The world model (`eval wm`), {title}:**\n")
        print("\n".join(offline(rows, "wm", suffix)))
    print("\n**Closed loop** (`LWM planner + reflex`, the demo's 200 episodes, held-out worlds 0–9, episode seed 0):\n")
    print("\n".join(closed_loop(rows)))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "records")
