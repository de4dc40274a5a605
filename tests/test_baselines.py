"""BC (ViNT/GNM-like) and NoMaD baselines: shapes, sampler, goal masking, learning, checkpoints, data."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from lwmnav.config import ConfigError, from_dict, load_yaml, merge
from lwmnav.data.dataset import LabeledTrajectories, NavDataset
from lwmnav.data.loader import ImageConfig
from lwmnav.data.samples import ActionSamples
from lwmnav.data.synthetic import render_frame, write_synthetic_dataset
from lwmnav.data.trajectory import read_trajectory, write_trajectory
from lwmnav.models.baselines import BCConfig, BCPolicy, ContextEncoderConfig, NoMaDConfig, NoMaDPolicy
from lwmnav.models.baselines.bc import bc_loss
from lwmnav.models.baselines.nomad import nomad_loss
from lwmnav.models.encoders import EncoderConfig
from lwmnav.models.policy_api import WaypointPolicy
from lwmnav.train import baselines
from lwmnav.train.baselines import BCTrainRun, NoMaDLossConfig, NoMaDTrainRun, ActionDataConfig, load_baseline, train_bc, train_nomad
from lwmnav.train.trainer import TrainConfig

SIZE = 32
CONTEXT = ContextEncoderConfig(encoder=EncoderConfig(image_size=SIZE, width=32, depth=1, heads=2), width=32, layers=1, heads=2, ffn=64)


def tiny_bc(**kw) -> BCConfig:
    return BCConfig(context=CONTEXT, hidden=64, **kw)


def tiny_nomad(**kw) -> NoMaDConfig:
    return NoMaDConfig(context=CONTEXT, unet_dims=(16, 32), step_embed=16, distance_hidden=16, **kw)


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("bl") / "ds", num_trajectories=8, length=30, image_size=(SIZE, SIZE))


@pytest.fixture(scope="module")
def batch(data):
    samples = ActionSamples(NavDataset(data).labeled("train_a"), ImageConfig(size=(SIZE, SIZE)), gap_min=1, gap_max=10)
    return torch.utils.data.default_collate([samples[i] for i in range(0, 40, 5)])


def images(n: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(n, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(seed))


# ---------------------------------------------------------------------------------------
# Models


def test_predict_shapes():
    torch.manual_seed(0)
    obs, goal = images(3), images(3, 1)
    for model in (BCPolicy(tiny_bc()), NoMaDPolicy(tiny_nomad())):
        assert isinstance(model, WaypointPolicy) and model.image_size == SIZE
        out = model.predict(obs, goal)
        assert out.waypoints.shape == (3, 8, 3) and out.waypoints.isfinite().all()
        assert out.lengths.dtype == torch.int64 and out.lengths.tolist() == [8, 8, 8]
        assert out.final().shape == (3, 3)
        assert (out.waypoints[..., 2].abs() <= math.pi + 1e-6).all()
        dist = model.predict_distance(obs, goal)
        assert dist.shape == (3,) and dist.isfinite().all()
        with pytest.raises(ValueError, match=r"obs must be \[B, 3, 32, 32\]"):
            model.predict(images(3)[..., :16], goal[..., :16])


def test_nomad_sampler_is_seeded_and_decodes_by_cumsum():
    torch.manual_seed(0)
    model = NoMaDPolicy(tiny_nomad())
    obs, goal = images(4), images(4, 1)
    inc = model.sample(obs, goal, generator=torch.Generator().manual_seed(7))
    assert inc.shape == (4, 8, 2) and inc.isfinite().all()
    assert torch.equal(inc, model.sample(obs, goal, generator=torch.Generator().manual_seed(7)))
    assert not torch.allclose(inc, model.sample(obs, goal, generator=torch.Generator().manual_seed(8)))
    # samples lie in the normalised range [-1, 1] (DDPM clipping), i.e. NoMaD's action_stats box
    lo = torch.tensor(model.cfg.delta_min) * model.cfg.action_scale
    hi = torch.tensor(model.cfg.delta_max) * model.cfg.action_scale
    assert ((inc >= lo - 1e-5) & (inc <= hi + 1e-5)).all()
    wp = model.predict(obs, goal, generator=torch.Generator().manual_seed(7)).waypoints
    torch.testing.assert_close(wp[..., :2], torch.cumsum(inc, dim=1))
    torch.testing.assert_close(wp[..., 2], torch.atan2(inc[..., 1], inc[..., 0]))
    # the normalisation round-trips
    torch.testing.assert_close(model.denormalise(model.normalise(inc)), inc)


def test_nomad_reverse_process_with_its_noise_given_is_diffusers_step():
    """``sample(noise=…)`` (what the ONNX export unrolls) with the noise diffusers' step would
    draw from a generator gives diffusers' own samples, to the bit."""
    torch.manual_seed(0)
    model = NoMaDPolicy(tiny_nomad())
    obs, goal = images(3), images(3, 1)
    want = model.sample(obs, goal, generator=torch.Generator().manual_seed(7))
    g = torch.Generator().manual_seed(7)
    k, _, h = model.noise_shape
    assert (k, h) == (model.cfg.diffusion_steps, model.cfg.horizon)
    # sample draws x_K, then each step's noise but the last one's (t = 0 adds none)
    noise = torch.stack([torch.randn((3, 2, h), generator=g) for _ in range(k)], dim=1)
    torch.testing.assert_close(model.sample(obs, goal, noise=noise), want, rtol=0, atol=0)
    assert not torch.allclose(model.sample(obs, goal, noise=torch.randn_like(noise)), want)
    with pytest.raises(ValueError, match=r"noise must be \[B, K, 2, H\] = \[3, 10, 2, 8\]. Got \[3, 9, 2, 8\]"):
        model.sample(obs, goal, noise=noise[:, 1:])


