"""World-model speed of the working tree against an earlier commit, in one run.

The machine's speed drifts by 2× within an hour, so a latency change is only measurable
against its baseline timed alongside: this script takes `src/lwmnav/models/world_model.py`
at REVISION (everything else from the working tree), builds both models with the same seed
and weights, checks that they give the same scores, and alternates their timed calls.

Rows: planning (one observation and one goal, 64 candidates × H, both encodings included)
in float32 and bfloat16, and training steps (forward + backward + AdamW on random tensors, the
training loss: `bench_world_model.training_step`).

    .venv/bin/python benchmarks/bench_wm_revision.py [--revision HEAD] [--presets tiny-p tiny]
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
from bench_world_model import preset, training_step
from common import alternate_ms, machine_line

from lwmnav.models.world_model import WorldModel, WorldModelOutput

ROOT = Path(__file__).resolve().parents[1]
MODEL_FILE = "src/lwmnav/models/world_model.py"


def model_class_at(revision: str):
    source = subprocess.run(["git", "show", f"{revision}:{MODEL_FILE}"], cwd=ROOT, capture_output=True, text=True)
    if source.returncode:
        sys.exit(f"cannot read {MODEL_FILE} at {revision!r}: {source.stderr.strip()}")
    path = Path(tempfile.mkdtemp()) / "world_model_at_revision.py"
    path.write_text(source.stdout)
    spec = importlib.util.spec_from_file_location("world_model_at_revision", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    if hasattr(module, "WorldModelOutput"):
        return module.WorldModel

    class ScoresAsOutput(module.WorldModel):
        """Before WorldModelOutput, forward returned C alone (or a tuple); the training loss reads ``.scores``."""

        def forward(self, *args, **kwargs):
            out = super().forward(*args, **kwargs)
            return out if isinstance(out, tuple) else WorldModelOutput(out)

    return ScoresAsOutput


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--revision", default="HEAD", help="the commit to compare with (git rev)")
    p.add_argument("--presets", nargs="+", default=["tiny-p", "tiny"])
    p.add_argument("--runs", type=int, default=60, help="timed planning calls per model")
    p.add_argument("--train-runs", type=int, default=8, help="timed training steps per model")
    args = p.parse_args()
    baseline_class = model_class_at(args.revision)
    rows = []
    for name in args.presets:
        run = preset(name)
        torch.manual_seed(0)
        base = baseline_class(run.model).eval()
        torch.manual_seed(0)
        new = WorldModel(run.model).eval()
        new.load_state_dict(base.state_dict())
        size, h = run.model.encoder.image_size, run.model.horizon
        gen = torch.Generator().manual_seed(0)
        obs, goal = torch.randn(3, size, size, generator=gen), torch.randn(3, size, size, generator=gen)
        cand = torch.randn(64, h, 3, generator=gen) * 0.5
        diff = (base.score(obs, goal, cand) - new.score(obs, goal, cand)).abs().max().item()
        for label, dtype in (("plan 64, float32", torch.float32), ("plan 64, bfloat16", torch.bfloat16)):
            b, n = copy.deepcopy(base).to(dtype), copy.deepcopy(new).to(dtype)
            ms = alternate_ms([lambda: b.plan(obs, goal, cand), lambda: n.plan(obs, goal, cand)], args.runs)
            rows.append((name, label, *ms, diff))
        b, n = copy.deepcopy(base).train(), copy.deepcopy(new).train()
        ms = alternate_ms([training_step(b, run), training_step(n, run)], args.train_runs)
        rows.append((name, f"train step (batch {run.train.batch_size}, M {run.data.counterfactuals + 1})", *ms, diff))
    print(f"machine : {machine_line()}")
    print(f"compare : {MODEL_FILE} at {args.revision} vs the working tree; same weights; calls alternated; medians of {args.runs} (plan) / {args.train_runs} (train)")
    print()
    print(f"| preset | what | {args.revision} (ms) | working tree (ms) | ratio | max score difference |")
    print("|---|---|---|---|---|---|")
    for name, label, old_ms, new_ms, diff in rows:
        print(f"| {name} | {label} | {old_ms:.1f} | {new_ms:.1f} | {new_ms / old_ms:.2f} | {diff:.1e} |")


if __name__ == "__main__":
    main()
