"""`lwmnav train encoder`: masked-image and cross-view pretraining of the from-scratch encoders."""

import pytest
import torch
from safetensors.torch import load_file

from lwmnav.cli import main
from lwmnav.config import ConfigError
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.models.encoders import EncoderConfig, build_encoder
from lwmnav.models.world_model import WorldModel, WorldModelConfig
from lwmnav.runs import RunDir
from lwmnav.train.encoder import (
    EncoderDataConfig,
    EncoderPretrainRun,
    MaskedPretrainConfig,
    MaskedPretrainer,
    patchify,
    random_patch_masks,
)
from lwmnav.train.trainer import TrainConfig

ENC = ["--encoder.image-size", "32", "--encoder.width", "32", "--encoder.depth", "1", "--encoder.heads", "2"]


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = write_synthetic_dataset(tmp_path_factory.mktemp("enc") / "ds", num_trajectories=12, length=30, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(root)]) == 0
    return root


def test_patchify_and_masks():
    img = torch.arange(2 * 3 * 8 * 8, dtype=torch.float32).reshape(2, 3, 8, 8)
    p = patchify(img, 4)
    assert p.shape == (2, 4, 48)
    # patch 1 is the top-right 4×4 block, channel-last inside the patch
    assert torch.equal(p[0, 1].reshape(4, 4, 3).permute(2, 0, 1), img[0, :, :4, 4:])
    m = random_patch_masks(torch.tensor([7, 7, 8]), 16, 0.75)
    assert m.sum(1).tolist() == [12, 12, 12]
    assert torch.equal(m[0], m[1]) and not torch.equal(m[0], m[2])


def test_masked_input_blanks_only_masked_patches():
    cfg = EncoderConfig(image_size=16, patch_size=4, width=32, depth=1, heads=2)
    model = MaskedPretrainer(cfg, MaskedPretrainConfig(decoder_width=32))
    img = torch.randn(1, 3, 16, 16)
    mask = torch.zeros(1, 16, dtype=torch.bool)
    mask[0, 5] = True  # grid row 1, column 1
    x = model.masked_input(img, mask)
    assert torch.all(x[0, :, 4:8, 4:8] == 0)
    x[0, :, 4:8, 4:8] = img[0, :, 4:8, 4:8]
    assert torch.equal(x, img)


def test_masked_pixels_reach_only_the_target():
    torch.manual_seed(0)
    cfg = EncoderConfig(image_size=16, patch_size=4, width=32, depth=1, heads=2)
    model = MaskedPretrainer(cfg, MaskedPretrainConfig(decoder_width=32)).eval()
    img = torch.randn(1, 3, 16, 16)
    mask = torch.zeros(1, 16, dtype=torch.bool)
    mask[0, [0, 6, 15]] = True
    other = img.clone()
    other[0, :, 4:8, 8:12] += 3 * torch.randn(3, 4, 4)  # patch 6: masked
    tokens = model.encoder(model.masked_input(img, mask))
    assert torch.equal(tokens, model.encoder(model.masked_input(other, mask)))
    assert not torch.allclose(model(img, mask), model(other, mask))


def test_config_errors():
    with pytest.raises(ConfigError, match="in_chans"):
        EncoderPretrainRun(
            data=EncoderDataConfig(dataset="x"), encoder=EncoderConfig(), pretrain=MaskedPretrainConfig(objective="cross_view"),
            train=TrainConfig(out="y"),
        )
    with pytest.raises(ConfigError, match="half A"):
        EncoderPretrainRun(
            data=EncoderDataConfig(dataset="x"), encoder=EncoderConfig(in_chans=6), pretrain=MaskedPretrainConfig(objective="relative_pose"),
            train=TrainConfig(out="y"),
        )
    with pytest.raises(ConfigError, match="test"):
        EncoderDataConfig(dataset="x", splits=("train_a", "test"))
    with pytest.raises(ConfigError, match="relative_pose objective only"):
        EncoderPretrainRun(
            data=EncoderDataConfig(dataset="x", mirror=0.5), encoder=EncoderConfig(in_chans=6), pretrain=MaskedPretrainConfig(objective="cross_view"),
            train=TrainConfig(out="y"),
        )
    with pytest.raises(ConfigError, match="probability"):
        EncoderDataConfig(dataset="x", mirror=1.2)
    with pytest.raises(ConfigError, match="data.reverse"):
        EncoderDataConfig(dataset="x", reverse=2.0)
    with pytest.raises(ConfigError, match="`data.reverse` applies to the relative_pose objective only"):
        EncoderPretrainRun(data=EncoderDataConfig(dataset="x", reverse=0.5), encoder=EncoderConfig(),
                           pretrain=MaskedPretrainConfig(objective="masked_image"), train=TrainConfig(out="y"))
    with pytest.raises(ConfigError, match="pretrained already"):  # a published checkpoint's family
        EncoderPretrainRun(
            data=EncoderDataConfig(dataset="x"), encoder=EncoderConfig(kind="dinov2_small", image_size=56, patch_size=14),
            pretrain=MaskedPretrainConfig(), train=TrainConfig(out="y"),
        )


