"""The paper's figures, drawn from saved checkpoints and results (matplotlib, Agg).

Each ``plot_*`` function writes one PNG and returns its path; the numbers it draws come from
a function beside it that a test can check (``compatibility_grid``, ``score_candidates``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lwmnav.io import atomic_path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return path


# ---------------------------------------------------------------------------------------
# Compatibility surface


@dataclass
class CompatibilityGrid:
    xs: np.ndarray  # [n] metres ahead
    ys: np.ndarray  # [n] metres to the left
    scores: np.ndarray  # [n(y), n(x)] compatibility of the sequence ending at (x, y)
    peak: tuple[float, float]  # (x, y) of the best-scored grid point


def straight_sequences(ends: np.ndarray, horizon: int) -> np.ndarray:
    """Sequences [P, H, 3] that drive straight to each end point [P, 2], heading along the way."""
    frac = np.arange(1, horizon + 1, dtype=np.float64)[None, :, None] / horizon
    xy = frac * ends[:, None, :]
    yaw = np.broadcast_to(np.arctan2(ends[:, 1], ends[:, 0])[:, None, None], (len(ends), horizon, 1))
    return np.concatenate([xy, yaw], axis=-1)


def compatibility_grid(model, obs: torch.Tensor, goal: torch.Tensor, horizon: int, extent: float = 3.5, points: int = 29) -> CompatibilityGrid:
    """The world model's compatibility C at the last step of a straight sequence to every point
    of a grid of end positions (x ∈ [−0.5, extent], y ∈ [−extent, extent], robot frame)."""
    xs = np.linspace(-0.5, extent, points)
    ys = np.linspace(-extent, extent, points)
    gx, gy = np.meshgrid(xs, ys)
    ends = np.stack([gx.ravel(), gy.ravel()], axis=1)
    seqs = torch.from_numpy(straight_sequences(ends, horizon)).float()
    scores = model.score(obs, goal, seqs)[:, -1].float().numpy().reshape(points, points)
    iy, ix = np.unravel_index(int(np.argmax(scores)), scores.shape)
    return CompatibilityGrid(xs, ys, scores, (float(xs[ix]), float(ys[iy])))


def plot_compatibility_surface(grid: CompatibilityGrid, obs_image: np.ndarray, goal_image: np.ndarray, true_goal: np.ndarray,
                               path: Path, title: str = "") -> Path:
    plt = _pyplot()
    fig = plt.figure(figsize=(15, 3.8))
    ax = fig.add_subplot(1, 4, 1)
    ax.imshow(obs_image)
    ax.set_title("observation")
    ax.axis("off")
    ax = fig.add_subplot(1, 4, 2)
    ax.imshow(goal_image)
    ax.set_title("goal")
    ax.axis("off")
    ax = fig.add_subplot(1, 4, 3)
    # Robot frame drawn the usual way for a top-down map: x forward = up, y left = left.
    im = ax.imshow(grid.scores.T[::-1, ::-1], extent=(grid.ys[-1], grid.ys[0], grid.xs[0], grid.xs[-1]), aspect="equal", cmap="viridis")
    ax.plot(true_goal[1], true_goal[0], "r*", ms=14, label="true goal")
    ax.plot(grid.peak[1], grid.peak[0], "wx", ms=10, mew=2, label="peak of C")
    ax.plot(0, 0, "k^", ms=8, label="robot")
    ax.set_xlim(grid.ys[-1], grid.ys[0])
    ax.set_xlabel("y (m, left)")
    ax.set_ylabel("x (m, ahead)")
    ax.legend(loc="lower right", fontsize=7)
    fig.colorbar(im, ax=ax, fraction=0.046, label="compatibility C")
    ax = fig.add_subplot(1, 4, 4, projection="3d")
    gx, gy = np.meshgrid(grid.xs, grid.ys)
    ax.plot_surface(gy, gx, grid.scores, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel("y (m)")
    ax.set_ylabel("x (m)")
    ax.set_zlabel("C")
    ax.invert_xaxis()
    fig.suptitle(title or "compatibility surface: C at the end of a straight sequence to each (x, y)")
    return _save(fig, path)


# ---------------------------------------------------------------------------------------
# Candidate set and action tokens


def plot_candidates(candidates: np.ndarray, token_centres: np.ndarray | None, path: Path) -> Path:
    """The k-means candidate sequences [M, H, 3] in the robot frame, and the increment tokens [K, 2]."""
    plt = _pyplot()
    cols = 2 if token_centres is not None else 1
    fig, axes = plt.subplots(1, cols, figsize=(5.5 * cols, 5), squeeze=False)
    ax = axes[0, 0]
    colours = plt.cm.hsv(np.linspace(0, 1, len(candidates), endpoint=False))
    for seq, c in zip(candidates, colours):
        ax.plot(np.r_[0, seq[:, 1]], np.r_[0, seq[:, 0]], "-", color=c, lw=1)
        ax.plot(seq[-1, 1], seq[-1, 0], "o", color=c, ms=3)
    ax.plot(0, 0, "k^", ms=9)
    ax.invert_xaxis()
    ax.set_aspect("equal")
    ax.set_xlabel("y (m, left)")
    ax.set_ylabel("x (m, ahead)")
    ax.set_title(f"{len(candidates)} k-means candidate sequences (H = {candidates.shape[1]})")
    if token_centres is not None:
        ax = axes[0, 1]
        ax.scatter(token_centres[:, 1], token_centres[:, 0], c=np.arange(len(token_centres)), cmap="hsv", s=18)
        ax.plot(0, 0, "k^", ms=9)
        ax.invert_xaxis()
        ax.set_aspect("equal")
        ax.set_xlabel("Δy (m)")
        ax.set_ylabel("Δx (m)")
        ax.set_title(f"{len(token_centres)} increment tokens (one step Δw)")
    return _save(fig, path)


# ---------------------------------------------------------------------------------------
# Plans


@dataclass
class PlanPanel:
    obs_image: np.ndarray
    goal_image: np.ndarray
    scores: np.ndarray  # [M, H]
    true_path: np.ndarray  # [K, 3] ground-truth waypoints up to the goal
    true_goal: np.ndarray  # [3]


def plot_plans(panels: list[PlanPanel], candidates: np.ndarray, path: Path, title: str = "") -> Path:
    """Per sample: observation, goal, every candidate coloured by its best score, the plan and the true path."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(panels), 3, figsize=(11, 3.6 * len(panels)), squeeze=False,
                             gridspec_kw={"width_ratios": [1, 1, 1.6]})
    for row, p in zip(axes, panels):
        row[0].imshow(p.obs_image)
        row[0].set_title("observation")
        row[1].imshow(p.goal_image)
        row[1].set_title("goal")
        for a in row[:2]:
            a.axis("off")
        ax = row[2]
        best = p.scores.max(axis=1)
        order = np.argsort(best)  # best drawn last, on top
        norm = plt.Normalize(best.min(), best.max())
        for i in order:
            ax.plot(np.r_[0, candidates[i, :, 1]], np.r_[0, candidates[i, :, 0]], color=plt.cm.viridis(norm(best[i])), lw=0.8, alpha=0.8)
        i, j = np.unravel_index(int(np.argmax(p.scores)), p.scores.shape)
        ax.plot(np.r_[0, candidates[i, : j + 1, 1]], np.r_[0, candidates[i, : j + 1, 0]], color="red", lw=2.5, label=f"plan (i={i}, j={j + 1})")
        ax.plot(np.r_[0, p.true_path[:, 1]], np.r_[0, p.true_path[:, 0]], "k--", lw=1.8, label="true path")
        ax.plot(p.true_goal[1], p.true_goal[0], "r*", ms=13, label="true goal")
        ax.plot(0, 0, "k^", ms=8)
        ax.invert_xaxis()
        ax.set_aspect("equal")
        ax.set_xlabel("y (m, left)")
        ax.set_ylabel("x (m, ahead)")
        ax.legend(fontsize=7, loc="lower right")
        plt.colorbar(plt.cm.ScalarMappable(norm=norm, cmap="viridis"), ax=ax, fraction=0.046, label="max_j C_ij")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