def test_goal_masking_changes_nomad_context():
    torch.manual_seed(0)
    model = NoMaDPolicy(tiny_nomad())
    obs, goal, other = images(2), images(2, 1), images(2, 2)
    with_goal = model.encode(obs, goal, False)
    masked = model.encode(obs, goal, True)
    assert (with_goal - masked).abs().max() > 1e-3
    assert (with_goal - model.encode(obs, other, False)).abs().max() > 1e-3  # the goal matters when unmasked
    torch.testing.assert_close(masked, model.encode(obs, other, True))  # and not at all when masked
    torch.testing.assert_close(masked, model.encode(obs, None))  # exploration mode: no goal image
    mixed = model.encode(obs, goal, torch.tensor([True, False]))
    torch.testing.assert_close(mixed[0], masked[0])
    torch.testing.assert_close(mixed[1], with_goal[1])
    g = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    explore = model.predict(obs, goal, goal_mask=True, generator=g()).waypoints
    torch.testing.assert_close(explore, model.predict(obs, other, goal_mask=True, generator=g()).waypoints)
    assert not torch.allclose(explore, model.predict(obs, goal, generator=g()).waypoints)


def test_nomad_training_loss_falls(batch):
    torch.manual_seed(0)
    model = NoMaDPolicy(tiny_nomad())
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(30):
        loss, metrics = nomad_loss(model, batch, goal_mask_prob=0.5, distance_weight=0.01)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(metrics["diffusion_loss"])
    assert np.isfinite(losses).all()
    assert 0.7 < np.mean(losses[:3]) < 1.5  # ε-MSE of an untrained network ≈ Var(ε) = 1
    assert np.mean(losses[-5:]) < 0.65 * np.mean(losses[:5])


