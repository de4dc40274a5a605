"""ONNX export and the torch-free ONNX Runtime navigator (issue #25): `lwmnav export onnx` on
tiny trained runs, the runtime against PyTorch, bad files, `eval nav` with `onnx:` specs, the
int8 export (`--quantize int8`) with its measured agreement and PE, and NoMaD's export with its
diffusion steps unrolled and the noise as an input (issue #36)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from lwmnav.arrival import read_rule
from lwmnav.cli import main
from lwmnav.data.loader import IMAGENET_MEAN, IMAGENET_STD, ImageConfig
from lwmnav.data.loader import fit_image as loader_fit_image
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.eval.exported import evaluate_planner_file
from lwmnav.deploy.export import (ExportOnnxConfig, PlannerGraph, export_onnx, exportable, graph_outputs, median_step_m, parity_noise,
                                  parity_pairs, plan_agreement, reference_outputs, to_onnx, with_metadata)
from lwmnav.deploy.runtime import METADATA_KEY, DeployError, ExportInfo, fit_image, open_session
from lwmnav.navigate.onnx import OnnxNavigator
from lwmnav.eval.benchmark import CameraConfig, EvalNavConfig, SuccessConfig, eval_nav
from lwmnav.sim.episodes import EpisodeConfig
from lwmnav.navigate.specs import build_navigator
from lwmnav.navigate.learned import prepare_image
from lwmnav.models.baselines import NoMaDConfig
from lwmnav.models.baselines.bc import BCConfig, ContextEncoderConfig
from lwmnav.config import ConfigError, save_config
from lwmnav.models.encoders import EncoderConfig
from lwmnav.models.policy import LWMPolicy, PolicyConfig
from lwmnav.models.world_model import WorldModel, WorldModelConfig
from lwmnav.models.registry import load_policy_model
from lwmnav.navigate.learned import PolicyNavigator
from lwmnav.train.baselines import BCTrainRun, ActionDataConfig, NoMaDTrainRun, train_bc, train_nomad
from lwmnav.runs import RunDir
from lwmnav.train.trainer import MODEL_FILE, TrainConfig, save_weights
from tiny import WM_FLAGS

TINY = WM_FLAGS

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
    train_bc(BCTrainRun(data=ActionDataConfig(dataset=str(data), gap_min=2, gap_max=10), model=BCConfig(context=context, hidden=64),
                        train=TrainConfig(out=str(bc), max_steps=2, batch_size=4, workers=0, lr=1e-3, checkpoint_every=100)))
    return data, wm, bc


@pytest.fixture(scope="module")
def planner_file(runs, tmp_path_factory):
    _, wm, _ = runs
    out = tmp_path_factory.mktemp("onnx") / "lwm.onnx"
    assert main(["export", "onnx", "--run", str(wm), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def int8_file(runs, tmp_path_factory):
    _, wm, _ = runs
    out = tmp_path_factory.mktemp("onnx8") / "lwm-int8.onnx"
    assert main(["export", "onnx", "--run", str(wm), "--out", str(out), "--quantize", "int8"]) == 0
    return out


def camera_images(n: int, seed: int = 0, shape=(45, 61, 3)) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(n)]


def test_exported_planner_scores_and_plans_as_pytorch(runs, planner_file):
    _, wm, _ = runs
    nav = OnnxNavigator(planner_file, intra_op_threads=1)
    info = nav.info
    assert (info.kind, info.model, info.image_size, info.contact_weight) == ("planner", "lwm", 32, 1.0)
    # a float32 file stays metadata format 1, which runtimes older than int8 files read
    assert (nav.precision, nav.quantized, info.format, info.quantization) == ("float32", False, 1, {})
    # the parity check ran on the run's own test frames, and recorded what it measured
    assert info.parity["inputs"].startswith("8 test-frame pairs of") and info.parity["argmax_agree"] == 8
    assert 0 <= info.parity["max_abs_diff"] <= 1e-4
    _, torch_nav = build_navigator(f"planner:{wm}")
    np.testing.assert_array_equal(info.candidates, torch_nav.candidates.numpy())
    goal, *views = camera_images(5)
    nav.reset(goal)
    torch_nav.reset(goal)
    for view in views:
        got, want = nav.act(view).waypoints, torch_nav.act(view).waypoints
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
        got, want = nav.act(view).waypoints, torch_nav.act(view).waypoints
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
        got, want = nav.act(view).waypoints, torch_nav.act(view).waypoints
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= 1e-4
        lengths.add(len(want))
    assert lengths == {1, 8}  # sequences that end early were decoded too


@pytest.mark.parametrize("prompting,encoder,event_head,mirror", [("none", "conv", False, False), ("cross_view", "conv", True, False),
                                                                 ("early_fusion", "vit", True, False), ("early_fusion", "correlation", True, False),
                                                                 ("early_fusion", "correlation", True, True), ("none", "conv", False, True)])
def test_planner_graph_matches_selection_scores_for_every_goal_prompting(prompting, encoder, event_head, mirror):
    torch.manual_seed(0)
    cfg = WorldModelConfig(encoder=EncoderConfig(kind=encoder, image_size=32, patch_size=8, width=32, depth=1, heads=2),
                           goal_prompting=prompting, cross_view_layers=1, width=32, horizon=6, predictor_layers=2,
                           discriminator_layers=1, heads=2, ffn=64, action_hidden=32, event_head=event_head, contact_weight=0.5,
                           mirror_average=mirror)
    model = WorldModel(cfg).eval()
    candidates = torch.randn(12, 6, 3) * 0.5
    weight = 0.5 if event_head else 0.0
    info = ExportInfo(kind="planner", model="lwm", image_size=32, crop_aspect=None, mean=IMAGENET_MEAN, std=IMAGENET_STD,
                      action_scale=cfg.action_scale, candidates=candidates.numpy(),
                      arrival={"signal": "still_compatibility", "threshold": 1.0, "consecutive": 1})
    graph = PlannerGraph(model, candidates, weight, IMAGENET_MEAN, IMAGENET_STD, still=True)
    session, _ = open_session(with_metadata(to_onnx(graph, 32, 17), info))
    for obs, goal in zip(camera_images(3, seed=7, shape=(32, 32, 3)), camera_images(3, seed=8, shape=(32, 32, 3))):
        got, still = session.run(None, {"observation": obs, "goal": goal})
        o, g = prepare_image(obs, 32), prepare_image(goal, 32)
        want = model.selection_scores(o, g, candidates).numpy()
        assert np.abs(got - want).max() <= 1e-4 and np.argmax(got) == np.argmax(want)
        assert abs(float(still[0]) - float(model.still_distance(o[None], g[None])[0])) <= 1e-4


def test_runtime_fit_image_matches_the_training_loader():
    for shape, crop in (((45, 61, 3), None), ((48, 64, 3), 4 / 3), ((64, 40, 3), 4 / 3), ((32, 32, 3), None)):
        image = camera_images(1, shape=shape)[0]
        want = loader_fit_image(image, ImageConfig(size=(32, 32), crop_aspect=crop))
        np.testing.assert_array_equal(fit_image(image, 32, crop), want)


@pytest.mark.parametrize("which", ["planner_file", "int8_file"])
def test_runtime_and_reflex_import_and_plan_without_torch(which, request):
    planner_file = request.getfixturevalue(which)
    script = f"""
