"""Past-frame context (issue #21's lever, NoMaD's context): frames stacked after the
observation, a widened encoder that starts out ignoring them, the data that feeds them and the
planner that keeps them in closed loop."""

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from lwmnav.cli import main
from lwmnav.config import ConfigError
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import FrameContext, ImageConfig, context_of, load_observation, load_tensor
from lwmnav.data.samples import UnlabeledPairs, WorldModelSamples
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.navigate.reflex import BumperReflex
from lwmnav.navigate.learned import PlannerNavigator
from lwmnav.models.encoders import EncoderConfig, build_encoder
from lwmnav.models.world_model import WorldModel, WorldModelConfig
from lwmnav.train.grpo import shared_context
from test_policy import POLICY_TINY, tiny_policy
from tiny import WM_FLAGS

pytestmark = pytest.mark.usefixtures("one_thread")

ENCODER = EncoderConfig(kind="conv", image_size=32, patch_size=8, width=32, depth=1, heads=2)


def tiny_wm(frames: int, seed: int = 0, **extra) -> WorldModel:
    torch.manual_seed(seed)
    return WorldModel(WorldModelConfig(encoder=extra.pop("encoder", ENCODER), goal_prompting="early_fusion", width=32, heads=2,
                                       ffn=64, horizon=4, action_hidden=32, event_head=True, context_frames=frames, **extra))


def test_context_indices_go_back_by_the_stride_and_clamp_at_the_first_frame():
    assert FrameContext(3, 2).indices(7) == [7, 5, 3, 1]
    assert FrameContext(3, 2).indices(3) == [3, 1, 0, 0]
    assert FrameContext(0, 2).indices(5) == [5]
    assert FrameContext(3, 2).channels == 12
    with pytest.raises(ConfigError, match="context_stride"):
        FrameContext(2, 0)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = write_synthetic_dataset(tmp_path_factory.mktemp("ctx") / "ds", num_trajectories=24, length=40, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(root), "--test-fraction", "0.15"]) == 0
    return root


def test_observations_stack_the_past_frames_after_the_current_one(data):
    traj = NavDataset(data).labeled("train_a").trajectories[0]
    image = ImageConfig(size=(32, 32))
    obs = load_observation(traj, 3, image, FrameContext(2, 2))
    assert obs.shape == (9, 32, 32)
    for k, t in enumerate([3, 1, 0]):
        torch.testing.assert_close(obs[3 * k : 3 * k + 3], load_tensor(traj.image_path(t), image))
    torch.testing.assert_close(load_observation(traj, 3, image), load_tensor(traj.image_path(3), image))


def test_samples_carry_the_context_and_mirror_every_frame(data):
    ds = NavDataset(data)
    image = ImageConfig(size=(32, 32))
    context = FrameContext(2, 2)
    plain = WorldModelSamples(ds.labeled("train_a"), image, horizon=8, counterfactuals=2, seed=3)
    stacked = WorldModelSamples(ds.labeled("train_a"), image, horizon=8, counterfactuals=2, seed=3, context=context)
    mirrored = WorldModelSamples(ds.labeled("train_a"), image, horizon=8, counterfactuals=2, seed=3, context=context, mirror=1.0)
    a, b, m = plain[5], stacked[5], mirrored[5]
    assert b["obs"].shape == (9, 32, 32)
    torch.testing.assert_close(b["obs"][:3], a["obs"])  # the same draw: the context adds frames, changes nothing else
    torch.testing.assert_close(b["waypoints"], a["waypoints"])
    torch.testing.assert_close(m["obs"], b["obs"].flip(-1))
    pairs = UnlabeledPairs(ds.unlabeled("train_b"), image, 1, 8, context=context)
    assert pairs[0]["obs"].shape == (9, 32, 32) and pairs[0]["goal"].shape == (3, 32, 32)