def test_bc_overfits_a_tiny_batch(batch):
    # Turn each sample's path by its own angle, so that no goal-blind answer fits the batch.
    turn = torch.linspace(-1.2, 1.2, len(batch["gap"]))
    c, s = torch.cos(turn)[:, None], torch.sin(turn)[:, None]
    x, y, yaw = batch["waypoints"].unbind(-1)
    wp, mask = torch.stack([c * x - s * y, s * x + c * y, yaw + turn[:, None]], dim=-1), batch["mask"]
    torch.manual_seed(0)
    model = BCPolicy(tiny_bc())
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(120):
        actions, distance = model(batch["obs"], batch["goal"])
        loss, _ = bc_loss(actions, distance, wp, mask, batch["gap"], model.cfg.action_scale, 0.01)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 20, (losses[0], losses[-1])
    pred = model.predict(batch["obs"], batch["goal"]).waypoints
    err = (pred[..., :2] - wp[..., :2]).norm(dim=-1)[mask].mean()
    mean_path = (wp[..., :2] * mask[..., None]).sum(0) / mask.sum(0)[:, None]  # the best goal-blind answer
    blind = (mean_path - wp[..., :2]).norm(dim=-1)[mask].mean()
    assert err < blind / 4, (err, blind)
    yaw_err = torch.atan2(torch.sin(pred[..., 2] - wp[..., 2]), torch.cos(pred[..., 2] - wp[..., 2])).abs()[mask].mean()
    assert yaw_err < 0.15, yaw_err


def test_bc_loss_ignores_masked_steps():
    wp = torch.zeros(1, 8, 3)
    wp[0, :, 0] = torch.arange(1, 9) * 0.2
    actions = torch.cat([wp[..., :2] / 0.2, torch.ones(1, 8, 1), torch.zeros(1, 8, 1)], dim=-1)
    mask = torch.ones(1, 8, dtype=torch.bool)
    mask[0, 5:] = False
    actions[0, 5:, :2] += 10.0  # wrong only where masked
    loss, metrics = bc_loss(actions, torch.tensor([3.0]), wp, mask, torch.tensor([3]), 0.2, 0.01)
    assert metrics["action_loss"] == pytest.approx(0.0, abs=1e-9) and loss.item() == pytest.approx(0.0, abs=1e-9)
    loss, metrics = bc_loss(actions, torch.tensor([5.0]), wp, mask, torch.tensor([3]), 0.2, 0.5)
    assert metrics["distance_loss"] == pytest.approx(4.0) and loss.item() == pytest.approx(2.0)


# ---------------------------------------------------------------------------------------
# Training runs and checkpoints


def _capture_model(monkeypatch) -> dict:
    seen = {}
    real = baselines.train

    def spy(cfg, model, dataset, **kw):
        seen["model"], seen["dataset"] = model, dataset
        return real(cfg, model, dataset, **kw)

    monkeypatch.setattr(baselines, "train", spy)
    return seen


def _train_cfg(out) -> TrainConfig:
    return TrainConfig(out=str(out), max_steps=3, batch_size=4, workers=0, lr=1e-3, checkpoint_every=100)


def test_bc_checkpoint_round_trip(data, tmp_path, monkeypatch):
    seen = _capture_model(monkeypatch)
    data_cfg = ActionDataConfig(dataset=str(data), gap_min=2, gap_max=10)
    run = BCTrainRun(data=data_cfg, model=tiny_bc(action_scale=1.0), train=_train_cfg(tmp_path / "bc"))
    summary = train_bc(run)
    assert summary["steps"] == 3 and np.isfinite(summary["final_loss"]) and summary["train_samples"] == len(seen["dataset"])
    assert seen["model"].cfg.action_scale == pytest.approx(0.2)  # the dataset's waypoint spacing, set by the trainer
    for f in ("model.safetensors", "baseline.yaml", "config.yaml", "checkpoint/state.json"):
        assert (tmp_path / "bc" / f).is_file(), f
    loaded = load_baseline(tmp_path / "bc")
    assert isinstance(loaded, BCPolicy) and loaded.cfg == seen["model"].cfg
    obs, goal = images(3), images(3, 1)
    model = seen["model"].eval()
    torch.testing.assert_close(loaded.predict(obs, goal).waypoints, model.predict(obs, goal).waypoints, rtol=0, atol=0)
    torch.testing.assert_close(loaded.predict_distance(obs, goal), model.predict_distance(obs, goal), rtol=0, atol=0)
    # a different initialisation would not give the same predictions: the weights were loaded
    assert not torch.allclose(BCPolicy(loaded.cfg).predict(obs, goal).waypoints, model.predict(obs, goal).waypoints)