import sys, importlib.abc
class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("torch is hidden")
sys.meta_path.insert(0, NoTorch())
import numpy as np
from lwmnav.navigate.reflex import BumperReflex
from lwmnav.navigate.onnx import OnnxNavigator
nav = OnnxNavigator({str(planner_file)!r}, intra_op_threads=1)
rng = np.random.default_rng(0)
nav.reset(rng.integers(0, 256, (40, 50, 3), dtype=np.uint8))
view = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
w = nav.act(view).waypoints
# the robot-side reflex around it: one escape after a bumped step, then the planner's own answer
reflex = BumperReflex(nav)
reflex.reset(rng.integers(0, 256, (40, 50, 3), dtype=np.uint8))
reflex.sense_contact(0.0)
escape = reflex.act(view).waypoints
again = reflex.act(view).waypoints
assert "torch" not in sys.modules
print(w.shape[1], nav.last_choice[1] + 1 == len(w), len(escape), round(float(np.hypot(*escape[0, :2])), 3),
      round(abs(float(np.degrees(escape[0, 2])))), len(again) == nav.last_choice[1] + 1, reflex.escapes)
"""
    env = {"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["3", "True", "1", "0.4", "110", "True", "1"]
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
    with pytest.raises(DeployError, match="metadata format 99; this lwmnav reads format ≤ 3"):
        OnnxNavigator(newer)
    kind = _rewrite_metadata(planner_file, tmp_path / "kind.onnx", lambda d: d.update(kind="waypoints"))
    with pytest.raises(DeployError, match=r"graph outputs \['scores'\]; a waypoints graph returns \['waypoints'\] or \['waypoints', 'length'\]"):
        OnnxNavigator(kind)
    # through the command line: one line naming the file
    assert main(["eval", "nav", "--navigators", f"onnx:{truncated}", "--out", str(tmp_path / "nav")]) == 2
    with pytest.raises(FileNotFoundError, match="missing.onnx does not exist"):
        build_navigator(f"onnx:{tmp_path / 'missing.onnx'}")


def shift_reference(monkeypatch, offset: float) -> None:
    """Make export's PyTorch reference differ from the graph it exports by ``offset``."""
    import lwmnav.deploy.export as export

    real = export.exportable

    def shifted(run, contact_weight=None):
        exp = real(run, contact_weight)
        reference = exp.reference
        exp.reference = lambda *inputs: reference(*inputs) + offset
        return exp

    monkeypatch.setattr(export, "exportable", shifted)


