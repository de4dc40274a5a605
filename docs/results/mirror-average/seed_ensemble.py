"""A diagnostic beside the mirror-averaging study: `eval wm`'s metrics for the mean of several
world models' scores (an ensemble of training seeds), each optionally mirror-averaged, on one
dataset's test samples; the first run's candidates are scored. Whether a model's error is seed
variance (an ensemble removes it) or shared by every seed (it stays).
Usage: python docs/results/mirror-average/seed_ensemble.py DATASET plain|mirror RUN [RUN ...]"""

from __future__ import annotations

import json
import sys

from lwmnav.data.dataset import NavDataset
from lwmnav.eval.wm_metrics import EvalWMConfig, evaluate_world_model, standard_samples
from lwmnav.models.registry import load_scorer
from lwmnav.runs import RunDir


class SeedEnsemble:
    """The scoring interface of ``eval wm`` over several world models: the mean of their scores."""

    def __init__(self, models):
        self.models, self.cfg = models, models[0].cfg

    def __getattr__(self, name):
        return getattr(self.models[0], name)

    def score(self, obs, goal, candidates):
        return sum(m.score(obs, goal, candidates) for m in self.models) / len(self.models)

    def score_events(self, obs, goal, candidates):
        out = [m.score_events(obs, goal, candidates) for m in self.models]
        return sum(c for c, _ in out) / len(out), sum(p for _, p in out) / len(out)


def main(dataset: str, mode: str, runs: list[str]) -> None:
    models = []
    for run in runs:
        model, size = load_scorer(run)
        model.cfg.mirror_average = mode == "mirror"
        models.append(model)
    first = RunDir(runs[0])
    candidates, ds = first.candidates(), NavDataset(dataset)
    samples, _ = standard_samples(EvalWMConfig(checkpoint=runs[0], dataset=dataset), ds, candidates.horizon)
    m = evaluate_world_model(SeedEnsemble(models), candidates, ds, samples, first.image(size), "test", 16, 0, progress=False)
    print(json.dumps({"dataset": dataset, "mode": mode, "runs": runs, "pe": m["pe"], "pe_prior": m["pe_prior"], "acc3": m["acc3"],
                      "pe_by_goal_bearing": {f"{b['bearing_deg'][0]:g}-{b['bearing_deg'][1]:g}": b["pe"] for b in m["by_goal_bearing"]}}))


if __name__ == "__main__":
    if len(sys.argv) < 4 or sys.argv[2] not in ("plain", "mirror"):
        raise SystemExit(__doc__.rsplit("Usage: ", 1)[1])
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
