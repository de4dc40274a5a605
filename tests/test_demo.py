"""`lwmnav demo` end to end on tiny presets: every stage runs, the report holds real numbers."""

import json

import yaml

from lwmnav.cli import main

ENCODER = {"kind": "conv", "image_size": 32, "patch_size": 8, "width": 32, "depth": 1, "heads": 2}


def test_demo_runs_every_stage_and_resumes(tmp_path, capsys):
    wm = {
        "data": {"counterfactuals": 3},
        "model": {"encoder": ENCODER, "goal_prompting": "early_fusion", "width": 32, "heads": 2, "ffn": 64, "horizon": 8,
                  "predictor_layers": 1, "discriminator_layers": 1, "action_hidden": 32},
        "train": {"max_steps": 4, "batch_size": 8, "workers": 0},
    }
    policy = {"model": {"encoder": {**ENCODER, "in_chans": 6}, "width": 32, "heads": 2, "ffn": 64, "layers": 1},
              "train": {"max_steps": 3, "batch_size": 8, "workers": 0}}
    bc = yaml.safe_load(open("configs/policy/bc-tiny.yaml"))
    bc["model"]["context"].update(encoder=ENCODER, width=32, layers=1, heads=2, ffn=64)
    bc["model"]["hidden"] = 32
    bc["train"].update(max_steps=3, batch_size=8, workers=0)
    encoder = yaml.safe_load(open("configs/encoder/pose-tiny.yaml"))
    encoder["train"].update(max_steps=3, batch_size=8, workers=0)
    sim = yaml.safe_load(open("configs/sim/tiny.yaml"))
    sim.update(trajectories=3, length_m=10.0)  # enough sequences in half A for 64 k-means centres
    for name, preset in (("wm", wm), ("policy", policy), ("bc", bc), ("sim", sim), ("encoder", encoder)):
        (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(preset))
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--sim-preset", str(tmp_path / "sim.yaml"), "--wm-preset", str(tmp_path / "wm.yaml"),
            "--encoder-preset", str(tmp_path / "encoder.yaml"),
            "--policy-preset", str(tmp_path / "policy.yaml"), "--bc-preset", str(tmp_path / "bc.yaml"), "--label-pairs", "40",
            "--grpo-steps", "2", "--encoder-steps", "0", "--wm-steps", "0", "--policy-steps", "0", "--nav-episodes", "2", "--nav-worlds", "1", "--nav-max-steps", "3"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for stage in ("[1/12] simulator dataset", "[3/12] encoder pretraining", "[4/12] world model", "[6/12] pseudo-labels",
                  "[8/12] GRPO", "[11/12] closed-loop navigation", "[12/12] report"):
        assert stage in text
    report = (out / "report.md").read_text()
    # the world model starts from the encoder the pretraining stage wrote, built from the wm preset's encoder
    assert yaml.safe_load((out / "encoder" / "encoder.yaml").read_text())["width"] == ENCODER["width"]
    pretrained = str(out / "encoder" / "encoder.safetensors")
    assert yaml.safe_load((out / "wm" / "config.yaml").read_text())["model"]["encoder"]["weights"] == pretrained
    assert yaml.safe_load((out / "policy" / "config.yaml").read_text())["model"]["encoder"]["weights"] == pretrained
    assert yaml.safe_load((out / "bc" / "config.yaml").read_text())["model"]["context"]["goal_weights"] == pretrained
    assert "Encoder pretrained on the relative pose" in report
    metrics = json.loads((out / "wm" / "eval_wm.json").read_text())["metrics"]
    assert f"{metrics['pe_oracle']:.3f}" in report
    quality = json.loads((out / "labels" / "labels_train_b.json").read_text())["quality"]
    assert f"PE {quality['pe']:.3f} m" in report
    policy_pe = json.loads((out / "policy-grpo" / "eval_policy.json").read_text())["metrics"]["pe"]
    assert f"| LWM policy + GRPO | {policy_pe:.3f} |" in report
    nav = json.loads((out / "nav" / "nav.json").read_text())
    learned = {"LWM policy + GRPO", "LWM planner", "BC"}
    assert set(nav["metrics"]) == {"oracle", *(f"{name} + reflex" for name in learned), "LWM planner + search + reflex",
                                   "blind + reflex", *(f"{name} (no vision)" for name in learned)}
    assert nav["config"]["floor"] == "blind + reflex" and nav["config"]["success"]["rule"] == "stop"
    assert "`blind + reflex` is the vision-free floor" in report
    # the benchmark comes first, under its rules, with the floor beside every row
    assert report.index("## Closed-loop navigation") < report.index("## Dataset")
    assert "| navigator | SR (%) | SR / floor |" in report and "| blind + reflex |" in report
    assert all(m["episodes"] == 2 for m in nav["metrics"].values())
    assert "SR (%) by shortest-path stratum" in report and "| LWM planner + reflex | " in report.split("by shortest-path stratum")[1]
    assert "straight episodes" in report and "| LWM planner (no vision) |" in report
    # the arrival decisions were calibrated on the test split's pairs, and the labels hold STOP where the world model said so
    for run in ("wm", "bc"):
        rule = json.loads((out / run / "arrival.json").read_text())
        assert rule["calibration"]["split"] == "test" and rule["calibration"]["pairs"] > 0
    assert "stop_labels" in json.loads((out / "labels" / "labels_train_b.json").read_text())
    # summary.json, which the README's results table is made from
    summary = json.loads((out / "summary.json").read_text())
    assert summary["nav"]["floor"] == "blind + reflex" and summary["world_model"]["pe"] == metrics["pe"]
    assert summary["nav"]["metrics"] == nav["metrics"] and summary["command"].startswith("lwmnav demo --out")
    # the diagnosis: SR / SPL / contact by goal class and the failure taxonomy, for every navigator
    diagnosis = report.split("Goal in line of sight at the start")[1]
    for name, failures in nav["failures"].items():
        assert f"| {name} | {failures['failed']} | {failures['early_stop']} | {failures['pinned']} |" in diagnosis
        assert failures["failed"] == sum(not r["success"] for r in nav["records"] if r["navigator"] == name)
    assert nav["by_sight"]["oracle"]["all"]["episodes"] == 2
    assert "](nav/maps/episode_000.png)" in report and (out / "nav" / "maps" / "episode_000.png").is_file()
    figures = {p.name for p in (out / "report").glob("*.png")}
    assert {"surface_wm.png", "candidates_wm.png", "plans_wm.png", "curves_policy-grpo.png"} <= figures
    assert "report/report.html" in report
    # a second run skips the finished stages and writes the same numbers
    assert main(argv) == 0
    assert "trained already, skipped" in capsys.readouterr().out
    assert f"{metrics['pe']:.3f}" in (out / "report.md").read_text()


def test_the_demo_records_the_commit_it_started_from(tmp_path):
    """A long demo's summary names the code that ran: the commit checked out at its start, not at its end."""
    import subprocess

    from lwmnav.pipeline import Demo, DemoConfig

    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    demo = Demo(DemoConfig(out=str(tmp_path / "demo")))
    assert demo.commit == head and len(head) >= 7