def test_export_refuses_what_it_cannot_export_and_writes_nothing_without_parity(runs, tmp_path, monkeypatch, capsys):
    data, wm, _ = runs
    assert main(["export", "onnx", "--run", str(data), "--out", str(tmp_path / "x.onnx")]) == 2
    assert "takes an LWM world-model run" in capsys.readouterr().err
    assert main(["export", "onnx", "--run", str(wm)]) == 2
    assert "`run` and `out` are required" in capsys.readouterr().err
    # a graph that differs from PyTorch by 1e-3: refused with the difference, no file left behind
    shift_reference(monkeypatch, 1e-3)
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
    assert name == "fast" and isinstance(nav, OnnxNavigator) and nav.session.get_session_options().intra_op_num_threads == 1
    cfg = EvalNavConfig(navigators=[f"planner:{wm}", f"onnx:{planner_file}"], worlds=1, maps=0, out=str(tmp_path / "nav"), progress=False, episodes=EpisodeConfig(count=2, min_m=2.0, max_m=4.0), camera=CameraConfig(image_size=32), success=SuccessConfig(max_steps=4))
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


# ---------------------------------------------------------------------------------------
# --quantize int8


def test_int8_export_is_marked_quantised_and_records_what_it_measured(runs, planner_file, int8_file, capsys):
    _, wm, _ = runs
    nav = OnnxNavigator(int8_file, intra_op_threads=1)
    info = nav.info
    assert (nav.precision, nav.quantized, info.format) == ("int8", True, 2)
    assert info.quantization["op_types"] == ["MatMul"]
    # the graph really is quantised: integer matrix products, fewer bytes than the float32 file
    ops = {n.op_type for n in onnx.load(str(int8_file)).graph.node}
    assert {"MatMulInteger", "DynamicQuantizeLinear"} <= ops and "ConvInteger" not in ops
    assert int8_file.stat().st_size < planner_file.stat().st_size
    # the float32 graph passed its 1e-4 parity check first, on the same 64 pairs
    assert info.parity["pairs"] == 64 and info.parity["max_abs_diff"] <= 1e-4
    a = info.quantization["agreement"]
    assert a["inputs"].startswith("64 test-frame pairs of") and a["pairs"] == 64
    assert a["median_step_m"] == pytest.approx(median_step_m(info.candidates))
    assert a["max_goal_shift_m"] == pytest.approx(a["median_step_m"] / 2) and a["goal_shift_m_mean"] <= a["max_goal_shift_m"]
    # the recorded numbers are what the file gives against PyTorch float32 on those pairs, via the runtime
    _, torch_nav = build_navigator(f"planner:{wm}")
    got, want = [], []
    for obs, goal in parity_pairs(wm, "", 64, 0, 32)[0]:
        nav.reset(goal)
        torch_nav.reset(goal)
        got.append(nav.run(obs))
        torch_nav.act(obs)
        want.append(torch_nav.last_plan.scores.numpy())
    again = plan_agreement(got, want, info.candidates)
    for key in ("max_abs_diff", "median_abs_diff", "argmax_agree", "goal_shift_m_mean", "goal_shift_m_max"):
        assert a[key] == pytest.approx(again[key], abs=1e-6), key
    assert a["argmax_agree_share"] == a["argmax_agree"] / 64


