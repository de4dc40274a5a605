"""Does averaging two world models' scores locate goals better than either alone? (issue #37, a lever
beyond the listed ones; no training.)

Each member scores every candidate step (C ≈ −log d, so the mean is the geometric mean of the
distances each model reads); their events' probabilities are averaged too. The candidates are the
first member's. Scored exactly as `lwmnav eval wm` scores one model, on the same sample list.
Usage: python docs/results/ensemble/offline.py DATASET OUT.json RUN [RUN ...]
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import context_of
from lwmnav.eval.wm_metrics import EvalWMConfig, evaluate_world_model, standard_samples
from lwmnav.io import atomic_write_json
from lwmnav.models.registry import load_scorer
from lwmnav.pretrained import resolve_run
from lwmnav.runs import RunDir


class MeanScorer:
    """The members' compatibilities (and event probabilities) averaged."""

    def __init__(self, members: list):
        self.members = members
        self.cfg = members[0].cfg  # what evaluate_world_model reads: the event head, the frame context
        for m in members[1:]:
            if context_of(m) != context_of(members[0]) or m.image_size != members[0].image_size:
                raise ValueError("the members differ in context frames or image size")

    def score(self, obs, goal, candidates):
        return torch.stack([m.score(obs, goal, candidates).float() for m in self.members]).mean(0)

    def score_events(self, obs, goal, candidates):
        out = [m.score_events(obs, goal, candidates) for m in self.members]
        return torch.stack([c.float() for c, _ in out]).mean(0), torch.stack([p.float() for _, p in out]).mean(0)


def main(dataset: str, out: str, runs: list[str]) -> None:
    torch.set_num_threads(1)
    members, sizes = zip(*(load_scorer(resolve_run(r)) for r in runs))
    run = RunDir(resolve_run(runs[0]))
    candidates = run.candidates()
    ds = NavDataset(dataset)
    samples, samples_path = standard_samples(EvalWMConfig(checkpoint=runs[0], dataset=dataset), ds, candidates.horizon)
    result = {"members": runs, "dataset": dataset, "samples_file": str(samples_path)}
    for name, scorer in ([(r, m) for r, m in zip(runs, members)] if len(runs) > 1 else []) + [("mean", MeanScorer(list(members)))]:
        m = evaluate_world_model(scorer, candidates, ds, samples, run.image(sizes[0]), progress=False)
        result[name] = {k: m[k] for k in ("pe", "pe_prior", "pe_median", "acc3", "acc5", "samples", "by_goal_bearing")}
        print(f"{name}: PE {m['pe']:.3f} m ({m['pe'] / m['pe_prior']:.2f}x prior {m['pe_prior']:.3f}), ACC3 {100 * m['acc3']:.1f} %", flush=True)
    atomic_write_json(Path(out), result)


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__.split("Usage: ")[1])
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