def test_bc_goal_encoder_may_be_the_correlation_family_and_loads_its_pretrained_weights(tmp_path):
    from safetensors.torch import save_file

    from lwmnav.models.encoders import CorrelationEncoder, ConvTransformerEncoder, build_encoder
    from lwmnav.pipeline import pretrained_family

    enc = EncoderConfig(image_size=SIZE, width=32, depth=1, heads=2)
    torch.manual_seed(3)
    pretrained = build_encoder(dataclasses.replace(enc, kind="correlation", in_chans=6, soft_matches=True))
    save_file(pretrained.state_dict(), str(tmp_path / "encoder.safetensors"))
    context = dataclasses.replace(CONTEXT, goal_kind="correlation", goal_soft_matches=True, goal_weights=str(tmp_path / "encoder.safetensors"))
    policy = BCPolicy(BCConfig(context=context, hidden=64))
    assert isinstance(policy.context.goal_encoder, CorrelationEncoder) and isinstance(policy.context.obs_encoder, ConvTransformerEncoder)
    assert all(torch.equal(policy.context.goal_encoder.state_dict()[k], v) for k, v in pretrained.state_dict().items())
    assert policy.predict(images(2), images(2, 1)).waypoints.shape[0] == 2
    for published_or_unknown in ("dinov2", "dinov2_small", "croco_v2_base"):  # no published checkpoint takes the stacked pair
        with pytest.raises(ConfigError, match="goal_kind"):
            dataclasses.replace(CONTEXT, goal_kind=published_or_unknown)
    with pytest.raises(ConfigError, match="goal_soft_matches"):
        dataclasses.replace(CONTEXT, goal_soft_matches=True)
    # the demo hands the world-model preset's encoder family to the LWM policy and BC, and nothing for conv
    demo = type("Demo", (), {"results": {"wm_preset": {"model": {"encoder": {"kind": "correlation", "soft_matches": True}}}}})()
    assert pretrained_family(demo) == {"kind": "correlation", "soft_matches": True}
    demo.results["wm_preset"] = {"model": {"encoder": {"kind": "conv"}}}
    assert pretrained_family(demo) == {}


def test_nomad_checkpoint_round_trip(data, tmp_path, monkeypatch):
    seen = _capture_model(monkeypatch)
    run = NoMaDTrainRun(data=ActionDataConfig(dataset=str(data)), model=tiny_nomad(), train=_train_cfg(tmp_path / "nomad"))
    summary = train_nomad(run)
    assert summary["steps"] == 3 and np.isfinite(summary["final_loss"])
    loaded = load_baseline(tmp_path / "nomad")
    assert isinstance(loaded, NoMaDPolicy) and loaded.cfg == seen["model"].cfg
    assert loaded.cfg.unet_dims == (16, 32)  # tuples survive the YAML round trip
    obs, goal = images(3), images(3, 1)
    model = seen["model"].eval()
    g = lambda: torch.Generator().manual_seed(5)  # noqa: E731
    expected = model.predict(obs, goal, generator=g()).waypoints
    torch.testing.assert_close(loaded.predict(obs, goal, generator=g()).waypoints, expected, rtol=0, atol=0)
    torch.testing.assert_close(loaded.predict_distance(obs, goal), model.predict_distance(obs, goal), rtol=0, atol=0)
    # a saved config tells the two baselines apart; a folder without one is refused
    assert load_yaml(tmp_path / "nomad" / "baseline.yaml")["kind"] == "nomad"
    with pytest.raises(FileNotFoundError, match="not a BC/NoMaD run folder"):
        load_baseline(tmp_path)
    (tmp_path / "baseline.yaml").write_text("kind: dino_wm\nmodel: {}\n")
    with pytest.raises(ConfigError, match=r"baseline.yaml: `kind` must be one of \['bc', 'nomad'\].*Got kind 'dino_wm'"):
        load_baseline(tmp_path)