def test_int8_scores_stay_close_to_float32_but_not_within_its_tolerance(planner_file, int8_file):
    f32, int8 = OnnxNavigator(planner_file), OnnxNavigator(int8_file)
    goal, *views = camera_images(6, seed=11)
    f32.reset(goal)
    int8.reset(goal)
    worst = 0.0
    for view in views:
        a, b = f32.run(view), int8.run(view)
        # within 1 % of the range the scores span (measured: about 0.3 %)
        assert np.abs(a - b).max() <= 0.01 * (a.max() - a.min())
        worst = max(worst, float(np.abs(a - b).max()))
        w = int8.act(view).waypoints
        i, j = int8.last_choice
        np.testing.assert_array_equal(w, int8.info.candidates[i, : j + 1])
    assert worst > 1e-4  # what the float32 parity check would have refused


def test_plan_agreement_counts_plans_and_measures_the_goal_shift():
    candidates = np.zeros((3, 2, 3), dtype=np.float32)
    candidates[0] = [[1, 0, 0], [2, 0, 0]]
    candidates[1] = [[1, 0, 0], [2, 0, 0]]  # the same poses as candidate 0
    candidates[2] = [[0, 1, 0], [0, 4, 0]]
    def scores(i, j, bump=0.0):
        s = np.zeros((3, 2), dtype=np.float32)
        s[i, j] = 1.0 + bump
        return s
    want = [scores(0, 1), scores(0, 1), scores(2, 0), scores(2, 1)]
    got = [scores(0, 1, 0.5), scores(1, 1), scores(2, 1), scores(2, 1)]
    a = plan_agreement(got, want, candidates)
    assert (a["pairs"], a["argmax_agree"], a["argmax_agree_share"]) == (4, 2, 0.5)
    # a flip to a candidate with the same pose moves nothing; (2, 0) → (2, 1) moves the goal 3 m
    assert a["goal_shift_m_mean"] == pytest.approx(0.75) and a["goal_shift_m_max"] == pytest.approx(3.0)
    assert a["max_abs_diff"] == pytest.approx(1.0) and a["median_abs_diff"] == 0.0
    assert median_step_m(candidates) == pytest.approx(1.0)  # steps 1, 1 | 1, 1 | 1, 3