@pytest.mark.parametrize("objective,chans,kind", [("masked_image", 3, "conv"), ("cross_view", 6, "conv"), ("relative_pose", 6, "conv"),
                                                  ("relative_pose", 6, "correlation")])
def test_pretraining_learns_and_loads_into_models(data, tmp_path, objective, chans, kind, capsys):
    out = tmp_path / objective
    splits = ["--data.splits", "train_a"] if objective == "relative_pose" else []
    args = ["train", "encoder", "--data.dataset", str(data), *ENC, "--encoder.in-chans", str(chans), *splits,
            "--pretrain.objective", objective, "--pretrain.decoder-width", "32", "--data.gap-max", "4",
            "--train.out", str(out), "--train.batch-size", "8", "--train.workers", "0", "--train.max-steps", "60",
            "--train.lr", "2e-3", "--train.log-every", "5", "--encoder.kind", kind]
    assert main(args) == 0
    assert "encoder weights" in capsys.readouterr().out
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tb"))
    acc.Reload()
    losses = [e.value for e in acc.Scalars("train/loss")]
    assert sum(losses[-3:]) / 3 < 0.9 * sum(losses[:3]) / 3, losses

    encoder_file = RunDir(out).encoder_file
    state = load_file(str(encoder_file))
    enc_cfg = EncoderConfig(kind=kind, image_size=32, width=32, depth=1, heads=2, in_chans=chans, weights=str(encoder_file))
    enc = build_encoder(enc_cfg)
    assert all(torch.equal(enc.state_dict()[k], v) for k, v in state.items())
    if chans == 6:
        # the early-fusion world model starts from the cross-view encoder
        wm = WorldModel(WorldModelConfig(encoder=EncoderConfig(kind=kind, image_size=32, width=32, depth=1, heads=2, weights=str(encoder_file)),
                                         goal_prompting="early_fusion", width=32, heads=2, ffn=64, horizon=4,
                                         predictor_layers=1, discriminator_layers=1, action_hidden=32))
        assert torch.equal(wm.encoder.stem[0].weight, state["stem.0.weight"])
    # pretraining frames come from both halves, never from the test split
    from lwmnav.data.dataset import NavDataset
    from lwmnav.data.samples import VideoFrames
    from lwmnav.data.loader import ImageConfig

    ds = NavDataset(str(data))
    frames = VideoFrames([ds.unlabeled(s) for s in ("train_a", "train_b")], ImageConfig(size=(32, 32)), chans == 6, 1, 4, 1, 0)
    names = {v.name for v in frames.videos}
    assert names == set(ds.splits["train_a"]) | set(ds.splits["train_b"])
    assert not names & set(ds.splits["test"])


