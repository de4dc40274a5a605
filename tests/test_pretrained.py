"""The shipped models (issue #37 item 1, lwmnav.pretrained): found by name, checked on load,
listed by `lwmnav pretrained`, stored as float16 and loaded back into float32."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import lwmnav.pretrained as pretrained
from lwmnav.arrival import read_rule
from lwmnav.cli import main
from lwmnav.config import ConfigError, from_dict
from lwmnav.models.registry import load_model, load_policy_model
from lwmnav.eval.calibrate import CalibrateArrivalConfig, calibrate_arrival
from lwmnav.navigate.specs import build_navigator
from lwmnav.pretrained import MANIFEST_FILE, SHIPPED_DIR, PretrainedError, resolve_run, verify
from lwmnav.pipeline import DemoConfig, load_preset
from lwmnav.pretrained.demo import demo_split
from lwmnav.runs import RunDir
from lwmnav.sim.generate import GenerateConfig, generate_dataset

NAMES = ["sim-bc", "sim-encoder", "sim-lwm", "sim-lwm-policy", "sim-nomad"]
BUDGET_BYTES = 30_000_000  # issue #37: all of them within 30 MB


@pytest.fixture
def shipped_copy(tmp_path, monkeypatch):
    """A copy of the shipped folders that a test may alter, found as pretrained/NAME."""
    root = tmp_path / "shipped"
    for name in ("sim-encoder", "sim-bc"):
        shutil.copytree(SHIPPED_DIR / name, root / name)
    monkeypatch.setattr(pretrained, "SHIPPED_DIR", root)
    pretrained.forget_verified()
    yield root
    pretrained.forget_verified()


def test_the_five_models_are_shipped_within_the_budget():
    assert pretrained.names() == NAMES
    total = 0
    for name in NAMES:
        manifest = verify(SHIPPED_DIR / name, force=True)
        files = manifest["files"]
        assert {"recipe.yaml", "metrics.json", "model.safetensors", "config.yaml"} <= set(files)
        total += sum(f["bytes"] for f in files.values())
        # every file of the folder is in its manifest (nothing unchecked is read)
        assert sorted(p.name for p in (SHIPPED_DIR / name).iterdir() if p.name != MANIFEST_FILE) == sorted(files)
    assert total <= BUDGET_BYTES
    assert {"arrival.json", "candidates.safetensors", "world_model.yaml"} <= set(pretrained.read_manifest(SHIPPED_DIR / "sim-lwm")["files"])


def test_names_resolve_to_the_shipped_folders(tmp_path, monkeypatch):
    assert resolve_run("pretrained/sim-lwm") == SHIPPED_DIR / "sim-lwm"
    assert resolve_run("pretrained:sim-bc") == SHIPPED_DIR / "sim-bc"
    assert RunDir("pretrained/sim-nomad").path == SHIPPED_DIR / "sim-nomad" and RunDir("pretrained/sim-nomad").shipped
    assert read_rule("pretrained/sim-lwm", "still_compatibility").threshold > 0  # readers of a path as given (label --stop)
    assert resolve_run("runs/demo/wm") == Path("runs/demo/wm")  # a plain path stays as given
    assert not RunDir("runs/demo/wm").shipped
    with pytest.raises(PretrainedError, match=r"no shipped model 'sim-lvm'; shipped: sim-bc, sim-encoder"):
        resolve_run("pretrained/sim-lvm")
    # a folder of that relative path in the working directory is what a path means
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pretrained" / "sim-lwm").mkdir(parents=True)
    assert resolve_run("pretrained/sim-lwm") == Path("pretrained/sim-lwm")
    assert resolve_run("pretrained:sim-lwm") == SHIPPED_DIR / "sim-lwm"
    # what a map or record written from a run says it was made with: the shipped model by its
    # name (its folder moves with the installation), any other folder by its absolute path
    assert pretrained.run_reference("pretrained:sim-lwm") == "pretrained:sim-lwm"
    assert pretrained.run_reference(SHIPPED_DIR / "sim-lwm") == "pretrained:sim-lwm"
    assert pretrained.run_reference("pretrained/sim-lwm") == str((tmp_path / "pretrained" / "sim-lwm").resolve())
    monkeypatch.chdir(tmp_path.parent)
    assert pretrained.run_reference("pretrained/sim-lwm") == "pretrained:sim-lwm"


def test_results_about_a_shipped_model_go_to_the_working_directory():
    run = RunDir("pretrained/sim-lwm")
    assert run.eval_file("wm") == Path("runs/pretrained/sim-lwm/eval_wm.json")
    assert run.labels_file("train_b") == Path("runs/pretrained/sim-lwm/labels_train_b.safetensors")
    with pytest.raises(PretrainedError, match="read-only.*copy its folder"):
        calibrate_arrival(CalibrateArrivalConfig(run="pretrained/sim-bc", dataset="runs/demo/data"))


def test_an_altered_byte_or_a_missing_file_is_a_clear_error(shipped_copy):
    assert RunDir("pretrained/sim-bc").path == shipped_copy / "sim-bc"  # the intact copy loads
    weights = shipped_copy / "sim-encoder" / "encoder.safetensors"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0x01
    weights.write_bytes(bytes(data))
    want = json.loads((shipped_copy / "sim-encoder" / MANIFEST_FILE).read_text())["files"]["encoder.safetensors"]
    with pytest.raises(PretrainedError, match=rf"encoder.safetensors: altered: .* expects {want['bytes']} bytes, sha256 {want['sha256']}"):
        RunDir("pretrained/sim-encoder")
    (shipped_copy / "sim-bc" / "arrival.json").unlink()
    pretrained.forget_verified()
    with pytest.raises(PretrainedError, match=r"sim-bc/arrival.json: missing; .*manifest.json lists it \(json"):
        build_navigator("reflex:bc:pretrained/sim-bc")
    with pytest.raises(PretrainedError, match="not a valid safetensors file"):
        bad = shipped_copy / "bad.safetensors"
        bad.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}      ")
        pretrained.check_format(bad, "safetensors")


def test_lwmnav_pretrained_lists_and_verifies(capsys):
    assert main(["pretrained"]) == 0
    out = capsys.readouterr().out
    for name in NAMES:
        assert f"\n{name}: " in out
    assert "eval wm (" in out and "ACC3" in out and "float16 storage vs float32" in out
    # the listing names each model's recipe: the command that trained it and the commit it ran
    import yaml

    training = yaml.safe_load((pretrained.SHIPPED_DIR / "sim-lwm" / pretrained.RECIPE_FILE).read_text())["training"]
    # the demo's command, or the recipe's that ran the demo's later stages on the seed it chose (demo_command)
    assert training["command"].startswith(("lwmnav demo --out runs/", "SEEDS=")) and f"trained: `{training['command']}`" in out
    assert training.get("demo_command", training["command"]).startswith("lwmnav demo --out runs/")
    assert main(["pretrained", "--verify", "sim-lwm"]) == 0
    assert "sim-lwm: 10 files match" in capsys.readouterr().out
    assert main(["pretrained", "sim-lvm"]) == 2
    entries = json.loads((main(["pretrained", "--json", "sim-bc"]), capsys.readouterr().out)[1])
    assert entries[0]["recipe"]["training"]["steps"] == 600 and entries[0]["metrics"]["nav"]["rows"]["BC + reflex"]["episodes"] == 200


def test_a_planner_from_the_shipped_world_model_acts_on_an_image():
    torch.set_num_threads(1)
    name, nav = build_navigator("planner:pretrained/sim-lwm")
    assert name == "planner:sim-lwm" and nav.arrival is not None  # with its arrival rule
    rng = np.random.default_rng(0)
    goal, view = (rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in range(2))
    nav.reset(goal)
    answer = nav.act(view)
    assert answer.waypoints.shape[1] == 3 and np.isfinite(answer.waypoints).all()
    _, nomad = build_navigator("nomad:pretrained:sim-nomad")
    nomad.reset(goal)
    assert np.isfinite(nomad.act(view).waypoints).all()


def test_float16_storage_loads_into_float32_models_with_its_parity_recorded():
    stored = load_file(str(SHIPPED_DIR / "sim-bc" / "model.safetensors"))
    assert {t.dtype for t in stored.values()} <= {torch.float16, torch.int64}
    model = load_policy_model("pretrained/sim-bc")
    assert {p.dtype for p in model.parameters()} == {torch.float32}
    state = model.state_dict()
    key = next(k for k, t in stored.items() if t.dtype == torch.float16)
    assert torch.equal(state[key], stored[key].float())
    assert next(load_model("pretrained/sim-lwm").parameters()).dtype == torch.float32
    for name in NAMES:
        parity = json.loads((SHIPPED_DIR / name / "metrics.json").read_text())["float16_parity"]
        assert parity["pairs"] == 64 and parity["inputs"].startswith("64 test-frame pairs of runs/demo/data")
    lwm = json.loads((SHIPPED_DIR / "sim-lwm" / "metrics.json").read_text())
    # float16 storage moves the planner's goal by well under a candidate step (0.2 m) on average
    assert lwm["float16_parity"]["goal_shift_m_mean"] < 0.1
    assert abs(lwm["eval_wm"]["metrics"]["pe"] - lwm["eval_wm"]["float32"]["pe"]) < 0.02


def test_the_pretrained_demo_regenerates_the_demo_test_split(tmp_path):
    gen = from_dict(GenerateConfig, {**load_preset("configs/sim/default.yaml"), "out": str(tmp_path / "data")})
    split = demo_split(gen, 0)
    # runs/demo/data/splits/ of the demo the models were trained in
    assert len(split.test) == 13 and split.test[:4] == ["w0000_t0000", "w0004_t0004", "w0006_t0006", "w0008_t0004"]
    assert (len(split.train_a), len(split.train_b)) == (122, 121)
    assert DemoConfig(pretrained=True).out == "runs/demo-pretrained" and DemoConfig().out == "runs/demo"
    with pytest.raises(ConfigError, match=r"`only` names trajectories outside the 1 worlds x 1 trajectories given: \['w0003_t0000'\]"):
        generate_dataset(GenerateConfig(out=str(tmp_path / "x"), worlds=1, trajectories=1, only=["w0003_t0000"]))
    assert not (tmp_path / "x").exists()


def test_the_build_reads_its_recipe_from_the_demo_it_packages(tmp_path):
    """The shipped models' recipe names the demo's own world-model preset, encoder family,
    command and commit (a demo run with another preset must not be described as tiny-p)."""
    import yaml

    from lwmnav.pretrained.build import demo_facts, model_description, training_of

    demo = tmp_path / "demo"
    (demo / "encoder").mkdir(parents=True)
    cfg = {**DemoConfig(wm_preset="configs/wm/tiny-p-correlation-soft.yaml").__dict__}
    (demo / "report.md").write_text(f"# lwmnav demo report\n\nConfig: `{json.dumps(cfg)}`\n")
    (demo / "encoder" / "encoder.yaml").write_text(yaml.safe_dump({"kind": "correlation", "soft_matches": True, "in_chans": 6}))
    summary = {"command": "lwmnav demo --steps-only True --wm-preset configs/wm/tiny-p-correlation-soft.yaml", "commit": "abc1234"}
    with pytest.raises(FileNotFoundError, match="data: no dataset manifest"):
        demo_facts(demo, summary)
    # the data's description comes from its manifest and split lists, not from the default preset
    from lwmnav.data.synthetic import write_synthetic_dataset
    from lwmnav.data.trajectory import MANIFEST_NAME

    write_synthetic_dataset(demo / "data", num_trajectories=6, length=20, image_size=(16, 16))
    assert main(["data", "split", "--dataset", str(demo / "data"), "--test-fraction", "0.2"]) == 0
    assert demo_facts(demo, summary)["data"] == ("runs/demo/data: synthetic dataset, 16 px; split by trajectory (seed 0): test 1, "
                                                 "half A 3, half B 2")
    manifest = yaml.safe_load((demo / "data" / MANIFEST_NAME).read_text())
    manifest["extra"]["generator"] = {"worlds": 3, "trajectories": 2, "length_m": 40.0, "image_size": [16, 16], "seed": 7,
                                      "held_out": False, "keyframe_spacing_m": 0.2}
    (demo / "data" / MANIFEST_NAME).write_text(yaml.safe_dump(manifest))
    facts = demo_facts(demo, summary)
    assert facts["data"] == ("runs/demo/data: `lwmnav sim generate` as the demo runs it (seed 7): 3 training worlds x 2 trajectories "
                             "x 40 m, 16 px, keyframes every 0.2 m; split by trajectory (seed 0): test 1, half A 3, half B 2")
    lwm = training_of("sim-lwm", facts)
    assert lwm["command"] == summary["command"] and lwm["commit"] == "abc1234"
    assert "train wm, configs/wm/tiny-p-correlation-soft.yaml, --wm-steps 1300" in lwm["stage"]
    assert "correlation with soft matches, in_chans 6" in training_of("sim-encoder", facts)["stage"]
    assert "pose-tiny.yaml, --encoder-steps 3000 with" in training_of("sim-encoder", facts)["stage"]
    # a demo from before --encoder-steps ran its preset's own steps
    del facts["config"]["encoder_steps"]
    assert "pose-tiny.yaml with the world model's" in training_of("sim-encoder", facts)["stage"]
    assert model_description("sim-lwm", facts).startswith("LWM world model (tiny-p-correlation-soft: correlation with soft matches encoder")
    # a stage an earlier sitting trained names that sitting's commit, and the demo's beside it
    from lwmnav.pretrained.build import recipe_of

    (demo / "wm").mkdir()
    (demo / "wm" / "summary.json").write_text(json.dumps({"steps": 1300, "total_steps": 1300, "commit": "0ldc0de", "seconds": 600}))
    recipe = recipe_of("sim-lwm", demo / "wm", {"float16": 1}, "feed123", facts, "python -m lwmnav.pretrained.build --demo x")
    assert recipe["training"]["commit"] == "0ldc0de" and recipe["training"]["demo_commit"] == "abc1234"
    assert recipe["training"]["wall_minutes"] == 10.0 and recipe["packaged"]["command"] == "python -m lwmnav.pretrained.build --demo x"
    assert recipe["training"]["seed"] == 0  # no config.yaml: the demo's seed
    # a recipe that chose among seeds and left the later stages to the demo: its command first, the demo's beside it
    chosen = recipe_of("sim-lwm", demo / "wm", {"float16": 1}, "feed123", facts, "build", made_by="SEEDS=\"0 1\" bash ship.sh")
    assert chosen["training"]["command"] == "SEEDS=\"0 1\" bash ship.sh" and chosen["training"]["demo_command"] == summary["command"]
    assert chosen["training"]["stage"] == recipe["training"]["stage"] and chosen["training"]["commit"] == "0ldc0de"
    assert recipe["data"] == facts["data"]
    (demo / "wm" / "config.yaml").write_text(yaml.safe_dump({"train": {"seed": 1}}))
    assert recipe_of("sim-lwm", demo / "wm", {"float16": 1}, "feed123", facts, "build")["training"]["seed"] == 1  # the run's own
    (demo / "wm" / "summary.json").write_text(json.dumps({"steps": 1300, "commit": "abc1234"}))
    recipe = recipe_of("sim-lwm", demo / "wm", {"float16": 1}, "feed123", facts, "build")
    assert recipe["training"]["commit"] == "abc1234" and "demo_commit" not in recipe["training"]
    # a run resumed across sittings: the time of every recorded sitting, and each one's threads
    sittings = [{"first_step": 0, "last_step": 600, "seconds": None},
                {"first_step": 600, "last_step": 1300, "seconds": 420.0, "torch_threads": 1, "processes": 1, "commit": "abc1234",
                 "cpu": "AMD EPYC 7B12"}]
    (demo / "wm" / "summary.json").write_text(json.dumps({"steps": 1300, "commit": "abc1234", "seconds": 420.0, "sittings": sittings}))
    training = recipe_of("sim-lwm", demo / "wm", {"float16": 1}, "feed123", facts, "build")["training"]
    assert training["wall_minutes"] == 7.0 and training["sittings"] == sittings
    assert training["machine"].startswith("2-core CPU, 2 sittings (steps 0-600: time not recorded; steps 600-1300: 7.0 min, 1 torch thread, AMD EPYC 7B12;")
    # NoMaD's recipe is its own run's: command from its config.yaml and arrival rule, commit from its summary.json
    from lwmnav.arrival import ArrivalRule, write_rule
    from lwmnav.pretrained.build import nomad_facts

    nomad = tmp_path / "nomad"
    nomad.mkdir()
    (nomad / "config.yaml").write_text(yaml.safe_dump({
        "data": {"dataset": "runs/demo/data", "mirror": 0.5},
        "model": {"context": {"goal_weights": "runs/demo/encoder/encoder.safetensors", "goal_kind": "correlation", "goal_soft_matches": True}},
        "train": {"out": "runs/nomad", "max_steps": 1000, "max_minutes": 0.0, "seed": 0, "checkpoint_every": 200}}))
    (nomad / "summary.json").write_text(json.dumps({"steps": 1000}))
    write_rule(nomad, ArrivalRule("distance_head", 3.5, calibration={"dataset": "runs/demo/data"}))
    with pytest.raises(FileNotFoundError, match="summary.json: no commit recorded"):
        nomad_facts(nomad)
    (nomad / "summary.json").write_text(json.dumps({"steps": 1000, "commit": "def5678"}))
    facts["nomad"] = nomad_facts(nomad)
    recipe = training_of("sim-nomad", facts)
    assert recipe["commit"] == "def5678"  # NoMaD's own run, not the demo's
    assert recipe["command"] == (
        "lwmnav train nomad --config configs/policy/nomad-tiny.yaml --data.dataset runs/demo/data --data.mirror 0.5 "
        "--model.context.goal-weights runs/demo/encoder/encoder.safetensors --model.context.goal-kind correlation "
        "--model.context.goal-soft-matches true --train.out runs/nomad --train.max-steps 1000 --train.max-minutes 0 --train.seed 0 "
        "--train.checkpoint-every 200; then lwmnav calibrate arrival --run runs/nomad --dataset runs/demo/data")
    assert "(correlation with soft matches); mirror 0.5" in recipe["stage"]
    (demo / "report.md").write_text("# an unfinished demo\n")
    with pytest.raises(FileNotFoundError, match="no `Config:` line"):
        demo_facts(demo, summary)


def test_nomads_benchmark_row_is_read_only_from_the_demos_benchmark(tmp_path):
    """NoMaD is not in the demo's benchmark: the build records its own eval nav row only when
    that run is the demo's benchmark (episodes, rules, worlds), and says which weights ran it."""
    from lwmnav.pretrained.build import nomad_nav

    config = {"episodes": {"count": 200, "seed": 0}, "camera": {"fov_deg": 90.0}, "controller": {}, "success": {"max_steps": 80},
              "route": {}, "worlds": 10, "first_world": 0, "held_out": True, "world": {}, "precision": "float32"}
    demo, nomad = tmp_path / "demo", tmp_path / "nomad"
    for folder in (demo / "nav", nomad / "nav"):
        folder.mkdir(parents=True)
    assert nomad_nav(nomad, demo) is None  # no row of its own: nothing recorded
    (demo / "nav" / "nav.json").write_text(json.dumps({"config": {**config, "navigators": ["oracle=oracle"]}}))
    row = {"sr": 0.24, "spl": 0.222, "episodes": 200, "stop_precision": 0.46, "early_stop_rate": 0.28, "final_distance_m": 3.6}

    def write(spec: str, **changed) -> None:
        (nomad / "nav" / "nav.json").write_text(json.dumps({"config": {**config, **changed, "navigators": [f"NoMaD + reflex={spec}"]},
                                                            "metrics": {"NoMaD + reflex": row}}))

    write("reflex:nomad:pretrained/sim-nomad:seed=0")
    got = nomad_nav(nomad, demo)
    assert got["rows"] == {"NoMaD + reflex": {k: row[k] for k in ("sr", "spl", "episodes", "stop_precision", "early_stop_rate")}}
    assert got["weights"] == "these float16-stored weights" and "200 episodes in held-out worlds 0-9, episode seed 0" in got["on"]
    write("reflex:nomad:runs/nomad:seed=0")
    assert nomad_nav(nomad, demo)["weights"] == "the float32 run these were stored from"
    write("reflex:nomad:runs/nomad:seed=0", episodes={"count": 200, "seed": 1}, held_out=False)
    with pytest.raises(ValueError, match=r"not the demo's benchmark .*: episodes, held_out differ"):
        nomad_nav(nomad, demo)
    (nomad / "nav" / "nav.json").write_text(json.dumps({"config": {**config, "navigators": ["x=reflex:nomad:runs/nomad"]},
                                                        "metrics": {"x": row}}))
    with pytest.raises(ValueError, match="no row 'NoMaD \\+ reflex'"):
        nomad_nav(nomad, demo)
    (demo / "nav" / "nav.json").unlink()
    write("reflex:nomad:runs/nomad:seed=0")
    with pytest.raises(FileNotFoundError, match="checked against the demo's benchmark"):
        nomad_nav(nomad, demo)