# ---------------------------------------------------------------------------------------
# Training curves


def smooth(values: np.ndarray, window: int = 5) -> np.ndarray:
    """Trailing mean over up to ``window`` logged values (single batches are noisy)."""
    cumsum = np.cumsum(np.concatenate([[0.0], values]))
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(0, idx - window)
    return (cumsum[idx] - cumsum[lo]) / (idx - lo)


def plot_curves(curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]], path: Path) -> Path:
    """``curves``: run name → TensorBoard tag → (steps, values); one panel per tag."""
    plt = _pyplot()
    tags = sorted({t for c in curves.values() for t in c}, key=lambda t: (not t.startswith("train/loss"), t))
    cols = min(3, len(tags))
    rows = (len(tags) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.3 * rows), squeeze=False)
    for ax, tag in zip(axes.ravel(), tags):
        for name, c in curves.items():
            if tag in c:
                steps, values = c[tag]
                ax.plot(steps, smooth(values) if tag.startswith("train/") else values, label=name, lw=1.2)
        ax.set_title(tag)
        ax.set_xlabel("step")
        if tag.endswith("loss") and all((c[tag][1] > 0).all() for c in curves.values() if tag in c):
            ax.set_yscale("log")  # a GRPO objective can be negative: linear then
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(tags):]:
        ax.axis("off")
    fig.tight_layout()
    return _save(fig, path)