def test_pose_pretrainer_is_a_policy_on_the_line_to_its_estimate(data, tmp_path, capsys):
    import math

    from lwmnav.models.pose import PosePretrainer
    from lwmnav.models.registry import load_pose_pretrainer
    from lwmnav.train.policy import load_policy_run

    model = PosePretrainer(EncoderConfig(image_size=32, width=32, depth=1, heads=2, in_chans=6))
    with torch.no_grad():  # a head that answers (x, y) = (0.5, 0.3), yaw 0.7 whatever the images
        model.head[-1].weight.zero_()
        model.head[-1].bias.copy_(torch.tensor([0.5, 0.3, math.cos(0.7), math.sin(0.7)]))
    out = model.predict(torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32))
    assert out.lengths.tolist() == [3, 3]  # 0.583 m at 0.2 m spacing
    torch.testing.assert_close(out.final(), torch.tensor([[0.5, 0.3, 0.7]] * 2))
    torch.testing.assert_close(out.waypoints[0, 0, :2], torch.tensor([0.5, 0.3]) / 3)
    assert out.waypoints[0, 0, 2].item() == pytest.approx(math.atan2(0.3, 0.5))  # facing along the line
    assert model.image_size == 32

    # A relative-pose run folder loads as a policy: eval policy scores the encoder's own estimate.
    run = tmp_path / "pose"
    assert main(["train", "encoder", "--data.dataset", str(data), *ENC, "--encoder.in-chans", "6", "--data.splits", "train_a",
                 "--pretrain.objective", "relative_pose", "--data.gap-max", "4", "--train.out", str(run),
                 "--train.batch-size", "8", "--train.workers", "0", "--train.max-steps", "3"]) == 0
    policy = load_policy_run(run)
    assert isinstance(policy, PosePretrainer) and not policy.training
    assert main(["eval", "policy", "--checkpoint", str(run), "--dataset", str(data), "--horizon", "4"]) == 0
    assert "| " + str(run) + " |" in capsys.readouterr().out
    # other objectives have no pose head
    masked = tmp_path / "masked"
    assert main(["train", "encoder", "--data.dataset", str(data), *ENC, "--pretrain.objective", "masked_image",
                 "--pretrain.decoder-width", "32", "--train.out", str(masked), "--train.batch-size", "8",
                 "--train.workers", "0", "--train.max-steps", "2"]) == 0
    with pytest.raises(ValueError, match="no pose head"):
        load_pose_pretrainer(masked)


