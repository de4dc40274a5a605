"""ONNX export and the torch-free ONNX Runtime navigator (issue #25): `lwmnav export onnx` on
tiny trained runs, the runtime against PyTorch, bad files, and `eval nav` with `onnx:` specs."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from lwmnav.cli import main
from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD, ImageConfig
from lwmnav.data.loader import fit_image as loader_fit_image
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.deploy.export import ExportOnnxConfig, PlannerGraph, export_onnx, to_onnx, with_metadata
from lwmnav.deploy.runtime import METADATA_KEY, DeployError, ExportInfo, OnnxNavigator, fit_image, open_session
from lwmnav.eval.episode import EvalNavConfig, eval_nav
from lwmnav.eval.navigators import OnnxRuntimeNavigator, build_navigator, prepare_image
from lwmnav.models.baselines.bc import BCConfig, BCPolicy, ContextEncoderConfig
from lwmnav.config import save_config
from lwmnav.models.encoders import EncoderConfig
from lwmnav.models.policy import LWMPolicy, PolicyConfig
from lwmnav.models.world_model import WorldModel, WorldModelConfig
from lwmnav.train.baselines import BCTrainRun, PolicyDataConfig, train_bc
from lwmnav.runs import RunDir
from lwmnav.train.trainer import MODEL_FILE, TrainConfig, save_weights

TINY = [
    "--model.encoder.image-size", "32", "--model.encoder.width", "32", "--model.encoder.depth", "1", "--model.encoder.heads", "2",
    "--model.width", "32", "--model.heads", "2", "--model.ffn", "64", "--model.horizon", "8",
    "--model.predictor-layers", "1", "--model.discriminator-layers", "1", "--model.action-hidden", "32",
    "--data.counterfactuals", "3", "--train.batch-size", "8", "--train.workers", "0",
]

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("deploy")
    data = write_synthetic_dataset(root / "ds", num_trajectories=24, length=40, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data)]) == 0
    wm = root / "wm"  # tiny-p: early fusion and the event head, λ = 1
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(wm),
                 "--train.max-steps", "4", *TINY]) == 0
    bc = root / "bc"
    context = ContextEncoderConfig(encoder=EncoderConfig(image_size=32, width=32, depth=1, heads=2), width=32, layers=1, heads=2, ffn=64)
    train_bc(BCTrainRun(data=PolicyDataConfig(dataset=str(data), gap_min=2, gap_max=10), model=BCConfig(context=context, hidden=64),
                        train=TrainConfig(out=str(bc), max_steps=2, batch_size=4, workers=0, lr=1e-3, checkpoint_every=100)))
    return data, wm, bc


@pytest.fixture(scope="module")
def planner_file(runs, tmp_path_factory):
    _, wm, _ = runs
    out = tmp_path_factory.mktemp("onnx") / "lwm.onnx"
    assert main(["export", "onnx", "--run", str(wm), "--out", str(out)]) == 0
    return out


def camera_images(n: int, seed: int = 0, shape=(45, 61, 3)) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(n)]


def test_exported_planner_scores_and_plans_as_pytorch(runs, planner_file):
    _, wm, _ = runs
    nav = OnnxNavigator(planner_file, intra_op_threads=1)
    info = nav.info
    assert (info.kind, info.model, info.image_size, info.contact_weight) == ("planner", "lwm", 32, 1.0)
    # the parity check ran on the run's own test frames, and recorded what it measured
    assert info.parity["inputs"].startswith("8 test-frame pairs of") and info.parity["argmax_agree"] == 8
    assert 0 <= info.parity["max_abs_diff"] <= 1e-4
    _, torch_nav = build_navigator(f"planner:{wm}")
    np.testing.assert_array_equal(info.candidates, torch_nav.candidates.numpy())
    goal, *views = camera_images(5)
    nav.reset(goal)
    torch_nav.reset(goal)
    for view in views:
        got, want = nav.act(view), torch_nav.act(view)
        scores = torch_nav.last_plan.scores.numpy()
        assert np.abs(nav.last_scores - scores).max() <= 1e-4
        assert nav.last_choice == (torch_nav.last_plan.index, torch_nav.last_plan.step)
        np.testing.assert_array_equal(got, want)  # the same candidate prefix, to the bit
    # the contact term is in the graph: compatibility alone scores differently
    c = torch_nav.model.score(prepare_image(views[0], 32), prepare_image(goal, 32), torch_nav.candidates).numpy()
    assert np.abs(nav.run(views[0]) - c).max() > 1e-2


def test_contact_weight_zero_exports_compatibility_alone(runs, tmp_path):
    _, wm, _ = runs
    out = tmp_path / "c.onnx"
    result = export_onnx(ExportOnnxConfig(run=str(wm), out=str(out), contact_weight=0.0, parity_samples=3))
    assert result["parity"]["pairs"] == 3
    nav = OnnxNavigator(out)
    assert nav.info.contact_weight == 0.0
    _, torch_nav = build_navigator(f"planner:{wm}")
    goal, view = camera_images(2, seed=3)
    nav.reset(goal)
    torch_nav.reset(goal)
    c = torch_nav.model.score(prepare_image(view, 32), prepare_image(goal, 32), torch_nav.candidates).numpy()
    assert np.abs(nav.run(view) - c).max() <= 1e-4


def test_exported_bc_gives_the_pytorch_waypoints(runs, tmp_path, capsys):
    _, _, bc = runs
    out = tmp_path / "bc.onnx"
    assert main(["export", "onnx", "--run", str(bc), "--out", str(out)]) == 0
    assert f"wrote {out} (bc waypoints, " in capsys.readouterr().out
    nav = OnnxNavigator(out)
    assert (nav.info.kind, nav.info.model) == ("waypoints", "bc")
    _, torch_nav = build_navigator(f"bc:{bc}")
    goal, *views = camera_images(3, seed=1)
    nav.reset(goal)
    torch_nav.reset(goal)
    for view in views:
        got, want = nav.act(view), torch_nav.act(view)
        assert got.shape == want.shape == (8, 3)
        assert np.abs(got - want).max() <= 1e-4


def test_exported_token_policy_decodes_as_pytorch(tmp_path):
    # A policy run folder as `train policy` leaves it (policy.yaml + weights); with these random
    # weights and token centres and [END] a little favoured, some of the views below end their
    # sequence with [END] at once and the others run to H.
    torch.manual_seed(0)
    cfg = PolicyConfig(encoder=EncoderConfig(image_size=32, width=32, depth=1, heads=2, in_chans=6), num_actions=16, horizon=8,
                       width=32, layers=1, heads=2, ffn=64)
    policy = LWMPolicy(cfg, torch.randn(16, 2) * 0.2).eval()
    with torch.no_grad():
        policy.head.bias[policy.end] += 0.1
    run = tmp_path / "policy"
    run.mkdir()
    save_config(cfg, RunDir(run).model_config_file("policy"))
    save_weights(policy, run / MODEL_FILE)
    out = tmp_path / "policy.onnx"
    result = export_onnx(ExportOnnxConfig(run=str(run), out=str(out), parity_samples=4))
    assert result["parity"]["inputs"] == "4 seeded random image pairs (no readable dataset)"
    nav = OnnxNavigator(out)
    assert (nav.info.kind, nav.info.model) == ("waypoints", "lwm_policy")
    _, torch_nav = build_navigator(f"policy:{run}")
    lengths = set()
    for goal, view in zip(camera_images(12, seed=5), camera_images(12, seed=6)):
        nav.reset(goal)
        torch_nav.reset(goal)
        got, want = nav.act(view), torch_nav.act(view)
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= 1e-4
        lengths.add(len(want))
    assert lengths == {1, 8}  # sequences that end early were decoded too


@pytest.mark.parametrize("prompting,encoder,event_head", [("none", "conv", False), ("cross_view", "conv", True),
                                                          ("early_fusion", "vit", True)])
def test_planner_graph_matches_selection_scores_for_every_goal_prompting(prompting, encoder, event_head):
    torch.manual_seed(0)
    cfg = WorldModelConfig(encoder=EncoderConfig(kind=encoder, image_size=32, patch_size=8, width=32, depth=1, heads=2),
                           goal_prompting=prompting, cross_view_layers=1, width=32, horizon=6, predictor_layers=2,
                           discriminator_layers=1, heads=2, ffn=64, action_hidden=32, event_head=event_head, contact_weight=0.5)
    model = WorldModel(cfg).eval()
    candidates = torch.randn(12, 6, 3) * 0.5
    weight = 0.5 if event_head else 0.0
    info = ExportInfo(kind="planner", model="lwm", image_size=32, crop_aspect=None, mean=IMAGENET_MEAN, std=IMAGENET_STD,
                      action_scale=cfg.action_scale, candidates=candidates.numpy())
    session, _ = open_session(with_metadata(to_onnx(PlannerGraph(model, candidates, weight, IMAGENET_MEAN, IMAGENET_STD), 32, 17), info))
    for obs, goal in zip(camera_images(3, seed=7, shape=(32, 32, 3)), camera_images(3, seed=8, shape=(32, 32, 3))):
        got = session.run(None, {"observation": obs, "goal": goal})[0]
        want = model.selection_scores(prepare_image(obs, 32), prepare_image(goal, 32), candidates).numpy()
        assert np.abs(got - want).max() <= 1e-4 and np.argmax(got) == np.argmax(want)


def test_runtime_fit_image_matches_the_training_loader():
    for shape, crop in (((45, 61, 3), None), ((48, 64, 3), 4 / 3), ((64, 40, 3), 4 / 3), ((32, 32, 3), None)):
        image = camera_images(1, shape=shape)[0]
        want = loader_fit_image(image, ImageConfig(size=(32, 32), crop_aspect=crop))
        np.testing.assert_array_equal(fit_image(image, 32, crop), want)


def test_runtime_module_imports_and_plans_without_torch(planner_file):
    script = f"""
