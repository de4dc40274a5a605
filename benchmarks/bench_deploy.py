"""Deployment speed (issue #25): planning latency of an exported LWM under ONNX Runtime
against the same model's PyTorch float32 planning, in one run.

One observation and one goal image, the 64 candidate sequences × H, both image encodings
included, median of many calls timed in turn (so both see the same machine). Rows:

* ``PyTorch plan``: ``WorldModel.plan`` on prepared float tensors (the candidate tokens
  remembered between calls, as a planner does), torch at ``--threads``;
* ``ONNX Runtime graph``: the exported graph on uint8 [S, S, 3] images (normalisation inside),
  ORT_ENABLE_ALL, ``--threads`` intra-op threads;
* ``PlannerNavigator.act`` / ``OnnxNavigator.act``: the navigators end to end on a camera
  image of ``--camera`` pixels (crop/resize, planning, the chosen waypoints);
* ``ONNX Runtime int8``: the graph as ``lwmnav export onnx --quantize int8`` writes it
  (:func:`lwmnav.deploy.export.quantize_int8`: int8 weights of its MatMuls), and
  ``OnnxNavigator.act`` on that file.

The ``scores`` column compares each ONNX graph with PyTorch float32 on ``--pairs`` image pairs
(test frames of the run's dataset with ``--run``, else random images): max and median
|Δscore|, the pairs with PyTorch's plan (i*, j*), and how far the plan's goal pose moves
(:func:`lwmnav.deploy.export.plan_agreement`, what the export records).

The model is the tiny-p preset at its initialisation (event head on, λ = 1) with 64 random
candidates, or a trained run with its own candidate set (``--run``).

    .venv/bin/python benchmarks/bench_deploy.py [--run RUN_DIR] [--runs 50] [--threads 2]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import torch
from common import alternate_ms, machine_line

from lwmnav.config import from_dict, load_yaml
from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD
from lwmnav.deploy.export import PlannerGraph, parity_pairs, plan_agreement, quantize_int8, to_onnx, with_metadata
from lwmnav.deploy.runtime import ExportInfo, fit_image
from lwmnav.navigate.onnx import OnnxNavigator
from lwmnav.navigate.learned import PlannerNavigator, prepare_image
from lwmnav.models.world_model import WorldModel, WorldModelConfig

ROOT = Path(__file__).resolve().parents[1]


def model_and_candidates(run: str) -> tuple[WorldModel, torch.Tensor, float | None, str]:
    """The model, its candidates, its crop aspect and what it is."""
    if run:
        from lwmnav.actions import CandidateSet
        from lwmnav.runs import RunDir
        from lwmnav.train.vocabulary import CANDIDATES_FILE
        from lwmnav.train.wm import load_world_model

        model = load_world_model(run)
        candidates = torch.as_tensor(CandidateSet.load(Path(run) / CANDIDATES_FILE).sequences).float()
        return model, candidates, RunDir(run).crop_aspect, f"trained run {run}"
    torch.manual_seed(0)
    model = WorldModel(from_dict(WorldModelConfig, load_yaml(ROOT / "configs" / "wm" / "tiny-p.yaml")["model"])).eval()
    return model, torch.randn(64, model.cfg.horizon, 3) * 0.5, None, "tiny-p preset, initial weights"


def agreement_note(a: dict) -> str:
    return (f"\\|Δscore\\| max {a['max_abs_diff']:.2g}, median {a['median_abs_diff']:.2g}; plan same {a['argmax_agree']}/{a['pairs']}, "
            f"goal pose moved {a['goal_shift_m_mean']:.3f} m mean")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", default="", help="a trained LWM run folder (default: the tiny-p preset at initialisation)")
    p.add_argument("--runs", type=int, default=50, help="timed calls of each row")
    p.add_argument("--threads", type=int, default=2, help="torch threads and ONNX Runtime intra-op threads")
    p.add_argument("--camera", type=int, default=96, help="side of the square camera image the navigators' rows get")
    p.add_argument("--pairs", type=int, default=16, help="image pairs for the score agreement (test frames with --run, else random)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    model, candidates, crop, what = model_and_candidates(args.run)
    cfg, size = model.cfg, model.image_size
    weight = cfg.contact_weight if cfg.event_head else 0.0
    info = ExportInfo(kind="planner", model="lwm", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN), std=tuple(IMAGENET_STD),
                      action_scale=cfg.action_scale, candidates=candidates.numpy(), contact_weight=weight if cfg.event_head else None)
    raw = to_onnx(PlannerGraph(model, candidates, weight, IMAGENET_MEAN, IMAGENET_STD).eval(), size, 17)
    ort_nav = OnnxNavigator(with_metadata(raw, info), intra_op_threads=args.threads)
    int8_info = dataclasses.replace(info, precision="int8", format=2)
    int8_nav = OnnxNavigator(with_metadata(quantize_int8(raw), int8_info), intra_op_threads=args.threads)
    torch_nav = PlannerNavigator(model, candidates, contact_weight=weight)

    rng = np.random.default_rng(0)
    camera = [rng.integers(0, 256, (args.camera, args.camera, 3), dtype=np.uint8) for _ in range(2)]
    obs_u8, goal_u8 = (fit_image(im, size, crop) for im in camera)
    obs_t, goal_t = prepare_image(obs_u8, size), prepare_image(goal_u8, size)
    feed = {"observation": obs_u8, "goal": goal_u8}
    for nav in (ort_nav, int8_nav, torch_nav):
        nav.reset(camera[1])

    # Score agreement of each graph with PyTorch float32 on the same pairs.
    if args.run:
        pairs, source = parity_pairs(Path(args.run), "", args.pairs, 0, size)
    else:
        pairs = [tuple(rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(2)) for _ in range(args.pairs)]
        source = f"{args.pairs} random image pairs"
    want, f32, int8 = [], [], []
    for o, g in pairs:
        o, g = fit_image(o, size, crop), fit_image(g, size, crop)
        want.append(model.selection_scores(prepare_image(o, size), prepare_image(g, size), candidates, weight).numpy())
        f32.append(ort_nav.session.run(None, {"observation": o, "goal": g})[0])
        int8.append(int8_nav.session.run(None, {"observation": o, "goal": g})[0])
    f32_agree, int8_agree = plan_agreement(f32, want, info.candidates), plan_agreement(int8, want, info.candidates)

    rows = [
        ("PyTorch plan (float32)", lambda: model.plan(obs_t, goal_t, candidates, weight)),
        ("ONNX Runtime graph (float32)", lambda: ort_nav.session.run(None, feed)),
        ("ONNX Runtime graph (int8 dynamic)", lambda: int8_nav.session.run(None, feed)),
        (f"PlannerNavigator.act ({args.camera}px camera)", lambda: torch_nav.act(camera[0])),
        (f"OnnxNavigator.act ({args.camera}px camera)", lambda: ort_nav.act(camera[0])),
        (f"OnnxNavigator.act, int8 ({args.camera}px camera)", lambda: int8_nav.act(camera[0])),
    ]
    times = alternate_ms([call for _, call in rows], args.runs)
    base = times[0]
    notes = ["baseline", agreement_note(f32_agree), agreement_note(int8_agree), "", "", ""]
    print(f"machine : {machine_line()}, onnxruntime {__import__('onnxruntime').__version__}, {args.threads} intra-op threads")
    print(f"model   : {what}: {cfg.goal_prompting} prompting, image {size}, H {cfg.horizon}, "
          f"{len(candidates)} candidates, event head {'on, λ = ' + str(weight) if cfg.event_head else 'off'}, "
          f"{sum(q.numel() for q in model.parameters()) / 1e6:.2f} M parameters")
    print(f"timing  : 1 observation + 1 goal, {len(candidates)} candidates x H, encodings included, median of {args.runs} calls in turn")
    print(f"scores  : each graph against PyTorch float32 on {source}")
    print()
    print("| what | median (ms) | ratio vs PyTorch float32 | scores vs PyTorch float32 |")
    print("|---|---|---|---|")
    for (name, _), ms, note in zip(rows, times, notes):
        print(f"| {name} | {ms:.2f} | {base / ms:.2f}x | {note} |")


if __name__ == "__main__":
    main()