def test_int8_export_refuses_a_graph_whose_plans_move_and_writes_nothing(runs, tmp_path, monkeypatch):
    _, wm, _ = runs
    import lwmnav.deploy.export as export

    real = export.quantize_int8

    def broken(model_bytes):
        # the int8 graph with its scores negated: every plan is the worst candidate, as a
        # quantisation that destroys the scores would leave it
        proto = onnx.load_from_string(real(model_bytes))
        for node in proto.graph.node:
            node.output[:] = ["scores_int8" if o == "scores" else o for o in node.output]
        proto.graph.node.append(onnx.helper.make_node("Neg", ["scores_int8"], ["scores"]))
        return proto.SerializeToString()

    monkeypatch.setattr(export, "quantize_int8", broken)
    out = tmp_path / "broken.onnx"
    with pytest.raises(DeployError, match=r"broken\.onnx: int8 graph refused: its plan's goal pose lies \d+\.\d+ m from PyTorch "
                                          r"float32's on average .* more than `max_goal_shift_m` 0\.100 m \(half the candidates' "
                                          r"median step of 0\.200 m\)"):
        export_onnx(ExportOnnxConfig(run=str(wm), out=str(out), quantize="int8", parity_samples=6))
    assert not out.exists() and not list(tmp_path.glob(".broken.onnx*"))
    # an explicit limit above the measured shift accepts the same graph, and the file records the limit
    export_onnx(ExportOnnxConfig(run=str(wm), out=str(out), quantize="int8", parity_samples=6, max_goal_shift_m=100.0))
    assert OnnxNavigator(out).info.quantization["agreement"]["max_goal_shift_m"] == 100.0


def test_int8_export_keeps_the_float32_parity_check_and_takes_only_planners(runs, tmp_path, monkeypatch, capsys):
    _, wm, bc = runs
    assert main(["export", "onnx", "--run", str(bc), "--out", str(tmp_path / "bc.onnx"), "--quantize", "int8"]) == 2
    assert "`quantize int8` is for LWM world-model runs (planner graphs)" in capsys.readouterr().err
    # the graph is checked in float32 against 1e-4 before it is quantised; int8 does not waive it
    shift_reference(monkeypatch, 1e-3)
    out = tmp_path / "off8.onnx"
    with pytest.raises(DeployError, match=r"parity check failed on 3 pairs: max \|ONNX − PyTorch\| score 0\.001 \(tolerance 0\.0001\)"):
        export_onnx(ExportOnnxConfig(run=str(wm), out=str(out), quantize="int8", parity_samples=3))
    assert not out.exists()


def test_runtime_refuses_inconsistent_precision_metadata(int8_file, tmp_path):
    old = _rewrite_metadata(int8_file, tmp_path / "old.onnx", lambda d: d.update(format=1))
    with pytest.raises(DeployError, match=r"old\.onnx: metadata format 1 with `precision` int8; quantised graphs are format 2"):
        OnnxNavigator(old)
    odd = _rewrite_metadata(int8_file, tmp_path / "odd.onnx", lambda d: d.update(precision="fp16"))
    with pytest.raises(DeployError, match=r"metadata field `precision` must be one of \['float32', 'int8'\]. Got 'fp16'"):
        OnnxNavigator(odd)


