"""Pose-prior pilot, offline: the world model's plan scores C combined with the pose-pretrained
encoder's own estimate ĝ of the goal's position, as the score a candidate step at p would get
were that estimate the truth (C is trained to −log(d + ε)):

    S_w = (1 − w)·C + w·(−log(‖p − ĝ‖ + ε))

w = 0 is the world model's plan, w = 1 the candidate step nearest the encoder's estimate.
eval wm's metrics (PE, ACC3, PE by bearing) for each w, on the demo's test samples and on
held-out worlds.
Usage: python docs/results/pose-prior/offline.py WM_RUN ENCODER_RUN DATASET OUT.jsonl [w ...]"""

from __future__ import annotations

import json
import sys

import torch

from lwmnav.data.dataset import NavDataset
from lwmnav.eval.wm_metrics import EvalWMConfig, evaluate_world_model, standard_samples
from lwmnav.models.registry import load_pose_pretrainer, load_scorer
from lwmnav.models.world_model import LABEL_EPS
from lwmnav.runs import RunDir


class PosePriorScorer:
    def __init__(self, wm, pose, weight: float):
        self.wm, self.pose, self.weight = wm, pose, weight
        self.cfg = wm.cfg

    @torch.no_grad()
    def score(self, obs, goal, candidates):
        c = self.wm.score(obs, goal, candidates).float()
        if not self.weight:
            return c
        g = self.pose(obs, goal)[:, :2].float()  # [B, 2]
        p = candidates[..., :2].float()
        p = p[None] if p.dim() == 3 else p  # [B|1, M, H, 2]
        prior = -torch.log(torch.linalg.norm(p - g[:, None, None], dim=-1) + LABEL_EPS)
        return (1 - self.weight) * c + self.weight * prior

    @torch.no_grad()
    def score_events(self, obs, goal, candidates):
        _, p = self.wm.score_events(obs, goal, candidates)
        return self.score(obs, goal, candidates), p


def main(wm_run: str, encoder_run: str, dataset: str, out: str, weights: list[float]) -> None:
    torch.set_num_threads(1)
    run = RunDir(wm_run)
    wm, size = load_scorer(run.path)
    pose = load_pose_pretrainer(encoder_run).eval()
    ds = NavDataset(dataset)
    candidates = run.candidates()
    samples, _ = standard_samples(EvalWMConfig(checkpoint=wm_run, dataset=dataset), ds, candidates.horizon)
    for w in weights:
        m = evaluate_world_model(PosePriorScorer(wm, pose, w), candidates, ds, samples, run.image(size), progress=False)
        row = {"wm": wm_run, "encoder": encoder_run, "dataset": dataset, "weight": w, "pe": m["pe"], "acc3": m["acc3"],
               "pe_prior": m["pe_prior"], "bearing": [b["pe"] for b in m["by_goal_bearing"]], "samples": m["samples"]}
        print(json.dumps(row), flush=True)
        with open(out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], [float(w) for w in sys.argv[5:]] or [0.0, 0.25, 0.5, 0.75, 1.0])
