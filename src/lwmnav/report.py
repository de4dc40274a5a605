"""Figures and tables from saved results (never by re-training).

So far: GRPO runs compared (the paper's Fig. 4): policy PE before and after GRPO for each
initial policy, and the reward, KL and true-PE curves that show whether the reward rose
honestly. The inputs are each run's TensorBoard logs, ``eval_history.json`` and
``eval_policy.json`` files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lwmnav.config import ConfigError, field
from lwmnav.io import atomic_path, atomic_write_json, atomic_write_text

DEG = 180 / np.pi


def tensorboard_scalars(run_dir: str | Path, tags: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(steps, values) of each tag found in ``RUN/tb``; tags not logged are left out."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb = Path(run_dir) / "tb"
    if not tb.is_dir():
        raise FileNotFoundError(f"{tb}: no TensorBoard logs")
    acc = EventAccumulator(str(tb), size_guidance={"scalars": 0})
    acc.Reload()
    have = set(acc.Tags().get("scalars", []))
    out = {}
    for tag in tags:
        if tag in have:
            events = acc.Scalars(tag)
            steps = np.array([e.step for e in events])
            values = np.array([e.value for e in events])
            # A resumed run logs its steps again: keep the latest value per step.
            _, last = np.unique(steps[::-1], return_index=True)
            keep = len(steps) - 1 - last
            out[tag] = (steps[keep], values[keep])
    return out


def grpo_comparison(runs: dict[str, tuple[str, str]], out_dir: str | Path) -> dict:
    """``runs``: name → (initial policy run, GRPO run), both evaluated with ``eval policy``.

    Writes ``grpo.png`` (PE before/after per initialisation; reward, KL and true PE over
    the steps), ``grpo.md`` and ``grpo.json`` into ``out_dir``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    rows, curves = {}, {}
    for name, (initial, grpo) in runs.items():
        before = _eval_metrics(initial)
        after = _eval_metrics(grpo)
        rows[name] = {"initial": str(initial), "grpo": str(grpo), "pe_before": before["pe"], "pe_after": after["pe"],
                      "oe_before": before["oe"], "oe_after": after["oe"],
                      "pe_change": (after["pe"] - before["pe"]) / before["pe"]}
        scalars = tensorboard_scalars(grpo, ["train/reward", "train/kl"])
        history_path = Path(grpo) / "eval_history.json"
        history = json.loads(history_path.read_text()) if history_path.is_file() else []
        curves[name] = {"scalars": scalars, "history": history}

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    names = list(rows)
    x = np.arange(len(names))
    axes[0].bar(x - 0.2, [rows[n]["pe_before"] for n in names], 0.4, label="before GRPO")
    axes[0].bar(x + 0.2, [rows[n]["pe_after"] for n in names], 0.4, label="after GRPO")
    axes[0].set_xticks(x, names, rotation=15)
    axes[0].set_ylabel("policy PE on the test samples (m)")
    axes[0].legend()
    for name, c in curves.items():
        for ax, tag in ((axes[1], "train/reward"), (axes[2], "train/kl")):
            if tag in c["scalars"]:
                steps, values = c["scalars"][tag]
                ax.plot(steps, _smooth(values), label=name)
        if c["history"]:
            axes[3].plot([h["step"] for h in c["history"]], [h["true_pe"] for h in c["history"]], marker="o", label=name)
    axes[1].set_title("world-model reward\n(batch mean; trailing mean of 5 logs)", fontsize=10)
    axes[2].set_title("KL to the initial policy\n(k3; trailing mean of 5 logs)", fontsize=10)
    axes[3].set_title("true PE on test samples\n(evaluation only)", fontsize=10)
    for ax in axes[1:]:
        ax.set_xlabel("GRPO step")
        ax.legend(fontsize=8)
    fig.tight_layout()
    png = out / "grpo.png"
    png.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)

    lines = ["| initial policy (labels from) | PE before (m) | PE after (m) | change | OE before (°) | OE after (°) |", "|---|---|---|---|---|---|"]
    for n, r in rows.items():
        lines.append(f"| {n} | {r['pe_before']:.3f} | {r['pe_after']:.3f} | {100 * r['pe_change']:+.1f} % | "
                     f"{r['oe_before'] * DEG:.1f} | {r['oe_after'] * DEG:.1f} |")
    table = "\n".join(lines)
    atomic_write_text(out / "grpo.md", table + "\n\n![GRPO](grpo.png)\n")
    atomic_write_json(out / "grpo.json", rows)
    return {"rows": rows, "table": table, "figure": str(png)}


def _eval_metrics(run_dir: str | Path) -> dict:
    path = Path(run_dir) / "eval_policy.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: evaluate the policy first (`lwmnav eval policy --checkpoint {run_dir} ...`)")
    return json.loads(path.read_text())["metrics"]


def _smooth(values: np.ndarray, window: int = 5) -> np.ndarray:
    """Trailing mean over up to ``window`` logged values (single batches are noisy)."""
    cumsum = np.cumsum(np.concatenate([[0.0], values]))
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(0, idx - window)
    return (cumsum[idx] - cumsum[lo]) / (idx - lo)


# ---------------------------------------------------------------------------------------
# Command-line entry

@dataclass
class GRPOReportConfig:
    """`lwmnav report grpo`: PE before/after GRPO per initial policy, and the training curves."""

    runs: list[str] = field(default_factory=list, help="NAME=INITIAL_RUN:GRPO_RUN per initial policy (both evaluated with `eval policy`)")
    out: str = field("", help="output folder (grpo.png, grpo.md, grpo.json)")

    def __post_init__(self) -> None:
        if not self.runs or not self.out:
            raise ConfigError("`runs` and `out` must both be given")
        for spec in self.runs:
            if "=" not in spec or ":" not in spec.split("=", 1)[1]:
                raise ConfigError(f"`runs` entries must read NAME=INITIAL_RUN:GRPO_RUN. Got {spec!r}")

    def parsed(self) -> dict[str, tuple[str, str]]:
        pairs = {}
        for spec in self.runs:
            name, rest = spec.split("=", 1)
            initial, grpo = rest.split(":", 1)
            pairs[name] = (initial, grpo)
        return pairs
