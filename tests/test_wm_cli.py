"""`lwmnav train wm` → `lwmnav eval wm` end to end on a tiny synthetic dataset."""

import json

import pytest

from lwmnav.cli import main
from lwmnav.data.dataset import read_eval_samples
from lwmnav.data.synthetic import write_synthetic_dataset

TINY = [
    "--model.encoder.image-size", "32", "--model.encoder.width", "32", "--model.encoder.depth", "1", "--model.encoder.heads", "2",
    "--model.width", "32", "--model.heads", "2", "--model.ffn", "64", "--model.horizon", "8",
    "--model.predictor-layers", "1", "--model.discriminator-layers", "1", "--model.action-hidden", "32",
    "--data.counterfactuals", "3", "--train.batch-size", "8", "--train.workers", "0",
]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = write_synthetic_dataset(tmp_path_factory.mktemp("wm") / "ds", num_trajectories=24, length=40, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(root)]) == 0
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
    assert 0 <= m["acc5"] <= 1 and 0 <= m["acc3"] <= 1 and -1 <= m["spearman"] <= 1
    samples, meta = read_eval_samples(data / "eval_samples_h8.json")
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
