"""Deployment speed (issues #25, #36): planning latency of an exported LWM under ONNX Runtime
against the same model's PyTorch float32 planning, and NoMaD's sampling under both, in one run.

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

NoMaD's rows (one observation and one goal, its K DDPM steps, both encodings included; the
ratio is against its own PyTorch row):

* ``PyTorch NoMaD predict``: ``NoMaDPolicy.predict`` with its noise given (the reverse process
  the export unrolls), and with diffusers' ``DDPMScheduler.step`` drawing from a generator;
* ``ONNX Runtime NoMaD graph``: the exported graph (:class:`lwmnav.deploy.export.NoMaDGraph`:
  the K steps unrolled, the noise an input);
* ``PolicyNavigator.act`` (seeded) / ``OnnxNavigator.act`` on a NoMaD: end to end, with the
  noise drawn by numpy on both.

Its note column gives max |Δwaypoint| of the graph against PyTorch given the same noise on
``--pairs`` pairs. The NoMaD is the nomad-tiny preset at its initialisation (the demo trains
none), or a trained run (``--nomad-run``).

The model is the tiny-p preset at its initialisation (event head on, λ = 1) with 64 random
candidates, or a trained run with its own candidate set (``--run``).

    .venv/bin/python benchmarks/bench_deploy.py [--run RUN_DIR] [--nomad-run RUN_DIR] [--runs 50] [--threads 2]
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
from lwmnav.deploy.export import NoMaDGraph, PlannerGraph, parity_pairs, plan_agreement, quantize_int8, to_onnx, with_metadata
from lwmnav.deploy.runtime import NOISE_FORMAT, ExportInfo, fit_image
from lwmnav.models.baselines import NoMaDConfig, NoMaDPolicy
from lwmnav.navigate.onnx import OnnxNavigator
from lwmnav.navigate.learned import PlannerNavigator, PolicyNavigator, prepare_image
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


def nomad_model(run: str):
    """The NoMaD, its crop aspect, its arrival rule (None: its graph returns no distance) and what it is."""
    if run:
        from lwmnav.arrival import read_rule
        from lwmnav.models.registry import load_policy_model
        from lwmnav.runs import RunDir

        policy = load_policy_model(run)
        if not isinstance(policy, NoMaDPolicy):
            raise SystemExit(f"--nomad-run {run}: a {type(policy).__name__} run, not a NoMaD one (train nomad)")
        return policy.eval(), RunDir(run).crop_aspect, read_rule(run, "distance_head"), f"trained run {run}"
    torch.manual_seed(0)
    policy = NoMaDPolicy(from_dict(NoMaDConfig, load_yaml(ROOT / "configs" / "policy" / "nomad-tiny.yaml")["model"])).eval()
    return policy, None, None, "nomad-tiny preset, initial weights (latency only)"


def nomad_rows(run: str, threads: int, camera: list[np.ndarray], pairs: int) -> tuple[list, str, str]:
    """NoMaD's timed rows (name, call, index among them of the row its ratio is against, note), its description and its parity line."""
    policy, crop, rule, what = nomad_model(run)
    size, shape = policy.image_size, policy.noise_shape
    arrival = None if rule is None else {"signal": rule.signal, "threshold": rule.threshold, "consecutive": rule.consecutive}
    info = ExportInfo(kind="waypoints", model="nomad", image_size=size, crop_aspect=crop, mean=tuple(IMAGENET_MEAN), std=tuple(IMAGENET_STD),
                      action_scale=policy.cfg.action_scale, arrival=arrival, noise={"shape": list(shape)}, format=NOISE_FORMAT)
    ort_nav = OnnxNavigator(with_metadata(to_onnx(NoMaDGraph(policy, IMAGENET_MEAN, IMAGENET_STD, distance=rule is not None).eval(), size, 17),
                                          info), intra_op_threads=threads, seed=0)
    torch_nav = PolicyNavigator(policy, crop_aspect=crop, arrival=rule, seed=0)
    for nav in (ort_nav, torch_nav):
        nav.reset(camera[1])
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(pairs):
        o, g = (rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for _ in range(2))
        z = rng.standard_normal(shape, dtype=np.float32)
        got = ort_nav.session.run(None, {"observation": o, "goal": g, "noise": z})[0]
        want = policy.predict(prepare_image(o, size)[None], prepare_image(g, size)[None], noise=torch.from_numpy(z)[None]).waypoints[0]
        worst = max(worst, float(np.abs(got - want.numpy()).max()))
    obs_u8, goal_u8 = (fit_image(im, size, crop) for im in camera)
    obs_t, goal_t = prepare_image(obs_u8, size)[None], prepare_image(goal_u8, size)[None]
    z = rng.standard_normal(shape, dtype=np.float32)
    feed = {"observation": obs_u8, "goal": goal_u8, "noise": z}
    noise = torch.from_numpy(z)[None]
    k = policy.cfg.diffusion_steps
    rows = [
        (f"PyTorch NoMaD predict, {k} steps, noise given (float32)", lambda: policy.predict(obs_t, goal_t, noise=noise), None, "NoMaD baseline"),
        (f"PyTorch NoMaD predict, {k} steps, diffusers' step", lambda: policy.predict(obs_t, goal_t, generator=torch.Generator().manual_seed(0)),
         0, ""),
        ("ONNX Runtime NoMaD graph (float32)", lambda: ort_nav.session.run(None, feed), 0,
         f"\\|Δwaypoint\\| max {worst:.2g} m given the same noise ({pairs} random pairs)"),
        (f"PolicyNavigator.act, NoMaD ({len(camera[0])}px camera)", lambda: torch_nav.act(camera[0]), 0, ""),
        (f"OnnxNavigator.act, NoMaD ({len(camera[0])}px camera)", lambda: ort_nav.act(camera[0]), 0, ""),
    ]
    about = (f"{what}: image {size}, H {policy.cfg.horizon}, {k} DDPM steps ({policy.cfg.beta_schedule}), U-Net {list(policy.cfg.unet_dims)}, "
             f"distance output {'on' if rule is not None else 'off (no arrival rule)'}, {sum(q.numel() for q in policy.parameters()) / 1e6:.2f} M parameters")
    return rows, about, f"NoMaD graph against PyTorch given the same noise: max |Δwaypoint| {worst:.2g} m on {pairs} random image pairs"


