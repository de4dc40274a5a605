"""Fixed seeds give fixed numbers: `eval wm` metrics and `eval nav` records on a small fixture.

The golden values were produced by :func:`golden_numbers` at commit 53ea6c0, before the
restructuring of issue #23 (losses without DDP knowledge, WorldModelOutput, data/samples.py,
one loader of run folders), and must come out the same after it. The fixture runs through the
command line only, whose flags both versions share, so the function runs unchanged on either:

    git worktree add /tmp/before 53ea6c0
    PYTHONPATH=/tmp/before/src .venv/bin/python tests/test_golden.py   # prints the numbers

Training runs single-threaded, so the numbers depend on the code, not on the machine's cores;
they are compared to 1e-6 (a different BLAS may move the last digits).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

WM_FLAGS = [
    "--model.encoder.image-size", "32", "--model.encoder.width", "32", "--model.encoder.depth", "1", "--model.encoder.heads", "2",
    "--model.width", "32", "--model.heads", "2", "--model.ffn", "64", "--model.horizon", "8",
    "--model.predictor-layers", "1", "--model.discriminator-layers", "1", "--model.action-hidden", "32",
    "--data.counterfactuals", "3", "--train.batch-size", "8", "--train.workers", "0", "--train.seed", "3",
]
WM_METRICS = ("pe", "oe", "pe_oracle", "pe_prior", "pe_random", "pe_shuffled", "acc3", "acc5", "spearman", "samples")
RECORD_FIELDS = ("navigator", "episode", "world_seed", "success", "steps", "spl", "path_length_m", "final_distance_m", "collisions",
                 "ssim", "path")


def golden_numbers(root: Path) -> dict:
    """Train a tiny world model (6 steps, seed 3) on a synthetic dataset, `eval wm` it, and
    run the oracle and its planner for 2 episodes of `eval nav`; the numbers to compare."""
    import torch

    from lwmnav.cli import main
    from lwmnav.data.synthetic import write_synthetic_dataset

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run(root, main, write_synthetic_dataset)
    finally:
        torch.set_num_threads(threads)


def _run(root: Path, main, write_synthetic_dataset) -> dict:
    data = write_synthetic_dataset(root / "ds", num_trajectories=24, length=40, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data), "--test-fraction", "0.15"]) == 0
    run = root / "wm"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(run),
                 "--train.max-steps", "6", *WM_FLAGS]) == 0
    assert main(["eval", "wm", "--checkpoint", str(run), "--dataset", str(data), "--stride", "4", "--gap-min", "2"]) == 0
    metrics = json.loads((run / "eval_wm.json").read_text())["metrics"]
    nav = root / "nav"
    assert main(["eval", "nav", "--navigators", f"oracle,planner:{run}", "--episodes", "2", "--worlds", "1", "--image-size", "32",
                 "--max-steps", "6", "--maps", "0", "--seed", "5", "--out", str(nav), "--progress", "false",
                 "--world.min-rooms", "3", "--world.max-rooms", "4",
                 # the numbers were fixed under the paper's rules, before STOP (issue #34)
                 "--success-rule", "reach", "--slide-on-contact", "true", "--min-m", "2", "--max-m", "8"]) == 0
    records = json.loads((nav / "nav.json").read_text())["records"]
    return {"wm": {k: metrics[k] for k in WM_METRICS},
            "nav": [{k: r[k] for k in RECORD_FIELDS} for r in records]}


# golden_numbers at 53ea6c0, before the #23 restructuring
GOLDEN: dict = {'wm': {'pe': 0.7639092906812694,
        'oe': 0.18575748089569832,
        'pe_oracle': 0.0025782400594719064,
        'pe_prior': 0.39962895785677394,
        'pe_random': 0.5161131095216839,
        'pe_shuffled': 0.7639092906812694,
        'acc3': 0.375,
        'acc5': 0.15,
        'spearman': -0.05996757225693945,
        'samples': 40},
 'nav': [{'navigator': 'oracle',
          'episode': 0,
          'world_seed': 1000000,
          'success': False,
          'steps': 6,
          'spl': 0.0,
          'path_length_m': 1.834932072548528,
          'final_distance_m': 1.8554100759862737,
          'collisions': 0,
          'ssim': 0.33186856404572124,
          'path': [[-2.2821, -0.3546, 0.0],
                   [-1.981, -0.3065, 0.3324],
                   [-1.6856, -0.2285, 0.1744],
                   [-1.3864, -0.1659, 0.2422],
                   [-1.0886, -0.0966, 0.213],
                   [-0.7902, -0.0303, 0.2255],
                   [-0.4921, 0.0374, 0.2203]]},
         {'navigator': 'oracle',
          'episode': 1,
          'world_seed': 1000000,
          'success': False,
          'steps': 6,
          'spl': 0.0,
          'path_length_m': 1.8706526813507198,
          'final_distance_m': 2.7525258220260302,
          'collisions': 0,
          'ssim': 0.1730796374254098,
          'path': [[8.5179, 5.3454, 1.5708],
                   [8.5179, 5.6511, 1.5708],
                   [8.5179, 5.9568, 1.5708],
                   [8.5179, 6.2625, 1.5708],
                   [8.5179, 6.5683, 1.5708],
                   [8.6081, 6.8741, 0.9756],
                   [8.8667, 7.0601, 0.2608]]},
         {'navigator': 'planner:wm',
          'episode': 0,
          'world_seed': 1000000,
          'success': False,
          'steps': 6,
          'spl': 0.0,
          'path_length_m': 0.6675536349473239,
          'final_distance_m': 3.0396120943157623,
          'collisions': 0,
          'ssim': 0.29427500327605693,
          'path': [[-2.2821, -0.3546, 0.0],
                   [-2.1709, -0.3546, 0.0],
                   [-2.0596, -0.3546, 0.0],
                   [-1.9483, -0.3546, 0.0],
                   [-1.8371, -0.3546, 0.0],
                   [-1.7258, -0.3546, 0.0],
                   [-1.6146, -0.3546, 0.0]]},
         {'navigator': 'planner:wm',
          'episode': 1,
          'world_seed': 1000000,
          'success': False,
          'steps': 6,
          'spl': 0.0,
          'path_length_m': 0.6675536349473212,
          'final_distance_m': 3.300368883885713,
          'collisions': 0,
          'ssim': 0.1714830425167798,
          'path': [[8.5179, 5.3454, 1.5708],
                   [8.5179, 5.4567, 1.5708],
                   [8.5179, 5.5679, 1.5708],
                   [8.5179, 5.6792, 1.5708],
                   [8.5179, 5.7904, 1.5708],
                   [8.5179, 5.9017, 1.5708],
                   [8.5179, 6.013, 1.5708]]}]}


@pytest.fixture(scope="module")
def numbers(tmp_path_factory):
    import os

    here = Path.cwd()
    os.chdir(Path(__file__).resolve().parents[1])  # the presets are read relative to the repository
    try:
        yield golden_numbers(tmp_path_factory.mktemp("golden"))
    finally:
        os.chdir(here)


def close(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(close(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return a == pytest.approx(b, rel=1e-6, abs=1e-6)
    return a == b


def test_eval_wm_metrics_are_the_golden_ones(numbers):
    assert close(numbers["wm"], GOLDEN["wm"]), numbers["wm"]


def test_eval_nav_records_are_the_golden_ones(numbers):
    assert [r["navigator"] for r in numbers["nav"]] == ["oracle", "oracle", "planner:wm", "planner:wm"]
    assert close(numbers["nav"], GOLDEN["nav"]), numbers["nav"]


def test_the_comparison_sees_a_changed_number():
    changed = json.loads(json.dumps(GOLDEN))
    changed["wm"]["pe"] += 1e-4
    changed["nav"][0]["path"][1][0] += 1e-3
    assert not close(changed["wm"], GOLDEN["wm"]) and not close(changed["nav"], GOLDEN["nav"])


if __name__ == "__main__":
    import tempfile

    print(json.dumps(golden_numbers(Path(tempfile.mkdtemp())), indent=1))
    sys.exit(0)
