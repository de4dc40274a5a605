"""`lwmnav ablate`: a small grid trains, evaluates, writes Tables 3 and 4, shares and resumes cells."""

import csv
import json

import pytest
import yaml

from lwmnav.cli import main
from lwmnav.config import ConfigError
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.ablate import AblateConfig, MethodSpec

TINY = {
    "data": {"counterfactuals": 1},
    "model": {"encoder": {"kind": "conv", "image_size": 32, "patch_size": 8, "width": 32, "depth": 1, "heads": 2},
              "goal_prompting": "early_fusion", "width": 32, "heads": 2, "ffn": 64, "horizon": 8,
              "predictor_layers": 1, "discriminator_layers": 1, "action_hidden": 32},
    "train": {"batch_size": 8, "workers": 0, "epochs": 1, "checkpoint_every": 1000},
}


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = write_synthetic_dataset(tmp_path_factory.mktemp("abl") / "ds", num_trajectories=24, length=30, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(root)]) == 0
    return root


def test_two_cell_grid_writes_both_tables_and_resumes(data, tmp_path, capsys):
    preset = tmp_path / "tiny.yaml"
    preset.write_text(yaml.safe_dump(TINY))
    grid = {"dataset": str(data), "out": str(tmp_path / "abl"), "base": str(preset), "max_steps": 6,
            "m_values": [1, 2], "losses": ["mse_log"]}
    cfg_path = tmp_path / "grid.yaml"
    cfg_path.write_text(yaml.safe_dump(grid))
    assert main(["ablate", "--config", str(cfg_path)]) == 0
    out = tmp_path / "abl"
    printed = capsys.readouterr().out
    assert "Table 3" in printed and "Table 4" in printed
    # M = 2 with mse_log is the base preset itself: Table 4's cell is Table 3's, trained once
    cells = sorted(p.name for p in (out / "cells").iterdir())
    assert len(cells) == 2, cells
    summary = json.loads((out / "ablate.json").read_text())
    by_table = {(c["table"], c["label"]): c for c in summary["cells"]}
    assert by_table[("losses", "mse_log")]["folder"] == by_table[("counterfactuals", "2")]["folder"]
    assert by_table[("counterfactuals", "1")]["config"]["data"]["counterfactuals"] == 0
    assert summary["command"].startswith("lwmnav ablate --config")

    with open(out / "counterfactuals.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["M"] for r in rows] == ["1", "2"]
    for r, label in zip(rows, ["1", "2"]):
        metrics = by_table[("counterfactuals", label)]["evals"]["0"]["metrics"]
        assert float(r["PE (m)"]) == pytest.approx(metrics["pe"], abs=5e-4)
        assert r["steps"] == "6" and r["seed"] == "0"
        assert float(r["train min"]) == pytest.approx(by_table[("counterfactuals", label)]["train_wall_seconds"] / 60, abs=0.051)
    md = (out / "losses.md").read_text()
    assert "MSE with log (ours)" in md and "lwmnav ablate --config" in md and "prior PE" in md

    # A second call trains nothing: every cell is found finished
    stamps = {c: (out / "cells" / c / "model.safetensors").stat().st_mtime_ns for c in cells}
    assert main(["ablate", "--config", str(cfg_path)]) == 0
    assert stamps == {c: (out / "cells" / c / "model.safetensors").stat().st_mtime_ns for c in cells}


def test_method_rows_pretrained_encoder_and_eval_limit(data, tmp_path):
    preset = tmp_path / "tiny.yaml"
    preset.write_text(yaml.safe_dump(TINY))
    enc = tmp_path / "cv.yaml"
    enc.write_text(yaml.safe_dump({"encoder": {**TINY["model"]["encoder"], "in_chans": 6}, "pretrain": {"objective": "cross_view", "decoder_width": 32},
                                   "data": {"gap_max": 4}, "train": {"batch_size": 8, "workers": 0, "max_steps": 3}}))
    grid = {"dataset": str(data), "out": str(tmp_path / "abl"), "max_steps": 4, "encoders": {"cv": str(enc)},
            "methods": [{"name": "LWM tiny", "kind": "lwm", "config": str(preset), "eval_limit": 3},
                        {"name": "LWM tiny, pretrained", "kind": "lwm", "config": str(preset),
                         "overrides": {"model.encoder.weights": "${encoder.cv}"}}]}
    cfg_path = tmp_path / "grid.yaml"
    cfg_path.write_text(yaml.safe_dump(grid))
    assert main(["ablate", "--config", str(cfg_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "abl" / "methods.csv")))
    assert [r["method"] for r in rows] == ["LWM tiny", "LWM tiny, pretrained"]
    assert rows[0]["samples"] == "3" and int(rows[1]["samples"]) > 3
    summary = json.loads((tmp_path / "abl" / "ablate.json").read_text())
    weights = summary["cells"][1]["config"]["model"]["encoder"]["weights"]
    assert weights == str(tmp_path / "abl" / "encoders" / "cv" / "encoder.safetensors")

    # Tables 3/4 can start from a pretrained encoder without changing the Table 1 rows
    grid.update(base=str(preset), base_overrides={"model.encoder.weights": "${encoder.cv}"}, m_values=[2])
    cfg_path.write_text(yaml.safe_dump(grid))
    assert main(["ablate", "--config", str(cfg_path)]) == 0
    summary = json.loads((tmp_path / "abl" / "ablate.json").read_text())
    by = {(c["table"], c["label"]): c for c in summary["cells"]}
    assert by[("counterfactuals", "2")]["folder"] == by[("methods", "LWM tiny, pretrained")]["folder"]
    assert by[("methods", "LWM tiny")]["config"]["model"]["encoder"]["weights"] == ""

    grid["methods"][1]["overrides"]["model.encoder.weights"] = "${encoder.mae}"
    cfg_path.write_text(yaml.safe_dump(grid))
    assert main(["ablate", "--config", str(cfg_path)]) == 2  # names an encoder the grid does not pretrain


def test_config_errors():
    with pytest.raises(ConfigError, match="base"):
        AblateConfig(dataset="d", out="o", m_values=[1, 16])
    with pytest.raises(ConfigError, match="losses"):
        AblateConfig(dataset="d", out="o", base="b", losses=["l1"])
    with pytest.raises(ConfigError, match="nothing to run"):
        AblateConfig(dataset="d", out="o")
    with pytest.raises(ConfigError, match="name"):
        MethodSpec(config="x.yaml")
