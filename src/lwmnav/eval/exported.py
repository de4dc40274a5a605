"""PE and OE (design.md §3) of an exported planner file, through ONNX Runtime, on the standard
test sample list that ``lwmnav eval wm`` scores: what the file a robot runs gives up against
the PyTorch model (an int8 file especially).

The plan is the argmax (i*, j*) of the file's own scores, and PE the distance from candidate
i*'s pose at step j* to the goal keyframe's pose. ``eval wm`` ranks by the compatibility C
alone; a file exported with its event head's λ > 0 ranks by C + λ·log(1 − p + ε), which is
what the robot plans by but not what ``eval wm`` scores. Export with ``--contact-weight 0``
to compare a file's PE with ``eval wm``'s (a float32 file then gives the same PE, to the
parity check's 1e-4 in the scores).

Needs the training side's dataset reader (and with it torch), unlike
:mod:`lwmnav.deploy.runtime`: this runs beside the dataset, not on the robot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lwmnav.deploy.runtime import DeployError, open_session
from lwmnav.actions import wrap_angle
from lwmnav.data.dataset import NavDataset, goal_pose_in_robot_frame
from lwmnav.data.loader import load_image
from lwmnav.eval.wm_metrics import EvalWMConfig, standard_samples
from lwmnav.runs import image_preparation


def evaluate_planner_file(path: str | Path, dataset: str | Path, samples: str | Path = "", split: str = "test",
                          intra_op_threads: int | None = 1) -> dict:
    """PE (mean and median, m) and OE (rad) of the planner file ``path`` on ``dataset``'s
    standard sample list of ``split`` for the file's horizon (``samples``: another list),
    the one ``eval wm`` reads, made with ``eval wm``'s defaults when missing."""
    session, info = open_session(path, intra_op_threads)
    if info.kind != "planner":
        raise DeployError(f"{path}: a {info.model} {info.kind} graph; PE and OE are scored for planner graphs (LWM world-model exports)")
    candidates = info.candidates
    horizon = candidates.shape[1]
    ds = NavDataset(dataset)
    # eval wm's own rules for which list, and its defaults when the list is made here
    rules = EvalWMConfig(checkpoint=str(path), dataset=str(dataset), samples=str(samples), split=split)
    sample_list, samples_file = standard_samples(rules, ds, horizon)
    trajs = ds.poses_for_evaluation(split)
    image = image_preparation(info.image_size, info.crop_aspect)
    pe, oe = [], []
    for s in sample_list:
        traj = trajs.by_name(s.traj)
        scores = session.run(None, {"observation": load_image(traj.image_path(s.t), image),
                                    "goal": load_image(traj.image_path(s.goal), image)})[0]
        i, j = divmod(int(np.argmax(scores)), horizon)
        g = goal_pose_in_robot_frame(traj, s.t, s.goal)
        pe.append(float(np.linalg.norm(candidates[i, j, :2] - g[:2])))
        oe.append(float(abs(wrap_angle(candidates[i, j, 2] - g[2]))))
    return {"file": str(path), "precision": info.precision, "contact_weight": info.contact_weight, "dataset": str(dataset),
            "samples_file": str(samples_file), "samples": len(pe), "pe": float(np.mean(pe)), "pe_median": float(np.median(pe)),
            "oe": float(np.mean(oe))}


__all__ = ["evaluate_planner_file"]