def test_a_new_context_model_scores_as_the_same_model_without_context():
    base, wide = tiny_wm(0), tiny_wm(3)
    state = base.state_dict()
    for name, value in wide.state_dict().items():  # widening draws no random numbers: all else is equal
        if name != "encoder.stem.0.weight":
            torch.testing.assert_close(value, state[name])
    obs, goal, wp = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32), torch.randn(2, 5, 4, 3)
    past = torch.randn(2, 9, 32, 32)
    torch.testing.assert_close(wide(torch.cat([obs, past], 1), goal, wp).scores, base(obs, goal, wp).scores)
    # ... and the past frames' weights get a gradient, so training can learn to read them
    wide(torch.cat([obs, past], 1), goal, wp).scores.sum().backward()
    assert wide.encoder.stem[0].weight.grad[:, 6:].abs().sum() > 0
    with torch.no_grad():
        wide.encoder.stem[0].weight[:, 6:].normal_()
    assert not torch.allclose(wide(torch.cat([obs, past], 1), goal, wp).scores, wide(torch.cat([obs, past * 0], 1), goal, wp).scores)


def test_mean_init_sees_the_frames_mean_so_a_still_robot_scores_as_without_context():
    base, wide = tiny_wm(0), tiny_wm(3, context_init="mean")
    stem = wide.encoder.stem[0].weight
    for k in (0, 6, 9, 12):
        torch.testing.assert_close(stem[:, k : k + 3], base.encoder.stem[0].weight[:, :3] / 4)
    torch.testing.assert_close(stem[:, 3:6], base.encoder.stem[0].weight[:, 3:6])
    obs, goal, wp = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32), torch.randn(2, 5, 4, 3)
    torch.testing.assert_close(wide(obs.repeat(1, 4, 1, 1), goal, wp).scores, base(obs, goal, wp).scores, atol=1e-5, rtol=1e-4)
    with pytest.raises(ConfigError, match="context_init"):
        tiny_wm(1, context_init="copy")


def test_a_pretrained_six_channel_encoder_loads_into_a_context_model(tmp_path):
    torch.manual_seed(1)
    pretrained = build_encoder(EncoderConfig(**{**ENCODER.__dict__, "in_chans": 6}))
    path = tmp_path / "encoder.safetensors"
    save_file({k: v.contiguous() for k, v in pretrained.state_dict().items()}, str(path))
    model = tiny_wm(2, encoder=EncoderConfig(**{**ENCODER.__dict__, "weights": str(path)}))
    stem = model.encoder.stem[0].weight
    torch.testing.assert_close(stem[:, :6], pretrained.stem[0].weight)
    assert stem.shape[1] == 12 and not stem[:, 6:].any()


def test_context_errors_name_the_field():
    with pytest.raises(ConfigError, match="early_fusion"):
        WorldModelConfig(encoder=ENCODER, goal_prompting="none", context_frames=2)
    with pytest.raises(ConfigError, match="trainable encoder"):
        WorldModelConfig(encoder=EncoderConfig(**{**ENCODER.__dict__, "frozen": True}), goal_prompting="early_fusion", context_frames=2)
    with pytest.raises(ValueError, match="9 channels .*context_frames 2"):
        tiny_wm(2).score(torch.zeros(3, 32, 32), torch.zeros(3, 32, 32), torch.zeros(5, 4, 3))


class RecordingModel(torch.nn.Module):
    """Plans nothing: records the observations the planner hands it."""

    def __init__(self, frames: int):
        super().__init__()
        self.cfg = WorldModelConfig(encoder=ENCODER, goal_prompting="early_fusion", horizon=4, context_frames=frames)
        self.image_size = 32
        self.seen: list[torch.Tensor] = []

    def plan(self, obs, goal, candidates, **_):
        from lwmnav.models.world_model import Plan

        self.seen.append(obs.clone())
        return Plan(candidates[0, :1], candidates[0, 0], torch.zeros(candidates.shape[:2]), 0, 0)


