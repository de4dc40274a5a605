"""The long-recipe study's tables (README.md): the correlation-soft encoder and world model at
the demo's earlier steps (1 100 + 1 300, the correlation study's runs) against 3 000 encoder
steps with 1 300 or 700 world-model steps, 6 000 + 1 300 (3 seeds) and 12 000 + 1 300 (one seed), per seed and as means, on the demo's test samples
and on the held-out worlds.
Usage: python docs/results/long-recipe/table.py [runs]  (reads runs/loc, runs/loc-long, runs/loc-long700, runs/loc-6000, runs/loc-12000,
or their committed copies: python docs/results/long-recipe/table.py docs/results/long-recipe/records)"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ARM = "correlation-soft"
#: (recipe, folder under the root holding enc-ARM-sN and wm-ARM-sN)
RECIPES = (("1 100 + 1 300 (the demo before)", "loc"), ("3 000 + 1 300", "loc-long"), ("3 000 + 700", "loc-long700"),
           ("6 000 + 1 300", "loc-6000"), ("12 000 + 1 300", "loc-12000"))
SETS = (("demo test samples (training worlds)", ""), ("held-out worlds", "_heldout"))


ROOT = Path(__file__).resolve().parents[3]


def _folder(root: Path, folder: str) -> Path:
    """root/folder; the 1 100-step runs' committed copies are the correlation study's records."""
    if (root / folder).is_dir() or folder != "loc":
        return root / folder
    return ROOT / "docs" / "results" / "correlation" / "records"


def _rows(root: Path, kind: str, prefix: str, suffix: str) -> list[str]:
    lines = []
    for recipe, folder in RECIPES:
        recipe = recipe.split(" + ")[0] if prefix == "enc" else recipe
        got = []
        for run in sorted(_folder(root, folder).glob(f"{prefix}-{ARM}-s[0-9]*")):
            file = run / f"eval_{kind}{suffix}.json"
            if not file.is_file() or run.is_symlink():  # an encoder shared with another recipe is listed once
                continue
            m = json.loads(file.read_text())["metrics"]
            steps = json.loads((run / "summary.json").read_text())["steps"]
            acc3 = 100 * m["acc3"] if "acc3" in m else float("nan")
            values = [m["pe"], acc3, *(b["pe"] for b in m["by_goal_bearing"])]
            got.append(values)
            cells = " | ".join("—" if np.isnan(v) else f"{v:.1f}" if i == 1 else f"{v:.3f}" for i, v in enumerate(values))
            lines.append(f"| {recipe} | {run.name.rsplit('-s', 1)[1]} | {steps} | {cells} |")
        if len(got) > 1:
            a = np.array(got)
            means = [float(np.mean(c[~np.isnan(c)])) if (~np.isnan(c)).any() else float("nan") for c in a.T]
            mean = " | ".join("—" if np.isnan(v) else f"{v:.1f}" if i == 1 else f"{v:.3f}" for i, v in enumerate(means))
            lines.append(f"| **{recipe}, mean of {len(got)}** | | | **{a[:, 0].mean():.3f}** ± {a[:, 0].std(ddof=1):.3f} | "
                         + mean.split(" | ", 1)[1] + " |")
    return lines


def main(root: Path) -> None:
    head = "| recipe (encoder + world-model steps) | seed | steps | PE (m) | ACC3 (%) | 0–15° | 15–45° | 45–90° | 90–180° |"
    for prefix, kind, title in (("enc", "policy", "The encoder alone (`eval policy`)"), ("wm", "wm", "The world model (`eval wm`)")):
        for name, suffix in SETS:
            print(f"\n**{title}, {name}**:\n")
            print("\n".join([head, "|---" * (head.count("|") - 1) + "|", *_rows(root, kind, prefix, suffix)]))


def closed_loop(root: Path) -> None:
    """Each recipe's world models as the demo's `LWM planner + reflex` (correlation/closed_loop.sh's
    nav-ARM-sN rows), through the correlation study's table code, 1 100 steps as the base."""
    sys.path.insert(0, str(ROOT / "docs" / "results" / "tools"))
    from linked_tables import correlation_tables, linked

    recipes = tuple((name.split(" (")[0], folder) for name, folder in RECIPES  # the recipes with closed-loop rows
                    if any(_folder(root, folder).glob(f"nav-{ARM}-s[0-9]*")))
    runs = {f"nav-{name}-s{run.name.rsplit('-s', 1)[1]}": run
            for name, folder in recipes for run in sorted(_folder(root, folder).glob(f"nav-{ARM}-s[0-9]*"))}
    names = tuple(name for name, _ in recipes)
    # every recipe against the first, and each doubling against the recipe before it
    pairs = tuple((names[0], name) for name in names[1:]) + tuple(zip(names[1:], names[2:]))
    with linked(runs) as view:
        lines = correlation_tables(names)._nav_table(view, pairs)
    print("\n**Closed loop (`correlation/closed_loop.sh`): each world model as the demo's `LWM planner + reflex`, 200 episodes "
          "of held-out worlds 0-9, the benchmark's rules**:\n")
    print("\n".join(lines).replace("| arm |", "| recipe (encoder + world-model steps) |"))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs"))
    closed_loop(Path(sys.argv[1] if len(sys.argv) > 1 else "runs"))
