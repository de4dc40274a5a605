"""The correlation study's tables (README.md), from the run folders of run.sh: per arm and seed,
then each arm's mean ± standard deviation over its seeds, on the demo's test samples and on the
held-out worlds. Usage: python docs/results/correlation/table.py [runs/loc]"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ARMS = ("conv", "correlation", "correlation-soft")
SETS = (("demo test samples (training worlds)", ""), ("held-out worlds", "_heldout"))
#: acc_bound.py's output per sample set (the encoders' own ACC3: each sequence ranked by its closest step to the estimate)
ACC_FILES = {"": "acc_bound_data.json", "_heldout": "acc_bound_heldout.json"}


def _row(metrics: dict, prior: float | None) -> list[float]:
    bins = [b["pe"] for b in metrics["by_goal_bearing"]]
    return [metrics["pe"], metrics["pe"] / prior if prior else float("nan"), 100 * metrics.get("acc3", float("nan")), *bins]


#: the format of each column of _row: PE, PE / prior, ACC3, then PE by bearing
FORMATS = ("{:.3f}", "{:.2f}", "{:.1f}")


def _cells(values, first: int = 0) -> str:
    """``values`` as table cells, the first of them being _row's column ``first``."""
    return " | ".join("—" if np.isnan(v) else FORMATS[i].format(v) if i < len(FORMATS) else f"{v:.3f}"
                      for i, v in enumerate(values, start=first))


def _encoder_acc3(root: Path, suffix: str) -> dict[str, float]:
    file = root / ACC_FILES[suffix]
    if not file.is_file():
        return {}
    rows = json.loads(file.read_text())["rows"]
    return {Path(r["localiser"].rsplit(" ", 1)[1]).name: r["acc3"] for r in rows if r["localiser"].startswith("pose estimate of ")}


def _table(root: Path, prefix: str, kind: str, suffix: str, priors: dict[str, float]) -> list[str]:
    acc3 = _encoder_acc3(root, suffix) if kind == "policy" else {}
    head = "| arm | seed | PE (m) | PE / prior | ACC3 (%) | 0–15° | 15–45° | 45–90° | 90–180° | steps | train s |"
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
    for arm in ARMS:
        got = []
        for run in sorted(root.glob(f"{prefix}-{arm}-s[0-9]*")):  # not correlation-soft for correlation
            file = run / f"eval_{kind}{suffix}.json"
            if not file.is_file():
                continue
            metrics = json.loads(file.read_text())["metrics"]
            if run.name in acc3:
                metrics = {**metrics, "acc3": acc3[run.name]}
            prior = metrics.get("pe_prior") or priors.get(suffix)
            summary = json.loads((run / "summary.json").read_text())
            values = _row(metrics, prior)
            got.append(values)
            lines.append(f"| {arm} | {run.name.rsplit('-s', 1)[1]} | {_cells(values)} | {summary['steps']} | {summary['seconds']:.0f} |")
        if got:
            a = np.array(got)
            sd = a[:, 0].std(ddof=1) if len(got) > 1 else 0.0
            lines.append(f"| **{arm}, mean of {len(got)}** | | **{a[:, 0].mean():.3f}** ± {sd:.3f} | {_cells(a[:, 1:].mean(axis=0), 1)} | | |")
    return lines


def main(root: Path) -> None:
    priors = {}  # eval policy has no prior: take the world models' on the same sample lists
    for _, suffix in SETS:
        for run in sorted(root.glob("wm-*")):
            file = run / f"eval_wm{suffix}.json"
            if file.is_file():
                priors[suffix] = json.loads(file.read_text())["metrics"]["pe_prior"]
                break
    for prefix, kind, title in (("enc", "policy", "The encoder alone (`eval policy`: the straight line to its goal-pose estimate)"),
                                ("wm", "wm", "The world model on it (`eval wm`: the plan's PE)")):
        for name, suffix in SETS:
            print(f"\n**{title}, {name}**" + (f" (prior PE {priors[suffix]:.3f} m)" if suffix in priors else "") + ":\n")
            print("\n".join(_table(root, prefix, kind, suffix, priors)))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/loc"))