def test_planner_file_pe_is_eval_wm_pe_and_int8_has_its_own(runs, tmp_path, capsys):
    data, wm, bc = runs
    f32, int8 = tmp_path / "c.onnx", tmp_path / "c8.onnx"
    export_onnx(ExportOnnxConfig(run=str(wm), out=str(f32), contact_weight=0.0))
    assert main(["export", "onnx", "--run", str(wm), "--out", str(int8), "--contact-weight", "0", "--quantize", "int8"]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {int8} (lwm planner, int8, " in printed and "int8 against PyTorch float32 on 64 test-frame pairs of" in printed
    assert re.search(r"the same plan \(i\*, j\*\) on \d+ of 64 \(\d+%\); the plan's goal pose moved \d\.\d{3} m on average "
                     r"\(at most 0\.100 m allowed\)", printed)
    assert main(["eval", "wm", "--checkpoint", str(wm), "--dataset", str(data), "--out", str(tmp_path / "wm.json")]) == 0
    want = json.loads((tmp_path / "wm.json").read_text())
    got = evaluate_planner_file(f32, data)
    # compatibility alone (λ = 0) is what eval wm ranks by: the same samples, the same plans
    assert got["samples_file"] == want["samples_file"] and got["samples"] == want["metrics"]["samples"]
    assert got["pe"] == pytest.approx(want["metrics"]["pe"], rel=1e-6)
    assert got["pe_median"] == pytest.approx(want["metrics"]["pe_median"], rel=1e-6)
    assert got["oe"] == pytest.approx(want["metrics"]["oe"], rel=1e-6)
    q = evaluate_planner_file(int8, data)
    assert (q["precision"], q["samples"], q["contact_weight"]) == ("int8", got["samples"], 0.0)
    assert np.isfinite(q["pe"]) and q["pe"] > 0
    bc_file = tmp_path / "bc.onnx"
    export_onnx(ExportOnnxConfig(run=str(bc), out=str(bc_file), parity_samples=2))
    with pytest.raises(DeployError, match=r"bc\.onnx: a bc waypoints graph; PE and OE are scored for planner graphs"):
        evaluate_planner_file(bc_file, data)


def test_the_arrival_decision_goes_through_the_export_and_the_runtime(runs, tmp_path):
    """A run with an arrival rule exports it: the planner's graph also returns standing
    still's exp(−C̄), BC's its distance head, and the runtime stops as PyTorch does."""
    import shutil

    from lwmnav.arrival import ArrivalRule, write_rule

    data, wm, bc = runs
    goal, *views = camera_images(4, seed=3)
    for kind, source, signal in (("planner", wm, "still_compatibility"), ("bc", bc, "distance_head")):
        run = tmp_path / kind
        shutil.copytree(source, run)
        _, torch_nav = build_navigator(f"{kind}:{run}")  # no rule yet: read its signal
        model = torch_nav.model if kind == "planner" else torch_nav.policy
        read = model.still_distance if kind == "planner" else model.predict_distance
        readings = [float(read(prepare_image(v, 32)[None], prepare_image(goal, 32)[None])[0]) for v in views]
        threshold = min(readings) + 1e-4  # STOP at the view that reads nearest (ONNX reads to ~1e-6 of PyTorch)
        write_rule(run, ArrivalRule(signal, threshold))
        out = tmp_path / f"{kind}.onnx"
        assert main(["export", "onnx", "--run", str(run), "--out", str(out)]) == 0
        nav = OnnxNavigator(out, intra_op_threads=1)
        assert nav.info.arrival == {"signal": signal, "threshold": float(threshold), "consecutive": 1}
        assert nav.output_names[1] == ("still_distance" if kind == "planner" else "distance")
        _, torch_nav = build_navigator(f"{kind}:{run}")
        nav.reset(goal)
        torch_nav.reset(goal)
        for view in views:
            got, want = nav.act(view), torch_nav.act(view)
            assert got.stop == want.stop and got.goal_distance_m == pytest.approx(want.goal_distance_m, abs=1e-4)
            np.testing.assert_allclose(got.waypoints, want.waypoints, atol=1e-4)
            if want.stop:
                break
        assert want.stop  # the rule fired, in both


# ---------------------------------------------------------------------------------------
# NoMaD: the reverse process unrolled in the graph, the noise an input


@pytest.fixture(scope="module")
def nomad(runs, tmp_path_factory):
    """A tiny NoMaD trained 2 steps on the runs' data, 5 diffusion steps (the unrolled graph's
    tracing grows with them), with an arrival rule on its distance head that stops at the last
    of four views only (the views in order of falling distance, the threshold between the
    last two readings); exported through the command line."""
    from lwmnav.arrival import ArrivalRule, write_rule

    data, _, _ = runs
    root = tmp_path_factory.mktemp("nomad")
    run = root / "nomad"
    context = ContextEncoderConfig(encoder=EncoderConfig(image_size=32, width=32, depth=1, heads=2), width=32, layers=1, heads=2, ffn=64)
    train_nomad(NoMaDTrainRun(data=ActionDataConfig(dataset=str(data), gap_min=2, gap_max=10),
                              model=NoMaDConfig(context=context, unet_dims=(16, 32), step_embed=16, distance_hidden=32, diffusion_steps=5),
                              train=TrainConfig(out=str(run), max_steps=2, batch_size=4, workers=0, lr=1e-3, checkpoint_every=100)))
    policy = load_policy_model(run)
    goal, *views = camera_images(5, seed=9)
    reading = {id(v): float(policy.predict_distance(prepare_image(v, 32)[None], prepare_image(goal, 32)[None])[0]) for v in views}
    views.sort(key=lambda v: -reading[id(v)])
    last, before = reading[id(views[-1])], reading[id(views[-2])]
    # distance_hidden 32: with 16 the head's 4-unit layer is dead and every view reads the same
    assert before - last > 1e-5  # room for ONNX's reading (within 1e-7 of PyTorch's) either side of the threshold
    write_rule(run, ArrivalRule("distance_head", (last + before) / 2))
    out = root / "nomad.onnx"
    assert main(["export", "onnx", "--run", str(run), "--out", str(out), "--parity-samples", "4"]) == 0
    return run, out, goal, views


def test_exported_nomad_samples_as_pytorch_with_the_same_noise_and_stops_on_its_distance_head(nomad):
    run, out, goal, views = nomad
    nav = OnnxNavigator(out, intra_op_threads=1, seed=5)
    info = nav.info
    assert (info.kind, info.model, info.format) == ("waypoints", "nomad", 3)
    assert info.noise_shape == (5, 2, 8) and info.noise["distribution"] == "standard normal"
    assert [i.name for i in nav.session.get_inputs()] == ["observation", "goal", "noise"]
    assert nav.output_names == ["waypoints", "distance"] and info.arrival["signal"] == "distance_head"
    # the parity check ran on the run's test frames with the same noise on both sides
    assert info.parity["inputs"].startswith("4 test-frame pairs of") and "the same noise on both sides" in info.parity["inputs"]
    assert 0 <= info.parity["max_abs_diff"] <= 1e-4
    policy = load_policy_model(run)
    torch_nav = PolicyNavigator(policy, crop_aspect=RunDir(run).crop_aspect, arrival=read_rule(run, "distance_head"), seed=5)
    nav.reset(goal)
    torch_nav.reset(goal)
    answers = [(nav.act(v), torch_nav.act(v)) for v in views]
    for got, want in answers[:-1]:
        assert not got.stop and not want.stop
        assert got.waypoints.shape == want.waypoints.shape == (8, 3)
        assert np.abs(got.waypoints - want.waypoints).max() <= 1e-4
        assert got.goal_distance_m == pytest.approx(want.goal_distance_m, abs=1e-4)
    assert answers[-1][0].stop and answers[-1][1].stop  # both stop at the last view, on the distance head
    # the same pair from navigator specs: nomad:RUN:seed=5 and onnx:FILE:seed=5 answer alike
    _, from_spec = build_navigator(f"nomad:{run}:seed=5")
    _, onnx_spec = build_navigator(f"onnx:{out}:threads=1:seed=5")
    from_spec.reset(goal)
    onnx_spec.reset(goal)
    assert np.abs(from_spec.act(views[0]).waypoints - onnx_spec.act(views[0]).waypoints).max() <= 1e-4
    with pytest.raises(ConfigError, match="seed must be an integer"):
        build_navigator(f"nomad:{run}:seed=x")


def test_exported_nomad_runs_without_torch_and_answers_pytorchs_waypoints(nomad):
    run, out, goal, views = nomad
    script = f"""
import sys, importlib.abc, json
class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch.") or name == "diffusers" or name.startswith("diffusers."):
            raise ImportError("torch and diffusers are hidden")
sys.meta_path.insert(0, NoTorch())
import numpy as np
from lwmnav.navigate.onnx import OnnxNavigator
views = np.load({str(out.parent / "views.npy")!r})
nav = OnnxNavigator({str(out)!r}, intra_op_threads=1, seed=11)
nav.reset(views[0])
answers = [nav.act(v) for v in views[1:]]
assert "torch" not in sys.modules and "diffusers" not in sys.modules
print(json.dumps([[a.stop, a.waypoints.tolist()] for a in answers]))
"""
    np.save(out.parent / "views.npy", np.stack([goal, *views]))
    env = {"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "PYTHONPATH": os.environ.get("PYTHONPATH", "")}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=env, check=False)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    torch_nav = PolicyNavigator(load_policy_model(run), crop_aspect=RunDir(run).crop_aspect, arrival=read_rule(run, "distance_head"), seed=11)
    torch_nav.reset(goal)
    for (stop, waypoints), view in zip(got, views, strict=True):
        want = torch_nav.act(view)
        assert stop == want.stop
        assert np.abs(np.asarray(waypoints) - want.waypoints).max() <= 1e-4
    assert [stop for stop, _ in got] == [False, False, False, True]


def test_nomad_files_are_refused_by_older_runtimes_and_when_malformed(nomad, tmp_path, monkeypatch):
    _, out, _, _ = nomad
    text = next(p.value for p in onnx.load(str(out)).metadata_props if p.key == METADATA_KEY)

    def read(change, where="nomad.onnx"):
        data = json.loads(text)
        change(data)
        return ExportInfo.from_json(json.dumps(data), where)

    # the metadata alone (what open_session reads after loading the graph)
    assert read(lambda d: None).noise_shape == (5, 2, 8)
    with monkeypatch.context() as m:  # an lwmnav that reads format ≤ 2 refuses it rather than feed two inputs of three
        m.setattr("lwmnav.deploy.runtime.FORMAT_VERSION", 2)
        with pytest.raises(DeployError, match=r"nomad\.onnx: metadata format 3; this lwmnav reads format ≤ 2 \(upgrade lwmnav\)"):
            read(lambda d: None)
    with pytest.raises(DeployError, match=r"nomad\.onnx: metadata format 1 with a `noise` input; graphs with a noise input are format 3"):
        read(lambda d: d.update(format=1))
    with pytest.raises(DeployError, match=r"nomad\.onnx: metadata field `noise` must be null or \{shape: \[K, 2, H\] of positive integers"):
        read(lambda d: d.update(noise={"shape": "5x2x8"}))
    with pytest.raises(DeployError, match=r"nomad\.onnx: metadata field `noise` on a planner graph; only waypoints graphs \(NoMaD\)"):
        read(lambda d: d.update(kind="planner", candidates=[[[0, 0, 0]]]))
    # metadata that disagrees with the graph: refused with the file's name once the graph is read
    silent = _rewrite_metadata(out, tmp_path / "silent.onnx", lambda d: d.update(noise=None))
    with pytest.raises(DeployError, match=r"silent\.onnx: graph inputs \['goal', 'noise', 'observation'\]; an lwmnav navigator with "
                                          r"no `noise` in its metadata takes \['observation', 'goal'\]"):
        OnnxNavigator(silent)
    steps = _rewrite_metadata(out, tmp_path / "steps.onnx", lambda d: d["noise"].update(shape=[10, 2, 8]))
    with pytest.raises(DeployError, match=r"steps\.onnx: graph input 'noise' is tensor\(float\) \[5, 2, 8\]; the metadata's `noise` "
                                          r"needs tensor\(float\) \[10, 2, 8\]"):
        OnnxNavigator(steps)


def test_nomad_parity_needs_the_same_noise_on_both_sides(nomad):
    """What the export's parity check rests on: the graph and PyTorch agree given one noise,
    and a noise of its own would move the graph's waypoints far past the tolerance."""
    run, out, _, _ = nomad
    exported = exportable(run)
    pairs, _ = parity_pairs(run, "", 3, 1, 32)
    noises = parity_noise(exported.info, 3, seed=1)
    want = reference_outputs(exported, pairs, noises)
    same, _ = graph_outputs(out.read_bytes(), pairs, "nomad.onnx", noises)
    other, _ = graph_outputs(out.read_bytes(), pairs, "nomad.onnx", parity_noise(exported.info, 3, seed=2))
    assert max(np.abs(g - w).max() for g, w in zip(same, want)) <= 1e-4
    assert min(np.abs(g - w).max() for g, w in zip(other, want)) > 1e-2
