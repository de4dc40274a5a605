"""How well arrival signals tell "within 1 m" on the planner's own closed-loop states.

Reads run.sh's watched rollouts of the demo's planner (RUN/arrival-rollouts/nav.json: 200
episodes x 80 answers in training worlds 0-9), renders every state's view again (the
benchmark's camera and JPEG) and scores, on the rollouts of worlds 5-9:
  * the planner's own signal, standing still's exp(−C̄) (recorded with every answer);
  * the pose-pretrained encoder's goal-distance estimate |x, y| (runs/demo-soft/encoder);
  * a logistic head trained on worlds 0-4's states: the world model's fused tokens (mean-pooled)
    with both signals above, i.e. an arrival decision learnt on closed-loop states.
Writes signals.json next to the rollouts' model copy and prints the AUROCs.
Usage: python docs/results/arrival/signals.py [runs/arrival/demo-wm] [runs/demo-soft/encoder]"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import roc_auc_score
from sklearn.preprocessing import StandardScaler

from lwmnav.config import from_dict
from lwmnav.data.loader import prepare_image
from lwmnav.eval.benchmark import EvalNavConfig, camera_image, read_nav_json
from lwmnav.eval.calibrate import ROLLOUTS_DIR, watched_traces
from lwmnav.io import atomic_write_json
from lwmnav.models.registry import load_policy_model, load_scorer
from lwmnav.sim.layout import generate_world
from lwmnav.sim.render import Renderer

RADIUS_M = 1.0


def features(run: Path, encoder_run: Path) -> dict[str, np.ndarray]:
    nav = read_nav_json(run / ROLLOUTS_DIR / "nav.json")
    cfg = from_dict(EvalNavConfig, nav["config"])
    records = nav["records"]
    signals, distances = watched_traces(records)
    wm, _ = load_scorer(run)
    encoder = load_policy_model(encoder_run)
    size = int(wm.image_size)
    out: dict[str, list] = {"tokens": [], "pose_m": [], "world": [], "still": [], "distance_m": []}
    for seed in sorted({r["world_seed"] for r in records}):
        renderer = Renderer(generate_world(seed, cfg.world), cfg.camera.image_size, cfg.camera.camera)
        view = lambda pose: prepare_image(camera_image(renderer.render(np.asarray(pose)), cfg.camera.jpeg_quality), size)
        for n, r in enumerate(records):
            if r["world_seed"] != seed:
                continue
            steps = len(r["goal_distances"])
            obs = torch.stack([view(p) for p in r["path"][:steps]])
            goal = view(r["goal"])[None].expand(steps, -1, -1, -1)
            with torch.no_grad():
                out["tokens"].append(wm.encode(obs, goal).obs.mean(dim=1).numpy())
                estimate = encoder(obs, goal)
                out["pose_m"].append(torch.hypot(estimate[:, 0], estimate[:, 1]).numpy())
            out["world"] += [seed] * steps
            out["still"].append(signals[n, :steps])
            out["distance_m"].append(distances[n, :steps])
    return {k: np.concatenate(v) if k != "world" else np.array(v) for k, v in out.items()}


def main(run: Path, encoder_run: Path) -> None:
    torch.set_num_threads(1)
    start = time.perf_counter()
    f = features(run, encoder_run)
    near = f["distance_m"] <= RADIUS_M
    test = f["world"] >= 5
    x = np.c_[f["tokens"], np.log(f["still"]), np.log(f["pose_m"] + 1e-3)]
    scale = StandardScaler().fit(x[~test])
    head = LogisticRegression(C=0.01, max_iter=2000).fit(scale.transform(x[~test]), near[~test])
    result = {
        "states": int(len(near)), "test_states": int(test.sum()), "near_share": float(near.mean()), "radius_m": RADIUS_M,
        "auroc_test": {
            "still_distance": float(roc_auc_score(near[test], -f["still"][test])),
            "encoder_pose_distance": float(roc_auc_score(near[test], -f["pose_m"][test])),
            "learnt_head": float(roc_auc_score(near[test], head.predict_proba(scale.transform(x[test]))[:, 1])),
        },
        "encoder_pose_error_m_median": float(np.median(np.abs(f["pose_m"] - f["distance_m"]))),
        "seconds": time.perf_counter() - start,
    }
    atomic_write_json(run / "signals.json", result)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/arrival/demo-wm"),
         Path(sys.argv[2] if len(sys.argv) > 2 else "runs/demo-soft/encoder"))
