"""The long-recipe study's figure (scaling.png): plan PE against the encoder's pose-pretraining
steps, the encoder alone and the world model on it (1 300 steps), on the demo's test samples
and on held-out worlds, each seed a dot and the seeds' mean a line; the prior and issue #37's
target (0.5x the prior, held-out) for scale.
Usage: python docs/results/long-recipe/plot.py [runs] [out.png]  (the same folders as table.py;
docs/results/long-recipe/records for the committed copies)"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table import ARM, RECIPES, _folder  # noqa: E402

from lwmnav.io import atomic_path  # noqa: E402


def _points(root: Path, prefix: str, kind: str, suffix: str) -> dict[int, list[float]]:
    """encoder steps → each seed's PE, for the recipes with 1 300 world-model steps."""
    got: dict[int, list[float]] = {}
    for recipe, folder in RECIPES:
        if not recipe.split(" (")[0].endswith("+ 1 300"):
            continue
        steps = int(recipe.split(" + ")[0].replace(" ", ""))
        for run in sorted(_folder(root, folder).glob(f"{prefix}-{ARM}-s[0-9]*")):
            file = run / f"eval_{kind}{suffix}.json"
            if file.is_file():
                got.setdefault(steps, []).append(json.loads(file.read_text())["metrics"]["pe"])
    return got


def _prior(root: Path, suffix: str) -> float:
    for _, folder in RECIPES:
        for file in sorted(_folder(root, folder).glob(f"wm-{ARM}-s[0-9]*/eval_wm{suffix}.json")):
            return json.loads(file.read_text())["metrics"]["pe_prior"]
    raise FileNotFoundError(f"{root}: no wm-{ARM}-sN/eval_wm{suffix}.json under the recipes' folders")


def main(root: Path, out: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, (title, suffix) in zip(axes, (("demo test samples (training worlds)", ""), ("held-out worlds", "_heldout"))):
        for (prefix, kind, label), color in zip((("enc", "policy", "encoder alone"), ("wm", "wm", "world model")), ("tab:blue", "tab:red")):
            points = _points(root, prefix, kind, suffix)
            xs = sorted(points)
            for x in xs:
                ax.scatter([x] * len(points[x]), points[x], color=color, s=14, alpha=0.6)
            ax.plot(xs, [np.mean(points[x]) for x in xs], color=color, marker="o", label=f"{label} (mean of the seeds)")
            for x in xs:
                ax.annotate(f"{np.mean(points[x]):.3f} ({len(points[x])})", (x, np.mean(points[x])), textcoords="offset points",
                            xytext=(4, 6), fontsize=7, color=color)
        prior = _prior(root, suffix)
        ax.axhline(prior, color="gray", linestyle=":", label=f"prior {prior:.3f} m")
        if suffix:
            ax.axhline(0.5 * prior, color="black", linestyle="--", label=f"target 0.5x prior ({0.5 * prior:.3f} m)")
        ax.set_xscale("log")
        ax.set_xlim(min(xs) / 1.2, max(xs) * 1.6)  # room for the last point's label
        ax.set_xticks(xs, [f"{x:,}".replace(",", " ") for x in xs])
        ax.minorticks_off()
        ax.set_xlabel("encoder pose-pretraining steps (world model: 1 300 steps on it)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("plan / pose PE (m), 16-step goals")
    axes[1].legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs"),
         Path(sys.argv[2] if len(sys.argv) > 2 else Path(__file__).resolve().parent / "scaling.png"))
