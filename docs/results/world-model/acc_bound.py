"""How precisely must a model locate the goal to reach a given ACC3/ACC5? (docs/results/world-model/README.md)

ACC3/ACC5 (design.md §3) ask whether the ground-truth sequence passes closer to the goal than 2 (4)
sequences from other trajectories. Exploration paths are smooth, so a distractor that drives
straight on often passes within a few decimetres of a goal 1–3 m ahead. This scores, on the
standard test samples of a dataset, an idealised model that knows the goal's position up to
Gaussian noise of σ metres per axis and ranks each sequence by its closest step to that
estimate, the way a compatibility max over steps does. With ``--pose-run`` it also scores a
relative-pose pretraining run's own goal estimate the same way.

    python docs/results/world-model/acc_bound.py --dataset runs/demo/data --pose-run runs/exp/m30/enc

Prints a Markdown table; ``--out`` writes it as JSON as well.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from lwmnav.data.dataset import NavDataset, eval_samples_path, goal_pose_in_robot_frame, read_eval_samples
from lwmnav.data.loader import ImageConfig, load_image, to_tensor
from lwmnav.eval.wm_metrics import acc_sequences
from lwmnav.io import atomic_write_json


def sequence_sets(dataset: NavDataset, samples, horizon: int):
    """Per sample: the ground truth's and its 4 distractors' (waypoints, mask), and the goal poses."""
    trajs = dataset.poses_for_evaluation("test")
    sets = [list(zip(*acc_sequences(trajs, s, horizon))) for s in samples]
    goals = [goal_pose_in_robot_frame(trajs.by_name(s.traj), s.t, s.goal) for s in samples]
    return sets, np.asarray(goals)


def accuracies(sets, estimates: np.ndarray) -> tuple[float, float]:
    """ACC3, ACC5 when every sequence is ranked by its closest valid step to the estimated goal."""
    acc3 = acc5 = 0
    for seqs, est in zip(sets, estimates):
        closest = [np.min(np.where(m, np.linalg.norm(w[:, :2] - est[:2], axis=1), np.inf)) for w, m in seqs]
        acc3 += closest[0] < min(closest[1:3])
        acc5 += closest[0] < min(closest[1:5])
    return acc3 / len(sets), acc5 / len(sets)


def pose_run_estimates(run: str, dataset: NavDataset, samples) -> np.ndarray:
    from lwmnav.models.registry import load_pose_pretrainer

    model = load_pose_pretrainer(run)
    trajs = dataset.poses_for_evaluation("test")
    image = ImageConfig(size=(model.image_size, model.image_size))
    out = []
    with torch.no_grad():
        for lo in range(0, len(samples), 64):
            batch = samples[lo : lo + 64]
            obs = torch.stack([to_tensor(load_image(trajs.by_name(s.traj).image_path(s.t), image), image) for s in batch])
            goal = torch.stack([to_tensor(load_image(trajs.by_name(s.traj).image_path(s.goal), image), image) for s in batch])
            out.append(model(obs, goal)[:, :2].numpy())
    return np.concatenate(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--samples", default="", help="sample list (default: DATASET/eval_samples_test_h16.json, the one eval wm writes)")
    parser.add_argument("--sigmas", default="0,0.05,0.1,0.2,0.3,0.45,0.6")
    parser.add_argument("--draws", type=int, default=5, help="noise draws averaged per σ")
    parser.add_argument("--pose-run", action="append", default=[], help="relative-pose pretraining run(s) to score as well")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="")
    args = parser.parse_args()

    dataset = NavDataset(args.dataset)
    samples_path = Path(args.samples) if args.samples else eval_samples_path(Path(args.dataset), "test", 16)
    samples, meta = read_eval_samples(samples_path)
    sets, goals = sequence_sets(dataset, samples, int(meta.get("horizon", 16)))
    rng = np.random.default_rng(args.seed)
    rows = []
    for sigma in (float(s) for s in args.sigmas.split(",")):
        draws = [accuracies(sets, goals[:, :2] + rng.normal(0.0, sigma, (len(goals), 2))) for _ in range(args.draws if sigma else 1)]
        errors = np.linalg.norm(rng.normal(0.0, sigma, (100_000, 2)), axis=1) if sigma else np.zeros(1)
        rows.append({"localiser": f"true goal + N(0, {sigma:g}² m²) per axis", "sigma_m": sigma, "mean_error_m": float(errors.mean()),
                     "median_error_m": float(np.median(errors)), "acc3": float(np.mean([d[0] for d in draws])), "acc5": float(np.mean([d[1] for d in draws]))})
    for run in args.pose_run:
        est = pose_run_estimates(run, dataset, samples)
        err = np.linalg.norm(est - goals[:, :2], axis=1)
        acc3, acc5 = accuracies(sets, est)
        rows.append({"localiser": f"pose estimate of {run}", "sigma_m": None, "mean_error_m": float(err.mean()),
                     "median_error_m": float(np.median(err)), "acc3": acc3, "acc5": acc5})
    print(f"{len(samples)} samples of {samples_path}\n")
    print("| goal localiser | mean error (m) | median error (m) | ACC3 (%) | ACC5 (%) |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['localiser']} | {r['mean_error_m']:.3f} | {r['median_error_m']:.3f} | {100 * r['acc3']:.1f} | {100 * r['acc5']:.1f} |")
    if args.out:
        atomic_write_json(Path(args.out), {"samples_file": str(samples_path), "samples": len(samples), "rows": rows, "seed": args.seed})


if __name__ == "__main__":
    main()
