"""World-model speed: planning latency and training throughput of the CPU presets.

Planning latency: one observation and one goal image, the 64 candidate sequences × H, both
image encodings included, median of many runs. Training: samples/s of forward + backward +
AdamW on a preset's batch (M = 1 + counterfactuals sequences per sample), data loading
excluded (see bench_loader.py). The ratio column compares each preset with `tiny`.
Planning is also timed with the weights cast to bfloat16 (`eval wm --precision bfloat16`,
`eval nav --precision bfloat16`): on CPUs with AMX or AVX-512 BF16 its matrix products are
faster; `bf16 ratio` is its time over float32's for the same preset in the same run.
A preset written NAME@SIZE/PATCH runs at another image size and conv-stem patch (the larger
image lever of issue #21: `tiny-p@128/16` keeps the 8 × 8 token grid of `tiny-p`'s 64/8).
Suffixes switch on what the demo and the studies add to a preset: `+correlation` the
correlation encoder with soft matches (the demo's world model), `+mirror` mirror averaging
(`model.mirror_average`: every score is the mean of the pair's and its mirror image's).

    .venv/bin/python benchmarks/bench_world_model.py [--presets tiny tiny-p tiny-p+correlation tiny-p+correlation+mirror] [--runs 50]
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import torch
from common import alternate_ms, machine_line

from lwmnav.config import from_dict, load_yaml, merge
from lwmnav.models.world_model import WorldModel
from lwmnav.train.wm import WMTrainRun

ROOT = Path(__file__).resolve().parents[1]


SUFFIXES = {
    "correlation": {"encoder": {"kind": "correlation", "soft_matches": True}},
    "mirror": {"mirror_average": True},
}


def preset(spec: str) -> WMTrainRun:
    """``NAME[@SIZE/PATCH][+SUFFIX…]``: configs/wm/NAME.yaml, with the encoder at another image size
    and patch, and each suffix's model settings (``SUFFIXES``)."""
    head, *suffixes = spec.split("+")
    name, _, image = head.partition("@")
    model: dict = {}
    for suffix in suffixes:
        if suffix not in SUFFIXES:
            raise SystemExit(f"preset {spec!r}: unknown suffix +{suffix}; expected one of " + ", ".join(f"+{k}" for k in SUFFIXES))
        model = merge(model, SUFFIXES[suffix])
    if image:
        size, _, patch = image.partition("/")
        model = merge(model, {"encoder": {"image_size": int(size), "patch_size": int(patch or 8)}})
    return from_dict(WMTrainRun, merge(load_yaml(ROOT / "configs" / "wm" / f"{name}.yaml"),
                                       {"data": {"dataset": "-"}, "train": {"out": "-"}, "model": model}))


def training_step(model: WorldModel, run: WMTrainRun):
    """One forward/backward/AdamW step of ``model`` on a random batch of ``run``'s shape, with the training loss."""
    opt = torch.optim.AdamW(model.parameters(), lr=run.train.lr)
    b, m, h, g = run.train.batch_size, run.data.counterfactuals + 1, run.model.horizon, run.data.goals_per_obs
    size = run.model.encoder.image_size
    obs, goals = torch.randn(b, 3, size, size), torch.randn(b, g, 3, size, size)
    wp = torch.randn(b, m, h, 3)
    mask = torch.ones(b, m, h, dtype=torch.bool)
    steps_g = torch.randint(1, h + 1, (b, g))

    batch = {"obs": obs, "goal": goals, "waypoints": wp, "mask": mask, "goal_step": steps_g}
    if run.model.event_head:  # the contact flags of the observation's own future (design.md §9), ~1 in 10 steps
        batch["contact"] = torch.rand(b, h) < 0.1
        batch["contact_mask"] = torch.ones(b, h, dtype=torch.bool)

    def step():
        loss, _ = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def plan_call(model: WorldModel):
    """One ``model.plan`` of one observation, one goal and 64 random candidates × H."""
    size = model.image_size
    obs, goal = torch.randn(3, size, size), torch.randn(3, size, size)
    candidates = torch.randn(64, model.cfg.horizon, 3) * 0.5
    return lambda: model.plan(obs, goal, candidates)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--presets", nargs="+", default=["tiny", "tiny-p"])
    p.add_argument("--runs", type=int, default=50, help="planning calls per preset")
    p.add_argument("--steps", type=int, default=5, help="training steps per timing")
    p.add_argument("--repeats", type=int, default=3, help="training timings per preset")
    args = p.parse_args()
    torch.manual_seed(0)
    runs = [preset(name) for name in args.presets]
    models = [WorldModel(run.model).eval() for run in runs]
    # Every preset's calls take turns, so that a load change on these shared cores hits all of them alike.
    plans = alternate_ms([plan_call(m) for m in models] + [plan_call(copy.deepcopy(m).to(torch.bfloat16)) for m in models], args.runs)
    steps = [training_step(WorldModel(run.model, loss=run.loss).train(), run) for run in runs]
    step_ms = alternate_ms([lambda step=step: [step() for _ in range(args.steps)] for step in steps], args.repeats)
    rows = [(name, run, sum(q.numel() for q in model.parameters()) / 1e6, plans[i], plans[len(runs) + i],
             1000 * args.steps * run.train.batch_size / step_ms[i])
            for i, (name, run, model) in enumerate(zip(args.presets, runs, models))]
    print(f"machine : {machine_line()}")
    print(f"planning: 1 observation + 1 goal, 64 candidates x H, encodings included, median of {args.runs}, the presets' calls alternated")
    print(f"training: forward/backward/AdamW on random tensors (no loader), median of {args.repeats} x {args.steps} steps, alternated")
    print()
    print(f"| preset | prompting | image | H | M | params (M) | plan 64 (ms) | plan 64 bf16 (ms) | bf16 ratio | train (samples/s) | plan ratio vs {args.presets[0]} | train ratio vs {args.presets[0]} |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    base = rows[0]
    for name, run, params, ms, bf16_ms, rate in rows:
        print(f"| {name} | {run.model.goal_prompting} | {run.model.encoder.image_size}/{run.model.encoder.patch_size} | {run.model.horizon} | "
              f"{run.data.counterfactuals + 1} | {params:.2f} | {ms:.1f} | {bf16_ms:.1f} | {bf16_ms / ms:.2f} | {rate:.1f} | "
              f"{ms / base[3]:.2f} | {rate / base[5]:.2f} |")


if __name__ == "__main__":
    main()