import sys, importlib.abc
class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("torch is hidden")
sys.meta_path.insert(0, NoTorch())
import numpy as np
from lwmnav.deploy.runtime import OnnxNavigator
nav = OnnxNavigator({str(planner_file)!r}, intra_op_threads=1)
rng = np.random.default_rng(0)
nav.reset(rng.integers(0, 256, (40, 50, 3), dtype=np.uint8))
w = nav.act(rng.integers(0, 256, (40, 50, 3), dtype=np.uint8))
assert "torch" not in sys.modules
print(w.shape[1], nav.last_choice[1] + 1 == len(w))
"""
    env = {"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["3", "True"]
    # and torch really is hidden by that finder
    hidden = subprocess.run([sys.executable, "-c", script.split("import numpy")[0] + "import torch"], capture_output=True, text=True,
                            timeout=60, env=env)
    assert hidden.returncode != 0 and "torch is hidden" in hidden.stderr


def _rewrite_metadata(src: Path, dst: Path, change) -> Path:
    proto = onnx.load(str(src))
    entry = next(p for p in proto.metadata_props if p.key == METADATA_KEY)
    data = json.loads(entry.value)
    change(data)
    entry.value = json.dumps(data)
    onnx.save(proto, str(dst))
    return dst


def test_corrupt_and_mismatched_files_are_named_with_the_problem(planner_file, tmp_path):
    data = planner_file.read_bytes()
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(data[: len(data) // 3])
    with pytest.raises(DeployError, match=r"truncated\.onnx: not a readable ONNX model"):
        OnnxNavigator(truncated)
    proto = onnx.load(str(planner_file))
    del proto.metadata_props[:]
    bare = tmp_path / "bare.onnx"
    onnx.save(proto, str(bare))
    with pytest.raises(DeployError, match=r"bare\.onnx: no 'lwmnav' metadata: not a navigator written by `lwmnav export onnx`"):
        OnnxNavigator(bare)
    size = _rewrite_metadata(planner_file, tmp_path / "size.onnx", lambda d: d.update(image_size=48))
    with pytest.raises(DeployError, match=r"size\.onnx: graph input 'observation' is tensor\(uint8\) \[32, 32, 3\]; the metadata's image_size 48"):
        OnnxNavigator(size)
    fewer = _rewrite_metadata(planner_file, tmp_path / "fewer.onnx", lambda d: d.update(candidates=d["candidates"][:10]))
    with pytest.raises(DeployError, match=r"graph output 'scores' is \[\d+, 8\]; the metadata's candidate set needs \[M, H\] = \[10, 8\]"):
        OnnxNavigator(fewer)
    newer = _rewrite_metadata(planner_file, tmp_path / "newer.onnx", lambda d: d.update(format=99))
    with pytest.raises(DeployError, match="metadata format 99; this lwmnav reads format ≤ 1"):
        OnnxNavigator(newer)
    kind = _rewrite_metadata(planner_file, tmp_path / "kind.onnx", lambda d: d.update(kind="waypoints"))
    with pytest.raises(DeployError, match=r"graph outputs \['scores'\]; a waypoints graph returns \['waypoints'\] or \['waypoints', 'length'\]"):
        OnnxNavigator(kind)
    # through the command line: one line naming the file
    assert main(["eval", "nav", "--navigators", f"onnx:{truncated}", "--out", str(tmp_path / "nav")]) == 2
    with pytest.raises(FileNotFoundError, match="missing.onnx does not exist"):
        build_navigator(f"onnx:{tmp_path / 'missing.onnx'}")


def test_export_refuses_what_it_cannot_export_and_writes_nothing_without_parity(runs, tmp_path, monkeypatch, capsys):
    data, wm, _ = runs
    assert main(["export", "onnx", "--run", str(data), "--out", str(tmp_path / "x.onnx")]) == 2
    assert "takes an LWM world-model run" in capsys.readouterr().err
    assert main(["export", "onnx", "--run", str(wm)]) == 2
    assert "`run` and `out` are required" in capsys.readouterr().err
    # a graph that differs from PyTorch by 1e-3: refused with the difference, no file left behind
    import lwmnav.deploy.export as export

    real = export.exportable

    def shifted(run, contact_weight=None):
        exp = real(run, contact_weight)
        reference = exp.reference
        exp.reference = lambda obs, goal: reference(obs, goal) + 1e-3
        return exp

    monkeypatch.setattr(export, "exportable", shifted)
    out = tmp_path / "off.onnx"
    with pytest.raises(DeployError, match=r"parity check failed on 2 pairs: max \|ONNX − PyTorch\| score 0\.001 \(tolerance 0\.0001\)"):
        export_onnx(ExportOnnxConfig(run=str(wm), out=str(out), parity_samples=2))
    assert not out.exists() and not list(tmp_path.glob(".off.onnx*"))
    # with a looser tolerance the same graph passes
    export_onnx(ExportOnnxConfig(run=str(wm), out=str(out), parity_samples=2, tolerance=2e-3))
    assert out.is_file()


def test_eval_nav_runs_onnx_navigators_as_the_pytorch_planner(runs, planner_file, tmp_path):
    _, wm, _ = runs
    name, nav = build_navigator(f"fast=onnx:{planner_file}:threads=1")
    assert name == "fast" and isinstance(nav, OnnxRuntimeNavigator) and nav.session.get_session_options().intra_op_num_threads == 1
    cfg = EvalNavConfig(navigators=[f"planner:{wm}", f"onnx:{planner_file}"], episodes=2, worlds=1, image_size=32, min_m=2.0,
                        max_m=4.0, max_steps=4, maps=0, out=str(tmp_path / "nav"), progress=False)
    result = eval_nav(cfg)
    by_name = {}
    for r in result["records"]:
        by_name.setdefault(r["navigator"], []).append(r)
    assert sorted(by_name) == ["onnx:lwm", f"planner:{wm.name}"]
    # the same plans every step, so the same paths and outcomes
    for a, b in zip(by_name["onnx:lwm"], by_name[f"planner:{wm.name}"], strict=True):
        assert a["success"] == b["success"] and a["steps"] == b["steps"]
        np.testing.assert_allclose(a["path"], b["path"], atol=1e-9)
    with pytest.raises(Exception, match="threads must be an integer ≥ 1"):
        build_navigator(f"onnx:{planner_file}:threads=0")