def agreement_note(a: dict) -> str:
    return (f"\\|Δscore\\| max {a['max_abs_diff']:.2g}, median {a['median_abs_diff']:.2g}; plan same {a['argmax_agree']}/{a['pairs']}, "
            f"goal pose moved {a['goal_shift_m_mean']:.3f} m mean")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", default="", help="a trained LWM run folder (default: the tiny-p preset at initialisation)")
    p.add_argument("--nomad-run", default="", help="a trained NoMaD run folder (default: the nomad-tiny preset at initialisation)")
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

    # (name, call, the row its ratio is against: None for a baseline, note)
    rows = [
        ("PyTorch plan (float32)", lambda: model.plan(obs_t, goal_t, candidates, weight), None, "baseline"),
        ("ONNX Runtime graph (float32)", lambda: ort_nav.session.run(None, feed), 0, agreement_note(f32_agree)),
        ("ONNX Runtime graph (int8 dynamic)", lambda: int8_nav.session.run(None, feed), 0, agreement_note(int8_agree)),
        (f"PlannerNavigator.act ({args.camera}px camera)", lambda: torch_nav.act(camera[0]), 0, ""),
        (f"OnnxNavigator.act ({args.camera}px camera)", lambda: ort_nav.act(camera[0]), 0, ""),
        (f"OnnxNavigator.act, int8 ({args.camera}px camera)", lambda: int8_nav.act(camera[0]), 0, ""),
    ]
    nomad, nomad_about, nomad_parity = nomad_rows(args.nomad_run, args.threads, camera, args.pairs)
    offset = len(rows)  # NoMaD's rows count their ratio from its own PyTorch row
    rows += [(name, call, None if base is None else base + offset, note) for name, call, base, note in nomad]
    times = alternate_ms([call for _, call, _, _ in rows], args.runs)
    print(f"machine : {machine_line()}, onnxruntime {__import__('onnxruntime').__version__}, {args.threads} intra-op threads")
    print(f"model   : {what}: {cfg.goal_prompting} prompting, image {size}, H {cfg.horizon}, "
          f"{len(candidates)} candidates, event head {'on, λ = ' + str(weight) if cfg.event_head else 'off'}, "
          f"{sum(q.numel() for q in model.parameters()) / 1e6:.2f} M parameters")
    print(f"timing  : 1 observation + 1 goal, {len(candidates)} candidates x H, encodings included, median of {args.runs} calls in turn")
    print(f"scores  : each graph against PyTorch float32 on {source}")
    print(f"NoMaD   : {nomad_about}")
    print(f"          {nomad_parity}")
    print()
    print("| what | median (ms) | ratio vs its PyTorch float32 | outputs vs PyTorch float32 |")
    print("|---|---|---|---|")
    for (name, _, base, note), ms in zip(rows, times):
        print(f"| {name} | {ms:.2f} | {(times[base] if base is not None else ms) / ms:.2f}x | {note} |")


if __name__ == "__main__":
    main()
