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
* ``ONNX Runtime int8``: the graph with dynamic int8 quantisation of its matrix weights
  (onnxruntime.quantization), with its largest score difference from float32 and how often
  its plan (argmax) is float32's, on ``--pairs`` random image pairs.

The model is the tiny-p preset at its initialisation (event head on, λ = 1) with 64 random
candidates, or a trained run with its own candidate set (``--run``).

    .venv/bin/python benchmarks/bench_deploy.py [--run RUN_DIR] [--runs 50] [--threads 2]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

import numpy as np
import torch
from common import alternate_ms, machine_line

from lwmnav.config import from_dict, load_yaml
from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD
from lwmnav.deploy.export import PlannerGraph, to_onnx, with_metadata
from lwmnav.deploy.runtime import ExportInfo, OnnxNavigator, fit_image
from lwmnav.eval.navigators import PlannerNavigator, prepare_image
from lwmnav.models.world_model import WorldModel, WorldModelConfig

ROOT = Path(__file__).resolve().parents[1]


def model_and_candidates(run: str) -> tuple[WorldModel, torch.Tensor, str]:
    if run:
        from lwmnav.actions import CandidateSet
        from lwmnav.train.vocabulary import CANDIDATES_FILE
        from lwmnav.train.wm import load_world_model

        model = load_world_model(run)
        return model, torch.as_tensor(CandidateSet.load(Path(run) / CANDIDATES_FILE).sequences).float(), f"trained run {run}"
    torch.manual_seed(0)
    model = WorldModel(from_dict(WorldModelConfig, load_yaml(ROOT / "configs" / "wm" / "tiny-p.yaml")["model"])).eval()
    return model, torch.randn(64, model.cfg.horizon, 3) * 0.5, "tiny-p preset, initial weights"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", default="", help="a trained LWM run folder (default: the tiny-p preset at initialisation)")
    p.add_argument("--runs", type=int, default=50, help="timed calls of each row")
    p.add_argument("--threads", type=int, default=2, help="torch threads and ONNX Runtime intra-op threads")
    p.add_argument("--camera", type=int, default=96, help="side of the square camera image the navigators' rows get")
    p.add_argument("--pairs", type=int, default=16, help="random image pairs for the score differences")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    model, candidates, what = model_and_candidates(args.run)
    cfg, size = model.cfg, model.image_size
    weight = cfg.contact_weight if cfg.event_head else 0.0
    info = ExportInfo(kind="planner", model="lwm", image_size=size, crop_aspect=None, mean=tuple(IMAGENET_MEAN), std=tuple(IMAGENET_STD),
                      action_scale=cfg.action_scale, candidates=candidates.numpy(), contact_weight=weight if cfg.event_head else None)
    data = with_metadata(to_onnx(PlannerGraph(model, candidates, weight, IMAGENET_MEAN, IMAGENET_STD).eval(), size, 17), info)
    ort_nav = OnnxNavigator(data, intra_op_threads=args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        from onnxruntime.quantization import QuantType, quantize_dynamic

        (Path(tmp) / "f32.onnx").write_bytes(data)
        # quantize_dynamic logs a warning per uint8 image input it leaves alone (as it should) on the root logger.
        logging.getLogger().setLevel(logging.ERROR)
        quantize_dynamic(Path(tmp) / "f32.onnx", Path(tmp) / "int8.onnx", weight_type=QuantType.QInt8)
        int8_nav = OnnxNavigator(Path(tmp) / "int8.onnx", intra_op_threads=args.threads)
    torch_nav = PlannerNavigator(model, candidates, contact_weight=weight)

    rng = np.random.default_rng(0)
    camera = [rng.integers(0, 256, (args.camera, args.camera, 3), dtype=np.uint8) for _ in range(2)]
    obs_u8, goal_u8 = (fit_image(im, size) for im in camera)
    obs_t, goal_t = prepare_image(obs_u8, size), prepare_image(goal_u8, size)
    feed = {"observation": obs_u8, "goal": goal_u8}
    for nav in (ort_nav, int8_nav, torch_nav):
        nav.reset(camera[1])

    # Score agreement on random pairs: float32 ONNX vs PyTorch, int8 vs float32 ONNX.
    f32_diff, int8_diff, f32_same, int8_same = 0.0, 0.0, 0, 0
    for _ in range(args.pairs):
        o, g = (rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(2))
        want = model.selection_scores(prepare_image(o, size), prepare_image(g, size), candidates).numpy()
        got = ort_nav.session.run(None, {"observation": o, "goal": g})[0]
        q = int8_nav.session.run(None, {"observation": o, "goal": g})[0]
        f32_diff, int8_diff = max(f32_diff, float(np.abs(got - want).max())), max(int8_diff, float(np.abs(q - got).max()))
        f32_same += int(np.argmax(got) == np.argmax(want))
        int8_same += int(np.argmax(q) == np.argmax(got))

    rows = [
        ("PyTorch plan (float32)", lambda: model.plan(obs_t, goal_t, candidates, weight)),
        ("ONNX Runtime graph (float32)", lambda: ort_nav.session.run(None, feed)),
        ("ONNX Runtime graph (int8 dynamic)", lambda: int8_nav.session.run(None, feed)),
        (f"PlannerNavigator.act ({args.camera}px camera)", lambda: torch_nav.act(camera[0])),
        (f"OnnxNavigator.act ({args.camera}px camera)", lambda: ort_nav.act(camera[0])),
    ]
    times = alternate_ms([call for _, call in rows], args.runs)
    base = times[0]
    notes = ["baseline", f"max |Δscore| vs PyTorch {f32_diff:.1e}, argmax same {f32_same}/{args.pairs}",
             f"max |Δscore| vs float32 {int8_diff:.2g}, argmax same {int8_same}/{args.pairs}", "", ""]
    print(f"machine : {machine_line()}, onnxruntime {__import__('onnxruntime').__version__}, {args.threads} intra-op threads")
    print(f"model   : {what}: {cfg.goal_prompting} prompting, image {size}, H {cfg.horizon}, "
          f"{len(candidates)} candidates, event head {'on, λ = ' + str(weight) if cfg.event_head else 'off'}, "
          f"{sum(q.numel() for q in model.parameters()) / 1e6:.2f} M parameters")
    print(f"timing  : 1 observation + 1 goal, {len(candidates)} candidates x H, encodings included, median of {args.runs} calls in turn")
    print()
    print("| what | median (ms) | ratio vs PyTorch | scores |")
    print("|---|---|---|---|")
    for (name, _), ms, note in zip(rows, times, notes):
        print(f"| {name} | {ms:.2f} | {base / ms:.2f}x | {note} |")


if __name__ == "__main__":
    main()