def test_cross_trajectory_pairs_see_a_place_from_another_trajectory_in_the_same_frame(data):
    import numpy as np

    from lwmnav.actions import to_robot_frame
    from lwmnav.data.dataset import NavDataset
    from lwmnav.data.samples import PosePairs
    from lwmnav.runs import image_preparation

    ds = NavDataset(data)
    assert ds.shared_frame_groups() is None  # synthetic trajectories each have their own frame
    half = ds.labeled("train_a")
    image = image_preparation(32, 0.0)
    with pytest.raises(ConfigError, match="own odometry"):
        PosePairs(half, image, 1, 8, 1, 0, cross=0.5)
    # Read as if they shared one frame: every second frame is another trajectory's keyframe
    # within the radius, and the pose is that keyframe's in the first frame's robot frame.
    trajs = half.trajectories
    pairs = PosePairs(half, image, 1, 8, 1, 0, cross=1.0, groups=["one"] * len(trajs), cross_radius_m=50.0)
    plain = PosePairs(half, image, 1, 8, 1, 0)
    crossed = 0
    for i in range(0, len(pairs), max(1, len(pairs) // 12)):
        ti, t = pairs.entries[i]
        pose = pairs[i]["pose"].numpy()
        others = [(oi, g) for oi, tr in enumerate(trajs) if oi != ti for g in range(len(tr))
                  if np.linalg.norm(tr.position[g] - trajs[ti].position[t]) <= 50.0]
        truths = np.array([to_robot_frame(trajs[ti].position[t], float(trajs[ti].yaw[t]), trajs[oi].position[g : g + 1],
                                          trajs[oi].yaw[g : g + 1])[0] for oi, g in others])
        truths = np.concatenate([truths[:, :2], np.cos(truths[:, 2:]), np.sin(truths[:, 2:])], axis=1)
        assert np.abs(truths - pose).max(axis=1).min() < 1e-5
        crossed += not np.allclose(pose, plain[i]["pose"].numpy())
        np.testing.assert_array_equal(pose, pairs[i]["pose"].numpy())  # seeded: the same pair again
    assert crossed > 0
    tiny = PosePairs(half, image, 1, 8, 1, 0, cross=1.0, groups=["one"] * len(trajs), cross_radius_m=1e-9)
    np.testing.assert_array_equal(tiny[0]["pose"].numpy(), plain[0]["pose"].numpy())  # none near: the trajectory's own
    with pytest.raises(ConfigError, match="cross_trajectory"):
        EncoderDataConfig(dataset=str(data), cross_trajectory=1.5)


def test_cross_view_pose_pretraining_learns_and_starts_a_cross_view_world_model(data, tmp_path, capsys):
    """Later fusion pose-pretrained: a 3-channel encoder reads each image, cross-view blocks fuse
    them; the run loads as a policy, and a cross_view world model starts from both files."""
    from lwmnav.models.registry import load_pose_pretrainer
    from lwmnav.train.encoder import CROSS_VIEW_FILE

    out = tmp_path / "cv"
    base = ["train", "encoder", "--data.dataset", str(data), *ENC, "--data.splits", "train_a", "--pretrain.objective", "relative_pose",
            "--pretrain.cross-view-layers", "1", "--pretrain.cross-view-width", "32", "--pretrain.cross-view-heads", "2",
            "--pretrain.cross-view-ffn", "64", "--data.gap-max", "4", "--train.out", str(out), "--train.batch-size", "8",
            "--train.workers", "0", "--train.lr", "2e-3", "--train.log-every", "5"]
    assert main([*base, "--encoder.in-chans", "6", "--train.max-steps", "2"]) == 2
    assert "`encoder.in_chans` must be 3 for the relative_pose objective with cross-view blocks" in capsys.readouterr().err
    assert main([*base, "--encoder.in-chans", "3", "--encoder.kind", "correlation", "--train.max-steps", "2"]) == 2
    assert "correlation compares both images in one encoder" in capsys.readouterr().err
    with pytest.raises(ConfigError, match=r"> 0 only with the relative_pose objective"):
        MaskedPretrainConfig(objective="masked_image", cross_view_layers=1)
    assert main([*base, "--encoder.in-chans", "3", "--train.max-steps", "60"]) == 0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tb"))
    acc.Reload()
    losses = [e.value for e in acc.Scalars("train/loss")]
    assert sum(losses[-3:]) / 3 < 0.9 * sum(losses[:3]) / 3, losses

    pose = load_pose_pretrainer(out)
    assert pose.cross_view_layers == 1 and len(pose.cross_view.layers) == 1
    blocks = load_file(str(out / CROSS_VIEW_FILE))
    assert blocks and {k.split(".", 1)[0] for k in blocks} == {"project", "cross_view"}
    encoder = RunDir(out).encoder_file
    cfg = WorldModelConfig(encoder=EncoderConfig(image_size=32, width=32, depth=1, heads=2, weights=str(encoder)), goal_prompting="cross_view",
                           cross_view_layers=1, cross_view_weights=str(out / CROSS_VIEW_FILE), width=32, heads=2, ffn=64, horizon=4,
                           predictor_layers=1, discriminator_layers=1, action_hidden=32)
    wm = WorldModel(cfg)
    state = wm.state_dict()
    assert all(torch.equal(state[k], v) for k, v in blocks.items())
    assert torch.equal(wm.encoder.stem[0].weight, load_file(str(encoder))["stem.0.weight"])
    # the world model fuses as the pretrainer did: the same pooled observation tokens
    obs, goal = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        fused = pose.cross_view(pose.project(pose.encoder(obs))[:, None], pose.project(pose.encoder(goal)))[:, 0]
        torch.testing.assert_close(wm.encode(obs, goal).obs, fused)
    import dataclasses

    with pytest.raises(ConfigError, match=r"cross-view weights do not fit this world model \(width 32, heads 2, ffn 64, cross_view_layers 2\)"):
        WorldModel(dataclasses.replace(cfg, cross_view_layers=2))
    with pytest.raises(FileNotFoundError, match="cross-view weights file not found"):
        WorldModel(dataclasses.replace(cfg, cross_view_weights=str(tmp_path / "none.safetensors")))
    with pytest.raises(ConfigError, match="`cross_view_weights` starts the cross_view prompting's own blocks"):
        WorldModelConfig(goal_prompting="early_fusion", cross_view_weights="x")