# ---------------------------------------------------------------------------------------
# Data: ground-truth action samples


def test_action_samples_match_hand_computed_waypoints(tmp_path):
    # The robot's yaw turns 0.1 rad per keyframe; its path is a line that, seen from keyframe 6
    # (yaw φ = π/2 + 0.6), goes 0.2 m forward and 0.1 m left per keyframe. So in the frame of
    # keyframe 6: w_j = (0.2 j, 0.1 j, 0.1 j).
    n = 12
    k = np.arange(n)
    yaw = np.pi / 2 + 0.1 * k
    phi = yaw[6]
    rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    position = np.stack([0.2 * k, 0.1 * k], axis=1) @ rot.T + np.array([3.0, -1.0])
    frames = [render_frame(x, y, a, (SIZE, SIZE)) for (x, y), a in zip(position, yaw)]
    write_trajectory(tmp_path / "line", frames, position, yaw)
    trajectories = LabeledTrajectories("train_a", [read_trajectory(tmp_path / "line")])
    samples = ActionSamples(trajectories, ImageConfig(size=(SIZE, SIZE)), gap_min=2, gap_max=4, horizon=8)
    assert len(samples) == n - 2  # observations need a goal ≥ gap_min ahead
    item = samples[6]  # keyframe 6: 5 real future steps, then 3 padded with the last
    j = np.minimum(np.arange(1, 9), 5)
    expected = np.stack([0.2 * j, 0.1 * j, 0.1 * j], axis=1)
    np.testing.assert_allclose(item["waypoints"].numpy(), expected, atol=1e-6)
    assert item["mask"].tolist() == [True] * 5 + [False] * 3
    expected_inc = np.where(np.arange(1, 9)[:, None] <= 5, [0.2, 0.1], 0.0)
    np.testing.assert_allclose(item["increments"].numpy(), expected_inc, atol=1e-6)
    gap = int(item["gap"])
    assert 2 <= gap <= 4 and samples.pair(6) == (0, 6, 6 + gap)
    assert item["obs"].shape == item["goal"].shape == (3, SIZE, SIZE)
    from lwmnav.data.loader import load_tensor

    cfg = ImageConfig(size=(SIZE, SIZE))
    torch.testing.assert_close(item["goal"], load_tensor(tmp_path / "line" / f"{6 + gap}.jpg", cfg))
    # near the end the gap is capped by the frames left: keyframe 9 has 2
    assert all(int(samples[(e, 9)]["gap"]) == 2 for e in range(5))


def test_action_samples_are_deterministic(data):
    train_a = NavDataset(data).labeled("train_a")
    a = ActionSamples(train_a, ImageConfig(size=(SIZE, SIZE)), gap_min=1, gap_max=20, seed=3)
    b = ActionSamples(train_a, ImageConfig(size=(SIZE, SIZE)), gap_min=1, gap_max=20, seed=3)
    for key in (0, 17, (2, 5)):
        x, y = a[key], b[key]
        assert set(x) == {"obs", "goal", "waypoints", "increments", "mask", "gap"}
        for name in x:
            assert torch.equal(x[name], y[name]), name
    b.set_epoch(2)
    assert torch.equal(b[5]["gap"], a[(2, 5)]["gap"])
    gaps = lambda ds, epoch: [ds.pair((epoch, i))[2] - ds.pair((epoch, i))[1] for i in range(len(ds))]  # noqa: E731
    assert gaps(a, 0) == gaps(b, 0)
    assert gaps(a, 0) != gaps(a, 1)  # a new draw every epoch
    other = ActionSamples(train_a, ImageConfig(size=(SIZE, SIZE)), gap_min=1, gap_max=20, seed=4)
    assert gaps(a, 0) != gaps(other, 0)
    for i, (ti, t, g) in enumerate(a.pair((0, i)) for i in range(len(a))):
        assert 1 <= g - t <= 20 and g < len(train_a[ti])


# ---------------------------------------------------------------------------------------
# Configs


