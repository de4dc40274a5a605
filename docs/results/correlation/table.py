"""The correlation study's tables (README.md), from the run folders of run.sh: per arm and seed,
then each arm's mean ± standard deviation over its seeds, on the demo's test samples and on the
held-out worlds. Usage: python docs/results/correlation/table.py [runs/loc]"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from lwmnav.eval.nav_metrics import paired_interval, row_successes

ARMS = ("conv", "correlation", "correlation-soft", "correlation-soft-reverse")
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
        if len(got) > 1:  # one seed's row is its own mean
            a = np.array(got)
            lines.append(f"| **{arm}, mean of {len(got)}** | | **{a[:, 0].mean():.3f}** ± {a[:, 0].std(ddof=1):.3f} | "
                         f"{_cells(a[:, 1:].mean(axis=0), 1)} | | |")
    return lines


#: the closed-loop table's columns: (nav metric, header, scale, format)
NAV_COLUMNS = (("sr", "SR (%)", 100, "{:.1f}"), ("spl", "SPL", 1, "{:.3f}"), ("stop_precision", "STOP precision (%)", 100, "{:.0f}"),
               ("early_stop_rate", "early STOPs (%)", 100, "{:.0f}"), ("arrived_no_stop_rate", "arrived, no STOP (%)", 100, "{:.0f}"),
               ("contact_step_fraction", "steps in contact (%)", 100, "{:.0f}"), ("final_distance_m", "final dist. (m)", 1, "{:.2f}"))


def _nav_table(root: Path, pairs: tuple[tuple[str, str], ...] | None = None) -> list[str]:
    """closed_loop.sh's rows (``nav-ARM-sSEED``, nav.json or the records' nav.json.gz): per run, then each arm's mean,
    then the paired comparisons ``pairs`` ((base, arm) each; default: every arm against ``ARMS[0]``)."""
    from lwmnav.eval.benchmark import nav_json_file, read_nav_json

    head = "| arm | seed | episodes | " + " | ".join(h for _, h, _, _ in NAV_COLUMNS) + " |"
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
    successes = {}  # arm -> [seeds, episodes] 0/1, for the paired comparison below the table
    for arm in ARMS:
        got, per_seed = [], []
        for run in sorted(root.glob(f"nav-{arm}-s[0-9]*")):
            if nav_json_file(run) is None:
                continue
            nav = read_nav_json(run)
            metrics, won = row_successes(nav, next(iter(nav["metrics"])))  # one row per run
            per_seed.append(won)
            values = [scale * metrics[key] if metrics[key] is not None else float("nan") for key, _, scale, _ in NAV_COLUMNS]
            got.append(values)
            cells = " | ".join("—" if np.isnan(v) else fmt.format(v) for v, (_, _, _, fmt) in zip(values, NAV_COLUMNS))
            lines.append(f"| {arm} | {run.name.rsplit('-s', 1)[1]} | {metrics['episodes']} | {cells} |")
        if got:
            successes[arm] = np.array(per_seed)
        if len(got) > 1:  # one seed's row is its own mean
            a = np.array(got)
            rest = " | ".join(fmt.format(v) for v, (_, _, _, fmt) in zip(np.nanmean(a[:, 1:], axis=0), NAV_COLUMNS[1:]))
            lines.append(f"| **{arm}, mean of {len(got)}** | | | **{a[:, 0].mean():.1f}** ± {a[:, 0].std(ddof=1):.1f} | {rest} |")
    for base_arm, arm in pairs if pairs is not None else tuple((ARMS[0], arm) for arm in ARMS[1:]):
        base, got = successes.get(base_arm), successes.get(arm)
        if base is None or got is None or got.shape[1] != base.shape[1]:
            continue
        # every run drove the same episodes: the gain per episode (mean over seeds), resampled
        # over episodes, says how far the episode set alone could move it
        gain = got.mean(axis=0) - base.mean(axis=0)
        mean, lo, hi = paired_interval(gain)
        lines.append(f"\n{arm} against {base_arm}, the same {len(gain)} episodes, {len(got)} and {len(base)} seeds: "
                     f"SR {mean:+.1f} points (95 % bootstrap interval over the episodes {lo:+.1f} to {hi:+.1f}); "
                     f"episodes it solves more often {int((gain > 0).sum())}, less often {int((gain < 0).sum())}.")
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
    nav = _nav_table(root)
    if len(nav) > 2:
        print("\n**Closed loop (`closed_loop.sh`): each world model as the demo's `LWM planner + reflex`, "
              "200 episodes of held-out worlds 0-9, the benchmark's rules**:\n")
        print("\n".join(nav))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/loc"))
