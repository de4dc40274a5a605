"""`lwmnav train wm` → `lwmnav eval wm` end to end on a tiny synthetic dataset."""

import json

import pytest

from lwmnav.cli import main
from lwmnav.data.dataset import read_eval_samples
from lwmnav.data.synthetic import write_synthetic_dataset
from tiny import WM_FLAGS

TINY = WM_FLAGS


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = write_synthetic_dataset(tmp_path_factory.mktemp("wm") / "ds", num_trajectories=24, length=40, image_size=(32, 32))
    # Four test trajectories: a test sample's ACC distractors come from the others (one would leave ACC undefined).
    assert main(["data", "split", "--dataset", str(root), "--test-fraction", "0.15"]) == 0
    return root


def test_train_then_eval(data, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(run),
                 "--train.max-steps", "6", *TINY]) == 0
    assert "6/6 steps" in capsys.readouterr().out
    for f in ("model.safetensors", "world_model.yaml", "config.yaml", "candidates.safetensors", "tokenizer.safetensors"):
        assert (run / f).is_file(), f
    assert main(["eval", "wm", "--checkpoint", str(run), "--dataset", str(data), "--stride", "4", "--gap-min", "2"]) == 0
    out = capsys.readouterr().out
    assert "oracle (best in set)" in out and "ACC3" in out
    result = json.loads((run / "eval_wm.json").read_text())
    m = result["metrics"]
    for key in ("pe", "pe_random", "pe_prior", "pe_shuffled"):
        assert m["pe_oracle"] <= m[key]
    assert m["acc3_samples"] == m["acc5_samples"] == m["samples"]
    # ACC is a share of samples, and ACC5's candidates hold ACC3's: a sample right among 5 is right among 3
    for k in ("acc3", "acc5"):
        assert m[k] * m["samples"] == pytest.approx(round(m[k] * m["samples"]), abs=1e-6)
    assert m["acc5"] <= m["acc3"] and -1 <= m["spearman"] <= 1
    samples, meta = read_eval_samples(data / "eval_samples_test_h8.json")
    assert m["samples"] == len(samples) and meta["horizon"] == 8
    assert all(2 <= s.gap <= 8 for s in samples)
    # a second model is scored on the same, already written, sample list
    assert main(["eval", "wm", "--checkpoint", str(run), "--dataset", str(data), "--gap-min", "7", "--out", str(tmp_path / "again.json")]) == 0
    assert json.loads((tmp_path / "again.json").read_text())["metrics"]["pe"] == m["pe"]


def test_resume_and_bad_config(data, tmp_path, capsys):
    run = tmp_path / "run"
    base = ["train", "wm", "--data.dataset", str(data), "--train.out", str(run), *TINY]
    assert main(base + ["--train.max-steps", "4"]) == 0
    assert main(base + ["--train.max-steps", "4", "--train.resume", "true"]) == 0
    assert "4/4 steps" in capsys.readouterr().out
    assert main(base + ["--model.heads", "3"]) == 2
    assert "`width` must be divisible by `heads`" in capsys.readouterr().err
    assert main(["train", "wm", "--train.out", str(run)]) == 2
    assert "`data.dataset` must name a dataset folder" in capsys.readouterr().err


def test_errors_by_goal_bearing_bins_hand_computed():
    import numpy as np

    from lwmnav.eval.breakdowns import bearing_table, by_goal_bearing

    goals = np.array([[2.0, 0.1, 0.0], [1.0, -0.5, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [-1.0, -0.1, 0.0], [-1.0, 0.0, 0.0]])
    # bearings: 2.9°, 26.6°, 45° (the 45–90 bin), 90° (the 90–180 bin), 174.3°, 180° (the last bin keeps its top edge)
    rows = by_goal_bearing(goals, {"pe": [0.1, 0.3, 1.0, 2.0, 3.0, 5.0], "acc3": [1, 0, 1, 0, 0, 1]})
    assert [r["samples"] for r in rows] == [1, 1, 1, 3]
    assert rows[0]["pe"] == pytest.approx(0.1) and rows[1]["pe"] == pytest.approx(0.3)
    assert rows[3]["pe"] == pytest.approx(10 / 3) and rows[3]["acc3"] == pytest.approx(1 / 3)
    empty = by_goal_bearing(goals[:1], {"pe": [0.1]})
    assert empty[1] == {"bearing_deg": [15.0, 45.0], "samples": 0, "pe": None}
    table = bearing_table(rows, {"pe": "PE (m)", "acc3": "ACC3 (%)"})
    assert "| 90–180° | 3 | 3.333 | 33.3 |" in table and "| 0–15° | 1 | 0.100 | 100.0 |" in table
    assert "—" in bearing_table(empty, {"pe": "PE (m)"})


def test_snapshots_keep_the_weights_every_n_steps(data, tmp_path):
    from safetensors.torch import load_file

    from lwmnav.runs import RunDir

    run = tmp_path / "run"
    base = ["train", "wm", "--data.dataset", str(data), "--train.out", str(run), *TINY, "--train.max-steps", "4"]
    assert main(base + ["--train.snapshot-every", "2"]) == 0
    snapshots = RunDir(run).snapshots()
    assert list(snapshots) == [2, 4]
    final, last, first = (load_file(str(p)) for p in (run / "model.safetensors", snapshots[4], snapshots[2]))
    assert final.keys() == last.keys() and all((final[k] == last[k]).all() for k in final)
    assert any((first[k] != last[k]).any() for k in final)  # two optimiser steps apart
    # a new run in the folder drops the old run's snapshots with the rest of it
    assert main(base + ["--train.overwrite", "true"]) == 0
    assert RunDir(run).snapshots() == {}
