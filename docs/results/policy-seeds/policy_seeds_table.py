"""The LWM policy's run-to-run spread (policy_seeds.sh): one row per (labels, seed), SR with
the reflex on the standard episodes (seeds 0 + 1) and worlds 10-49, with the goal in sight in
brackets, and the offline PE; then what each demo's labels choose. Writes the table's numbers, each run's metrics, by-sight rows,
failure taxonomy and wall time, to policy-seeds.json beside this script (the records stay in the run
folders) and prints the Markdown table.

    python docs/results/policy-seeds/policy_seeds_table.py [runs/policy-seeds]
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import numpy as np

from lwmnav.eval.benchmark import nav_json_file, read_nav_json

HERE = Path(__file__).parent
LABELS = {"m16": "M = 16 demo's labels (`runs/demo`)", "m4": "M = 4 demo's labels (`runs/demo-m4`)"}


def pooled(runs: list[dict], cls: str) -> tuple[float, int]:
    """SR over the episodes of several nav.json files pooled, and how many."""
    n = sum(r["by_sight"][cls]["episodes"] for r in runs)
    return sum(r["by_sight"][cls]["sr"] * r["by_sight"][cls]["episodes"] for r in runs) / n, n


def label_statistics(demo: str) -> dict:
    """What a demo's pseudo-labels choose: the mean endpoint distance and |bearing| of the
    chosen candidate prefixes, the share on the 5 most chosen candidates, and the same
    distance and bearing of the pairs' true relative poses (read for evaluation only)."""
    from safetensors.numpy import load_file

    from lwmnav.data.dataset import NavDataset, goal_pose_in_robot_frame
    from lwmnav.runs import RunDir

    labels = load_file(f"{demo}/labels/labels_train_b.safetensors")
    candidates = RunDir(f"{demo}/wm").candidates().sequences
    i, j = labels["choices"][:, 0], labels["choices"][:, 1]
    chosen = candidates[i, j, :2]
    trajs = NavDataset(f"{demo}/data").poses_for_evaluation("train_b")
    true = np.array([goal_pose_in_robot_frame(trajs[int(ti)], int(t), int(g))[:2] for ti, t, g in labels["pairs"]])
    counts = np.sort(np.bincount(i, minlength=len(candidates)))[::-1]

    def geometry(xy):
        return float(np.hypot(*xy.T).mean()), float(np.abs(np.degrees(np.arctan2(xy[:, 1], xy[:, 0]))).mean())

    (dist, bearing), (true_dist, true_bearing) = geometry(chosen), geometry(true)
    return {"labels": len(i), "mean_endpoint_m": dist, "mean_abs_bearing_deg": bearing, "top5_share": float(counts[:5].sum() / len(i)),
            "true_mean_endpoint_m": true_dist, "true_mean_abs_bearing_deg": true_bearing}


def main(root: Path) -> None:
    rows, out = [], {}
    for folder in sorted(root.glob("*-s[0-9]")):
        tag, seed = folder.name.rsplit("-s", 1)
        if not all(nav_json_file(folder / part) is not None for part in ("seed0", "seed1", "worlds10-49")):
            print(f"{folder}: not finished, left out", file=sys.stderr)
            continue
        navs = {}
        for part in ("seed0", "seed1", "worlds10-49"):
            d = read_nav_json(folder / part)
            name = d["navigators"][0]
            navs[part] = {"by_sight": d["by_sight"][name], "failures": d["failures"][name], "metrics": d["metrics"][name],
                          "seconds": d["seconds"]}
        pe = json.loads((folder / "eval_policy.json").read_text())["metrics"]["pe"]
        train = folder / "policy" / "summary.json"
        seconds = json.loads(train.read_text())["seconds"] if train.is_file() else None  # seed 0: the demo's own
        std, std_in = pooled([navs["seed0"], navs["seed1"]], "all"), pooled([navs["seed0"], navs["seed1"]], "in_sight")
        w, w_in = pooled([navs["worlds10-49"]], "all"), pooled([navs["worlds10-49"]], "in_sight")
        out[folder.name] = {"labels": tag, "train_seed": int(seed), "pe": pe, "train_seconds": seconds, "nav": navs,
                            "standard_sr": std[0], "standard_in_sight_sr": std_in[0], "worlds10_49_sr": w[0],
                            "worlds10_49_in_sight_sr": w_in[0]}
        rows.append((tag, int(seed), std, std_in, w, w_in, pe, seconds))
    demos = {"m16": "runs/demo", "m4": "runs/demo-m4"}
    out["labels"] = {tag: label_statistics(demo) for tag, demo in demos.items() if Path(demo, "labels").is_dir()}
    (HERE / "policy-seeds.json").write_text(json.dumps(out, indent=1) + "\n")
    print("| labels | train.seed | standard 200: SR (in sight) | worlds 10–49: SR (in sight) | PE (m) | training |")
    print("|---|---|---|---|---|---|")
    for tag, seed, std, std_in, w, w_in, pe, seconds in rows:
        when = "the demo's" if seconds is None else f"{seconds:.0f} s"
        print(f"| {LABELS[tag]} | {seed} | {100 * std[0]:.1f} % ({100 * std_in[0]:.1f} %) | {100 * w[0]:.1f} % ({100 * w_in[0]:.1f} %) | {pe:.3f} | {when} |")
    for tag in LABELS:
        mine = [r for r in rows if r[0] == tag]
        if mine:
            s = [100 * r[2][0] for r in mine]
            w = [100 * r[4][0] for r in mine]
            print(f"| {LABELS[tag]}: mean (spread) of {len(mine)} | | {statistics.mean(s):.1f} % ({min(s):.1f}–{max(s):.1f}) "
                  f"| {statistics.mean(w):.1f} % ({min(w):.1f}–{max(w):.1f}) | | |")


    print()
    print("| labels | mean endpoint (m) | mean abs. bearing (°) | on the 5 most chosen candidates |")
    print("|---|---|---|---|")
    for tag, st in out["labels"].items():
        print(f"| {LABELS[tag]} | {st['mean_endpoint_m']:.2f} | {st['mean_abs_bearing_deg']:.1f} | {100 * st['top5_share']:.0f} % |")
    st = next(iter(out["labels"].values()), None)
    if st:
        print(f"| the pairs' true relative poses | {st['true_mean_endpoint_m']:.2f} | {st['true_mean_abs_bearing_deg']:.1f} | |")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/policy-seeds"))
