"""Is the planner's read-out of the world model the bottleneck, or the world model's scores
themselves? (issue #21, docs/results/plan-readout/README.md)

On the 520 standard test samples of the demo's dataset (`eval wm`'s list), every variant
below picks a goal estimate from the demo's world model (and its pose-pretrained encoder) and
is scored as PE, the distance from the chosen candidate step (or estimate) to the true goal,
overall and by the goal's distance from the observation:

- argmax: `plan`, the best (i, j) of C (design.md §3);
- softmax-weighted mean of the candidate steps (temperature 1 and 0.3);
- multilateration: C estimates −log(d + ε) from every candidate step to the goal, so the goal
  is the point whose distances fit all 64 × 16 estimates best (a 5 cm grid);
- mirrored test-time augmentation: C of the left-right mirrored images and mirrored
  candidates added to C;
- 128 and 256 k-means candidates instead of 64 (refitted on half A, same seed);
- fusion over the past 2–6 keyframes of the trajectory: each view's argmax brought into the
  current frame by the true odometry and averaged;
- the encoder's own goal-pose estimate, and its combination with C.

    .venv/bin/python docs/results/plan-readout/plan_readout.py --demo runs/demo --out docs/results/plan-readout/plan_readout.json   # 6 min
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from lwmnav.actions import CandidateSet
from lwmnav.data.dataset import NavDataset, goal_pose_in_robot_frame, read_eval_samples
from lwmnav.data.loader import load_observation, mirror_waypoints
from lwmnav.eval.wm_metrics import load_scorer
from lwmnav.io import atomic_write_json
from lwmnav.runs import RunDir
from lwmnav.models.registry import load_pose_pretrainer
from lwmnav.train.vocabulary import VocabularyConfig, fit_vocabulary

BINS = {"all": (0.0, 99.0), "goal < 1 m": (0.0, 1.0), "1–2 m": (1.0, 2.0), "≥ 2 m": (2.0, 99.0)}
PAST = (2, 3, 4, 6)


def images(trajs, refs: list[tuple[str, int]], image) -> torch.Tensor:
    """The frames ``refs`` (trajectory name, keyframe) as a batch [B, 3, H, W], as `eval wm` loads them."""
    return torch.stack([load_observation(trajs.by_name(name), t, image) for name, t in refs])


def world_point(position: np.ndarray, yaw: float, xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return position[:2] + np.array([c * xy[0] - s * xy[1], s * xy[0] + c * xy[1]])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--demo", default="runs/demo")
    ap.add_argument("--out", default="runs/plan_readout.json")
    ap.add_argument("--work", default="runs/plan_readout", help="where the refitted candidate sets go")
    args = ap.parse_args()
    t0 = time.time()
    torch.set_num_threads(1)
    wm_dir, data_dir = f"{args.demo}/wm", f"{args.demo}/data"
    run = RunDir(wm_dir)
    model, size = load_scorer(wm_dir, "float32")
    encoder = load_pose_pretrainer(f"{args.demo}/encoder")
    ds = NavDataset(data_dir)
    samples, _ = read_eval_samples(f"{data_dir}/eval_samples_test_h16.json")
    image, trajs = run.image(size), ds.poses_for_evaluation("test")
    sets = {64: run.candidates().sequences}
    for n in (128, 256):
        out = Path(args.work) / f"candidates{n}"
        fit_vocabulary(VocabularyConfig(dataset=data_dir, out=str(out), horizon=sets[64].shape[1], centres=n, seed=0))
        sets[n] = CandidateSet.load(out / "candidates.safetensors").sequences
    cand = sets[64]
    E = cand[..., :2].reshape(-1, 2)
    grid = np.stack(np.meshgrid(np.arange(-1.0, 4.01, 0.05), np.arange(-3.0, 3.01, 0.05), indexing="ij"), -1).reshape(-1, 2)
    grid_labels = -np.log(np.linalg.norm(grid[:, None] - E[None], axis=-1) + 0.01)
    mirrored = torch.from_numpy(mirror_waypoints(cand)).float()
    rows: dict[str, list[float]] = {}

    def add(key: str, value: float) -> None:
        rows.setdefault(key, []).append(float(value))

    for s in samples:
        tr = trajs.by_name(s.traj)
        past = [t for t in range(s.t - max(PAST) + 1, s.t + 1) if t >= 0]
        obs = images(trajs, [(s.traj, t) for t in past], image)
        goal = images(trajs, [(s.traj, s.goal)] * len(past), image)
        g = goal_pose_in_robot_frame(tr, s.t, s.goal)[:2]
        add("goal_distance_m", np.linalg.norm(g))
        d = np.linalg.norm(E - g, axis=1)
        scores = model.score(obs, goal, torch.from_numpy(cand).float()).numpy().reshape(len(past), -1)
        c = scores[-1]
        add("argmax", d[c.argmax()])
        add("oracle (best candidate step)", d.min())
        add("stay (no motion)", np.linalg.norm(g))
        for tau in (1.0, 0.3):
            w = np.exp((c - c.max()) / tau)
            add(f"softmax mean, T = {tau:g}", np.linalg.norm(w @ E / w.sum() - g))
        add("multilateration", np.linalg.norm(grid[((grid_labels - c[None]) ** 2).mean(1).argmin()] - g))
        c_mirror = model.score(obs[-1:].flip(-1), goal[-1:].flip(-1), mirrored).numpy().reshape(-1)
        add("mirrored test-time augmentation", d[(c + c_mirror).argmax()])
        for n in (128, 256):
            e_n = sets[n][..., :2].reshape(-1, 2)
            c_n = model.score(obs[-1:], goal[-1:], torch.from_numpy(sets[n]).float()).numpy().reshape(-1)
            add(f"{n} candidates", np.linalg.norm(e_n[c_n.argmax()] - g))
        g_world = tr.position[s.goal][:2]
        estimates = np.array([world_point(tr.position[t], float(tr.yaw[t]), E[scores[k].argmax()]) for k, t in enumerate(past)])
        for n in PAST:
            add(f"mean of the last {n} views' argmax", np.linalg.norm(estimates[-n:].mean(0) - g_world))
        with torch.no_grad():
            pose = encoder(obs[-1:], goal[-1:]).numpy()[0, :2]
        add("encoder's pose estimate", np.linalg.norm(pose - g))
        to_pose = np.linalg.norm(E - pose, axis=1)
        add("C − log(distance to the encoder's estimate + 0.1)", d[(c - np.log(to_pose + 0.1)).argmax()])
    dist = np.array(rows.pop("goal_distance_m"))
    table = {}
    for key, values in rows.items():
        v = np.array(values)
        table[key] = {name: {"samples": int(m.sum()), "pe_m": float(v[m].mean()), "median_m": float(np.median(v[m])),
                             "within_0_5_m": float((v[m] < 0.5).mean())}
                      for name, (lo, hi) in BINS.items() if (m := (dist >= lo) & (dist < hi)).any()}
    out = {"demo": args.demo, "samples": len(samples), "variants": table, "seconds": time.time() - t0}
    atomic_write_json(args.out, out)
    print(f"| variant | {' | '.join(f'PE {b} (m)' for b in BINS)} |")
    print(f"|---|{'---|' * len(BINS)}")
    for key, by in table.items():
        print(f"| {key} | " + " | ".join(f"{by[b]['pe_m']:.3f}" for b in BINS) + " |")
    counts = ", ".join(f"{b}: {table['argmax'][b]['samples']}" for b in BINS)
    print(f"{len(samples)} samples ({counts}), {out['seconds']:.0f} s")


if __name__ == "__main__":
    main()