def test_the_planner_keeps_its_last_views_newest_first_and_forgets_them_in_a_new_run():
    model = RecordingModel(2)
    nav = PlannerNavigator(model, torch.zeros(3, 4, 3))
    views = [np.full((32, 32, 3), 40 * k, dtype=np.uint8) for k in range(5)]
    nav.reset(views[0])
    for view in views[1:4]:
        nav.act(view)
    firsts = [[float(o[3 * k, 0, 0]) for k in range(3)] for o in model.seen]  # each frame's first pixel
    level = [float(nav._tensor(v)[0, 0, 0]) for v in views]
    assert firsts == [[level[1]] * 3, [level[2], level[1], level[1]], [level[3], level[2], level[1]]]
    # route mode's next subgoal keeps the views (through the reflex too); a new run forgets them
    reflex = BumperReflex(nav)
    reflex.next_goal(views[0])
    reflex.act(views[4])
    assert [float(model.seen[-1][3 * k, 0, 0]) for k in range(3)] == [level[4], level[3], level[2]]
    reflex.reset(views[0])
    nav.act(views[4])
    assert [float(model.seen[-1][3 * k, 0, 0]) for k in range(3)] == [level[4]] * 3
    plain = RecordingModel(0)
    nav0 = PlannerNavigator(plain, torch.zeros(3, 4, 3))
    nav0.reset(views[0])
    nav0.act(views[1])
    assert plain.seen[-1].shape == (3, 32, 32)


def test_a_new_context_policy_acts_as_the_same_policy_without_context():
    base, wide = tiny_policy(), tiny_policy(context_frames=2)
    obs, goal = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    inputs = torch.full((2, 1), base.start)
    torch.testing.assert_close(wide(torch.cat([obs, torch.randn(2, 6, 32, 32)], 1), goal, inputs), base(obs, goal, inputs))
    with pytest.raises(ValueError, match="9 channels"):
        wide(obs, goal, inputs)
    assert context_of(wide) == FrameContext(2, 2) and context_of(torch.nn.Identity()) == FrameContext()


def test_grpo_feeds_both_models_from_one_stack_of_frames():
    assert shared_context(FrameContext(1, 2), FrameContext(3, 2)) == FrameContext(3, 2)
    assert shared_context(FrameContext(0, 1), FrameContext(2, 3)) == FrameContext(2, 3)
    with pytest.raises(ConfigError, match="strides must match"):
        shared_context(FrameContext(1, 1), FrameContext(2, 2))


def test_context_models_train_evaluate_label_plan_and_act(data, tmp_path, capsys):
    run = tmp_path / "wm"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(run),
                 "--train.max-steps", "4", "--model.context-frames", "2", *WM_FLAGS]) == 0
    assert main(["eval", "wm", "--checkpoint", str(run), "--dataset", str(data), "--limit", "8"]) == 0
    assert "PE" in capsys.readouterr().out
    labels = tmp_path / "labels.safetensors"
    assert main(["label", "--world-model", str(run), "--dataset", str(data), "--gap-min", "2", "--stride", "6",
                 "--max-pairs", "8", "--out", str(labels)]) == 0
    policy = tmp_path / "policy"
    assert main(["train", "policy", "--config", "configs/policy/lwm-tiny.yaml", "--data.labels", str(labels), "--data.dataset", str(data),
                 "--train.out", str(policy), "--train.max-steps", "3", "--model.context-frames", "1", *POLICY_TINY]) == 0
    assert main(["eval", "policy", "--checkpoint", str(policy), "--dataset", str(data)]) == 0
    # the preset's policy answers STOP, so GRPO rewards it by the world model's arrival rule
    assert main(["calibrate", "arrival", "--run", str(run), "--dataset", str(data), "--max-pairs", "64"]) == 0
    grpo = tmp_path / "grpo"
    assert main(["train", "grpo", "--policy", str(policy), "--reward-model", str(run), "--data.dataset", str(data), "--data.gap-min", "2",
                 "--data.gap-max", "8", "--data.stride", "6", "--grpo.group-size", "2", "--train.batch-size", "2", "--train.workers", "0",
                 "--train.max-steps", "2", "--train.out", str(grpo)]) == 0
    nav = tmp_path / "nav"
    assert main(["eval", "nav", "--navigators", f"planner=reflex:planner:{run},policy=policy:{grpo}", "--episodes", "2", "--worlds", "1",
                 "--max-steps", "4", "--image-size", "32", "--maps", "0", "--out", str(nav)]) == 0
    assert (nav / "nav.json").is_file()
    capsys.readouterr()
    for model in (run, policy):
        assert main(["export", "onnx", "--run", str(model), "--out", str(tmp_path / "x.onnx")]) == 2
        assert "does not export to ONNX yet" in capsys.readouterr().err
