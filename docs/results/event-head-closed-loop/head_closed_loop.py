"""How well the event head sees contact in closed loop (issue #21's diagnosis).

Runs the demo's LWM planner on the standard episodes and, at every control step, scores
all 64 candidates twice: by the event head (P(contact) at the step where the candidate's
path reaches 1 m, and at step 4) and by the simulator's geometry (`plan_blocked` over the
same stretch). It reports the head's AUROC on closed-loop states (robot clear of obstacles,
and robot already touching one; over all candidates of those steps and, median, within one
step's 64), how often the chosen plan is blocked while a clear candidate exists, and whether
the head's ranking of the candidates changes with the view at all.

    .venv/bin/python docs/results/event-head-closed-loop/head_closed_loop.py --run runs/demo/wm --episodes 40 \
        --out docs/results/event-head-closed-loop/head_closed_loop.json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from scipy.stats import spearmanr
from sklearn.metrics import roc_auc_score

from lwmnav.eval.benchmark import NavConfig, nav_episodes, plan_blocked, run_episode
from lwmnav.navigate.learned import PlannerNavigator
from lwmnav.eval.wm_metrics import load_scorer
from lwmnav.io import atomic_write_json
from lwmnav.runs import RunDir
from lwmnav.sim.episodes import arc_length
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig


FIXED_STEPS = 4


class ProbedPlanner(PlannerNavigator):
    def __init__(self, *args, check_m: float = 1.0, radius: float = 0.25, **kwargs):
        super().__init__(*args, **kwargs)
        seqs = self.candidates.cpu().double().numpy()
        # index of the first step whose path (from the robot) reaches check_m, per candidate
        self.check_step = np.array([
            min(int(np.searchsorted(arc_length(np.vstack([[0, 0], s[:, :2]]))[1:], check_m)), s.shape[0] - 1) for s in seqs])
        self.seqs, self.check_m, self.radius = seqs, check_m, radius
        self.rows: list[dict] = []

    def bind(self, world, episode, pose):
        self.world, self.pose = world, pose
        self.touching = False

    def act(self, image):
        waypoints = super().act(image)
        with torch.no_grad():
            c, p = self.model.score_events(self._tensor(image), self._goal, self.candidates)
        p_check = p.numpy()[np.arange(len(self.seqs)), self.check_step]
        pose = self.pose()
        blocked = np.array([plan_blocked(self.world, pose, s, self.radius, self.check_m) for s in self.seqs])
        # the same at a fixed step: the first FIXED_STEPS waypoints, whatever their length
        p_fixed = p.numpy()[:, FIXED_STEPS - 1]
        blocked_fixed = np.array([plan_blocked(self.world, pose, s[:FIXED_STEPS], self.radius, 1e9) for s in self.seqs])
        self.rows.append({"p": p_check.tolist(), "blocked": blocked.tolist(), "chosen": int(self.last_plan.index),
                          "p_fixed": p_fixed.tolist(), "blocked_fixed": blocked_fixed.tolist(),
                          "c_best": c.numpy().max(axis=1).tolist(), "clearance": float(self.world.clearance(*pose[:2]))})
        return waypoints


def auroc(labels: np.ndarray, scores: np.ndarray) -> float | None:
    return float(roc_auc_score(labels, scores)) if 0 < labels.mean() < 1 else None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", default="runs/demo/wm")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/head_closed_loop.json")
    args = ap.parse_args()
    t0 = time.time()
    cfg = NavConfig(worlds=10, progress=False, episodes=EpisodeConfig(count=args.episodes, seed=args.seed), success=SuccessConfig(max_steps=60), camera=CameraConfig(image_size=64))
    model, _ = load_scorer(args.run, "float32")
    nav = ProbedPlanner(model, RunDir(args.run).candidates(), radius=cfg.episodes.robot_radius_m)
    success = []
    for k, (world, ep) in enumerate(nav_episodes(cfg)):
        start = len(nav.rows)
        rec = run_episode(nav, world, ep, cfg, position=k)
        success.append(rec.success)
        for row in nav.rows[start:]:
            row["episode"] = k
    rows = nav.rows
    # a step is "touching" when the robot's edge is within 2 cm of an obstacle
    touching = np.array([r["clearance"] < cfg.episodes.robot_radius_m + 0.02 for r in rows])
    P = np.array([r["p"] for r in rows])
    B = np.array([r["blocked"] for r in rows])
    Pf = np.array([r["p_fixed"] for r in rows])
    Bf = np.array([r["blocked_fixed"] for r in rows])
    chosen = np.array([r["chosen"] for r in rows])
    picked_blocked = B[np.arange(len(rows)), chosen]
    any_clear = (~B).any(axis=1)
    risk_rank = np.array([(P[t] < P[t, chosen[t]]).sum() for t in range(len(rows))])  # candidates safer than the pick
    clear = ~touching
    pairs = np.random.default_rng(0).integers(0, len(rows), (500, 2))
    out = {
        "run": args.run, "episodes": args.episodes, "seed": args.seed, "steps": len(rows), "sr": float(np.mean(success)),
        "share_touching": float(touching.mean()),
        "auroc_clear_states": auroc(B[clear].ravel(), P[clear].ravel()),
        "auroc_touching_states": auroc(B[touching].ravel(), P[touching].ravel()),
        "auroc_within_step_median": float(np.median([a for t in range(len(rows)) if (a := auroc(B[t], P[t])) is not None])),
        "fixed_steps": FIXED_STEPS,
        "auroc_fixed_clear_states": auroc(Bf[clear].ravel(), Pf[clear].ravel()),
        "auroc_fixed_touching_states": auroc(Bf[touching].ravel(), Pf[touching].ravel()),
        "auroc_fixed_within_step_median": float(np.median([a for t in range(len(rows)) if (a := auroc(Bf[t], Pf[t])) is not None])),
        "share_candidates_blocked_clear": float(B[clear].mean()), "share_candidates_blocked_touching": float(B[touching].mean()),
        "picked_blocked_clear": float(picked_blocked[clear].mean()),
        "picked_blocked_touching": float(picked_blocked[touching].mean()),
        "picked_blocked_with_a_clear_option": float(picked_blocked[any_clear].mean()),
        "mean_p_picked_blocked": float(P[np.arange(len(rows)), chosen][picked_blocked].mean()) if picked_blocked.any() else None,
        "mean_p_blocked": float(P[B].mean()), "mean_p_clear": float(P[~B].mean()),
        "median_safer_candidates_than_pick": float(np.median(risk_rank)),
        # Does the ranking come from the view or from the candidate's shape? The same ranking
        # for every view means the head reads the shape alone.
        "median_spearman_p_between_two_views": float(np.median([spearmanr(Pf[a], Pf[b])[0] for a, b in pairs if a != b])),
        "spearman_mean_p_vs_forward_x": float(spearmanr(Pf.mean(axis=0), nav.seqs[:, FIXED_STEPS - 1, 0])[0]),
        "spearman_blocked_rate_vs_forward_x": float(spearmanr(Bf.mean(axis=0), nav.seqs[:, FIXED_STEPS - 1, 0])[0]),
        "seconds": time.time() - t0,
    }
    atomic_write_json(args.out, out)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