def test_config_validation_errors():
    cases = [
        (lambda: BCConfig(horizon=0), "`horizon` must be ≥ 1. Got 0"),
        (lambda: BCConfig(action_scale=0), "`action_scale` must be > 0"),
        (lambda: ContextEncoderConfig(width=30, heads=4), "`context.width` must be divisible by `context.heads`. Got 30, 4"),
        (lambda: NoMaDConfig(unet_dims=(64, 100)), "each a positive multiple of `groups` (8). Got [64, 100]"),
        (lambda: NoMaDConfig(horizon=6), "`horizon` must be divisible by 2^(len(unet_dims) - 1) = 4"),
        (lambda: NoMaDConfig(kernel_size=4), "`kernel_size` must be odd"),
        (lambda: NoMaDConfig(delta_min=(1.0, -4.0), delta_max=(0.5, 4.0)), "`delta_min` must be below `delta_max`"),
        (lambda: ActionDataConfig(dataset="d", gap_min=5, gap_max=2), "1 ≤ gap_min ≤ gap_max. Got 5, 2"),
        (lambda: NoMaDLossConfig(goal_mask_prob=1.5), "`loss.goal_mask_prob` must be in [0, 1]. Got 1.5"),
        (lambda: BCTrainRun(train=TrainConfig(out="x")), "`data.dataset` must name a dataset folder"),
        (lambda: NoMaDTrainRun(data=ActionDataConfig(dataset="d")), "`train.out` must name a run folder"),
        (lambda: from_dict(BCTrainRun, {"model": {"hiden": 3}}), "unknown config field(s) model.hiden"),
        (lambda: from_dict(NoMaDTrainRun, {"model": {"beta_schedule": "cosine"}}), "`model.beta_schedule` must be one of"),
    ]
    for make, message in cases:
        with pytest.raises(ConfigError) as info:
            make()
        assert message in str(info.value), (message, str(info.value))
    with pytest.raises(ValueError, match="gap_min ≤ gap_max"):
        ActionSamples(None, ImageConfig(), gap_min=0, gap_max=3)


@pytest.mark.parametrize("preset, run_cls, model_cls", [("bc-tiny", BCTrainRun, BCPolicy), ("nomad-tiny", NoMaDTrainRun, NoMaDPolicy)])
def test_presets_load(preset, run_cls, model_cls):
    run = from_dict(run_cls, merge(load_yaml(f"configs/policy/{preset}.yaml"), {"data": {"dataset": "d"}, "train": {"out": "o"}}))
    assert run.model.context.encoder.image_size == 64 and run.model.horizon == 8
    model = model_cls(dataclasses.replace(run.model))
    out = model.predict(torch.zeros(1, 3, 64, 64), torch.zeros(1, 3, 64, 64))
    assert out.waypoints.shape == (1, 8, 3)


def test_goal_weights_load_a_pretrained_fused_encoder_into_the_goal_encoder_only(tmp_path):
    from lwmnav.models.encoders import EncoderWeightsError, build_encoder
    from lwmnav.train.encoder import save_pretrained_encoder

    fused_cfg = dataclasses.replace(CONTEXT.encoder, in_chans=6)
    torch.manual_seed(3)
    fused = build_encoder(fused_cfg)
    save_pretrained_encoder(fused, fused_cfg, tmp_path)
    policy = BCPolicy(BCConfig(context=dataclasses.replace(CONTEXT, goal_weights=str(tmp_path / "encoder.safetensors")), hidden=64))
    for k, v in fused.state_dict().items():
        torch.testing.assert_close(policy.context.goal_encoder.state_dict()[k], v)
    plain = BCPolicy(tiny_bc())
    assert not torch.equal(plain.context.goal_encoder.state_dict()["stem.0.weight"], fused.state_dict()["stem.0.weight"])
    with pytest.raises(EncoderWeightsError):  # a 6-channel file does not fit the 3-channel observation encoder
        BCPolicy(BCConfig(context=dataclasses.replace(CONTEXT, encoder=dataclasses.replace(CONTEXT.encoder, weights=str(tmp_path / "encoder.safetensors"))),
                          hidden=64))
