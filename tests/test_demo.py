"""`lwmnav demo` end to end on tiny presets: every stage runs, the report holds real numbers."""

import json

import yaml

from lwmnav.cli import main


def test_demo_runs_every_stage_and_resumes(tmp_path, capsys):
    wm = {
        "data": {"counterfactuals": 3},
        "model": {"encoder": {"kind": "conv", "image_size": 32, "patch_size": 8, "width": 32, "depth": 1, "heads": 2},
                  "goal_prompting": "early_fusion", "width": 32, "heads": 2, "ffn": 64, "horizon": 8,
                  "predictor_layers": 1, "discriminator_layers": 1, "action_hidden": 32},
        "train": {"max_steps": 4, "batch_size": 8, "workers": 0},
    }
    (tmp_path / "wm.yaml").write_text(yaml.safe_dump(wm))
    sim = yaml.safe_load(open("configs/sim/tiny.yaml"))
    sim.update(trajectories=3, length_m=10.0)  # enough sequences in half A for 64 k-means centres
    (tmp_path / "sim.yaml").write_text(yaml.safe_dump(sim))
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--sim-preset", str(tmp_path / "sim.yaml"), "--wm-preset", str(tmp_path / "wm.yaml")]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for stage in ("[1/5] simulator dataset", "[3/5] world model", "[4/5] planning metrics", "[5/5] report"):
        assert stage in text
    report = (out / "report.md").read_text()
    metrics = json.loads((out / "wm" / "eval_wm.json").read_text())["metrics"]
    assert f"{metrics['pe_oracle']:.3f}" in report and "Not yet available" in report
    assert "closed-loop navigation" in report
    # a second run skips the finished stages and writes the same numbers
    assert main(argv) == 0
    assert "trained already, skipped" in capsys.readouterr().out
    assert f"{metrics['pe']:.3f}" in (out / "report.md").read_text()
