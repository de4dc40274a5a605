"""The fusion pilot's table (README.md): eval wm of each run folder of run.sh, per arm and seed,
and each arm's mean over its seeds. Usage: python docs/results/fusion-pilot/table.py [runs/fusion-pilot]"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ARMS = ("early_fusion", "cross_view")


def main(root: Path) -> None:
    rows = []
    for arm in ARMS:
        got = []
        for run in sorted(root.glob(f"{arm}-s*")):
            file = run / "eval_wm.json"
            if not file.is_file():
                continue
            m = json.loads(file.read_text())["metrics"]
            summary = json.loads((run / "summary.json").read_text())
            near, far = m["by_goal_bearing"][0]["pe"], m["by_goal_bearing"][-1]["pe"]
            got.append((m["pe"], m["pe_prior"], m["acc3"], near, far, summary["steps"], summary["seconds"]))
            rows.append(f"| {arm} | {run.name.rsplit('-s', 1)[1]} | {m['pe']:.3f} | {m['pe'] / m['pe_prior']:.2f} | "
                        f"{100 * m['acc3']:.1f} | {near:.3f} | {far:.3f} | {summary['steps']} | {summary['seconds']:.0f} |")
        if len(got) > 1:  # one seed's row is its own mean
            a = np.array(got)
            rows.append(f"| **{arm}, mean of {len(got)}** | | **{a[:, 0].mean():.3f}** ± {a[:, 0].std(ddof=1):.3f} | "
                        f"{(a[:, 0] / a[:, 1]).mean():.2f} | {100 * a[:, 2].mean():.1f} | {a[:, 3].mean():.3f} | {a[:, 4].mean():.3f} | | |")
    print("| arm | seed | PE (m) | PE / prior | ACC3 (%) | PE, goal 0–15° (m) | PE, goal 90–180° (m) | steps | train s |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/fusion-pilot"))
