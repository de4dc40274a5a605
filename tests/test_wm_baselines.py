"""DINO-WM and NWM baseline world models: actions, masks, schedulers, scoring, training, run folders."""

import math

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from lwmnav.actions import CandidateSet
from lwmnav.config import ConfigError, load_yaml
from lwmnav.data.dataset import NavDataset
from lwmnav.data.loader import ImageConfig
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.models.baselines import NWM, DinoWM, DinoWMConfig, NWMConfig
from lwmnav.models.baselines.dino_wm import dino_wm_loss, step_actions
from lwmnav.models.baselines.nwm import nwm_loss
from lwmnav.models.encoders import EncoderConfig, build_encoder
from lwmnav.runs import RunDir
from lwmnav.train import wm_baselines
from lwmnav.train.trainer import MODEL_FILE, TrainConfig, save_weights
from lwmnav.train.vocabulary import CANDIDATES_FILE, VocabularyConfig, fit_vocabulary
from lwmnav.train.wm_baselines import (
    DinoWMTrainRun,
    FrameWindows,
    FutureFrames,
    NWMTrainRun,
    WMBaselineDataConfig,
    load_wm_baseline,
    train_dino_wm,
    train_nwm,
)

SIZE = 32
H = 8
ENCODER = EncoderConfig(image_size=SIZE, patch_size=8, width=32, depth=1, heads=2, frozen=True)


def tiny_dino(**kw) -> DinoWMConfig:
    kw.setdefault("encoder", ENCODER)
    return DinoWMConfig(width=32, depth=1, heads=2, ffn=64, history=2, action_dim=8, horizon=H, **kw)


def tiny_nwm(**kw) -> NWMConfig:
    return NWMConfig(
        image_size=SIZE, patch_size=8, width=32, depth=1, heads=2, ffn=64, horizon=H, train_timesteps=100, sampling_steps=3, **kw
    )


def train_cfg(out, steps: int) -> TrainConfig:
    return TrainConfig(out=str(out), max_steps=steps, batch_size=8, lr=2e-3, warmup_fraction=0.0, workers=0, checkpoint_every=1000)


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("wmb") / "ds", num_trajectories=10, length=30, image_size=(SIZE, SIZE))


@pytest.fixture(scope="module")
def encoder_file(tmp_path_factory):
    """A stand-in for `lwmnav train encoder`'s output: the state dict build_encoder(cfg) loads."""
    torch.manual_seed(7)
    path = tmp_path_factory.mktemp("enc") / "encoder.safetensors"
    save_file({k: v.contiguous() for k, v in build_encoder(ENCODER).state_dict().items()}, str(path))
    return path


def images(n: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(n, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(seed))


def candidates(b: int, m: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    steps = torch.rand(b, m, H, 1, generator=g) * 0.3
    turn = torch.cumsum(torch.randn(b, m, H, 1, generator=g) * 0.2, dim=2)
    xy = torch.cumsum(torch.cat([steps * torch.cos(turn), steps * torch.sin(turn)], dim=-1), dim=2)
    return torch.cat([xy, turn], dim=-1)


def randomise(model: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """Break the zero initialisations (adaLN-Zero, output layers) so outputs depend on the inputs."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            if p.requires_grad:
                p.add_(torch.randn(p.shape, generator=g) * 0.05)
    return model.eval()


def save_run(kind: str, model: torch.nn.Module, out) -> None:
    out.mkdir(parents=True, exist_ok=True)
    wm_baselines.save_model_config(kind, model, out)
    save_weights(model, out / MODEL_FILE)


# ---------------------------------------------------------------------------------------
# DINO-WM


def test_step_actions_are_moves_in_the_previous_frame():
    # forward 1 m, turn left on the spot, then forward 1 m along the new heading (world +y)
    wp = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, math.pi / 2], [1.0, 1.0, math.pi / 2]])
    moves = step_actions(wp)
    expected = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2], [1.0, 0.0, 0.0]])
    assert torch.allclose(moves, expected, atol=1e-6)
    # the same path seen from a rotated observation frame gives the same moves after step 1
    c, s = math.cos(0.7), math.sin(0.7)
    rotated = torch.stack([c * wp[:, 0] - s * wp[:, 1], s * wp[:, 0] + c * wp[:, 1], wp[:, 2] + 0.7], dim=-1)
    assert torch.allclose(step_actions(rotated)[1:], expected[1:], atol=1e-5)


def test_dino_wm_predictor_is_frame_causal_and_rollout_is_autoregressive():
    torch.manual_seed(0)
    model = DinoWM(tiny_dino()).eval()
    n, d = model.tokens, model.feature_dim
    z = torch.randn(3, 2, n, d)
    actions = torch.randn(3, 2, 3)
    out = model.predict(z, actions)
    z2 = z.clone()
    z2[:, 1] += 1.0  # a change in frame 1 ...
    out2 = model.predict(z2, actions)
    assert torch.equal(out[:, 0], out2[:, 0])  # ... cannot reach frame 0's prediction
    assert not torch.allclose(out[:, 1], out2[:, 1])
    with pytest.raises(ValueError, match="at most 2 frames"):
        model.predict(torch.randn(1, 3, n, d), torch.randn(1, 3, 3))

    obs, goal, cand = images(2), images(2, 1), candidates(2, 5)
    full = model.score(obs, goal, cand)
    assert full.shape == (2, 5, H) and full.isfinite().all()
    # step j's score depends on the first j actions only
    assert torch.allclose(model.score(obs, goal, cand[:, :, :3]), full[..., :3], atol=1e-6)
    # chunking the rollout does not change it
    model.cfg.chunk_size = 3
    assert torch.allclose(model.score(obs, goal, cand), full, atol=1e-5)
    # step 1 is one predictor pass from the observation's features
    z0, zg = model.features(obs), model.features(goal)
    first = model.predict(z0[:, None], step_actions(cand)[:, 0, :1])[:, 0]
    assert torch.allclose(full[:, 0, 0], -(first - zg).pow(2).mean(dim=(-2, -1)), atol=1e-6)


def test_dino_wm_score_shapes_and_save_load(tmp_path, encoder_file):
    torch.manual_seed(0)
    model = DinoWM(tiny_dino(encoder=EncoderConfig(**{**vars(ENCODER), "weights": str(encoder_file)}))).eval()
    assert isinstance(model.image_size, int) and model.image_size == SIZE
    obs, goal, cand = images(2), images(2, 1), candidates(2, 4)
    scores = model.score(obs, goal, cand)
    assert scores.shape == (2, 4, H)
    single = model.score(obs[1], goal[1], cand[1])
    assert single.shape == (4, H) and torch.allclose(single, scores[1], atol=1e-6)
    shared = model.score(obs, goal, cand[0])  # one candidate set for the whole batch
    assert shared.shape == (2, 4, H)
    plan = model.plan(obs[0], goal[0], cand[0])
    assert plan.scores.shape == (4, H) and torch.equal(plan.goal_pose, cand[0, plan.index, plan.step])
    with pytest.raises(ValueError, match="obs must be"):
        model.score(images(2)[..., :16], goal[..., :16], cand)

    save_run("dino_wm", model, tmp_path / "run")
    saved = load_yaml(RunDir(tmp_path / "run").model_config_file("wm_baseline"))
    assert saved["kind"] == "dino_wm" and saved["model"]["encoder"]["weights"] == ""
    loaded = load_wm_baseline(tmp_path / "run")
    assert isinstance(loaded, DinoWM) and loaded.image_size == SIZE
    assert torch.equal(loaded.score(obs, goal, cand), scores)


def test_train_dino_wm_keeps_the_encoder_and_learns(data, encoder_file, tmp_path):
    run = DinoWMTrainRun(
        data=WMBaselineDataConfig(dataset=str(data)),
        model=tiny_dino(encoder=EncoderConfig(**{**vars(ENCODER), "weights": str(encoder_file)})),
        train=train_cfg(tmp_path / "run", 40),
    )
    summary = train_dino_wm(run)
    out = tmp_path / "run"
    assert summary["steps"] == 40 and 0 < summary["trainable_parameters"] < summary["parameters"]
    for f in (MODEL_FILE, "wm_baseline.yaml", "config.yaml", CANDIDATES_FILE, "tokenizer.safetensors"):
        assert (out / f).is_file(), f
    # the same 64 candidates an LWM run on this dataset and horizon scores
    fit_vocabulary(VocabularyConfig(dataset=str(data), out=str(tmp_path / "lwm"), horizon=H, seed=run.train.seed))
    ours, lwm = CandidateSet.load(out / CANDIDATES_FILE), CandidateSet.load(tmp_path / "lwm" / CANDIDATES_FILE)
    assert ours.sequences.shape == (64, H, 3) and np.array_equal(ours.sequences, lwm.sequences)

    trained = load_wm_baseline(out)
    pretrained = load_file(str(encoder_file))
    state = trained.encoder.state_dict()
    assert set(state) == set(pretrained) and all(torch.equal(state[k], pretrained[k]) for k in pretrained)

    windows = FrameWindows(NavDataset(data).labeled("train_a"), ImageConfig(size=(SIZE, SIZE)), history=2)
    batch = torch.utils.data.default_collate([windows[i] for i in range(0, 40, 5)])
    assert batch["frames"].shape == (8, 3, 3, SIZE, SIZE) and batch["waypoints"].shape == (8, 2, 3)
    torch.manual_seed(run.train.seed)
    untrained = DinoWM(run.model).eval()  # the initialisation training started from
    with torch.no_grad():
        before, _ = dino_wm_loss(untrained, batch)
        after, _ = dino_wm_loss(trained, batch)
    assert after < 0.7 * before, (float(before), float(after))


def test_dino_wm_config_errors(tmp_path, data):
    with pytest.raises(ConfigError, match="frozen"):
        tiny_dino(encoder=EncoderConfig(image_size=SIZE, width=32, depth=1, heads=2, frozen=False))
    with pytest.raises(ConfigError, match="`model.history` must be ≥ 1. Got 0"):
        DinoWMConfig(history=0)
    with pytest.raises(ConfigError, match="`model.width` must be a positive multiple of `model.heads`"):
        DinoWMConfig(width=30, heads=4)
    with pytest.raises(ConfigError, match="`model.encoder.weights` must name"):
        DinoWMTrainRun(data=WMBaselineDataConfig(dataset=str(data)), model=tiny_dino(), train=train_cfg(tmp_path, 1))
    missing = EncoderConfig(**{**vars(ENCODER), "weights": str(tmp_path / "nope.safetensors")})
    run = DinoWMTrainRun(data=WMBaselineDataConfig(dataset=str(data)), model=tiny_dino(encoder=missing), train=train_cfg(tmp_path, 1))
    with pytest.raises(ConfigError, match="not a file"):
        train_dino_wm(run)


# ---------------------------------------------------------------------------------------
# NWM


def test_nwm_schedulers_round_trip():
    model = NWM(tiny_nwm())
    train_s, sampler = model.train_scheduler, model.sampler
    # sampling inverts exactly the noising training used
    assert torch.equal(train_s.alphas_cumprod, sampler.alphas_cumprod)
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(4, 3, SIZE, SIZE, generator=g) * 2 - 1
    noise = torch.randn(4, 3, SIZE, SIZE, generator=g)
    t = torch.tensor([0, 10, 50, 99])
    xt = train_s.add_noise(x0, noise, t)
    abar = train_s.alphas_cumprod[t].view(-1, 1, 1, 1)
    assert torch.allclose((xt - (1 - abar).sqrt() * noise) / abar.sqrt(), x0, atol=1e-4)
    sampler.set_timesteps(model.cfg.sampling_steps)
    timesteps = [int(v) for v in sampler.timesteps]
    assert timesteps[0] == model.cfg.train_timesteps - 1  # trailing spacing: sampling starts from pure noise
    for k in timesteps:
        xk = train_s.add_noise(x0, noise, torch.full((4,), k))
        out = sampler.step(noise, k, xk)  # the true noise as the model's prediction
        assert torch.allclose(out.pred_original_sample, x0, atol=1e-4), k
    assert torch.allclose(out.prev_sample, x0, atol=1e-4)  # the last step lands on x0


def test_nwm_score_shape_determinism_and_unscored_steps():
    torch.manual_seed(0)
    model = randomise(NWM(tiny_nwm(score_every=4)))
    assert model.distance_kind == "pixel" and not hasattr(model, "distance_encoder")
    assert isinstance(model.image_size, int) and model.image_size == SIZE
    obs, goal, cand = images(2), images(2, 1), candidates(2, 5)
    scores = model.score(obs, goal, cand)
    assert scores.shape == (2, 5, H)
    scored = torch.zeros(H, dtype=torch.bool)
    scored[[3, 7]] = True  # every 4th step and the last: steps 4 and 8
    assert scores[..., scored].isfinite().all()
    assert torch.isneginf(scores[..., ~scored]).all()
    assert torch.equal(model.score(obs, goal, cand), scores)  # seeded sampling noise
    assert scores[0, :, 3].unique().numel() == 5  # the action changes the generated frame
    # a sample scores the same alone as in a batch, and whatever the chunk size
    assert torch.allclose(model.score(obs[1], goal[1], cand[1]), scores[1], atol=1e-5)
    model.cfg.score_chunk = 7
    assert torch.allclose(model.score(obs, goal, cand), scores, atol=1e-5)
    plan = model.plan(obs[0], goal[0], cand[0])
    assert plan.step in (3, 7)

    model.cfg.score_steps = (2, 5)
    explicit = model.score(obs, goal, cand)
    assert explicit[..., [1, 4]].isfinite().all() and torch.isneginf(explicit[..., [0, 2, 3, 5, 6, 7]]).all()
    with pytest.raises(ValueError, match="go beyond"):
        model.score(obs, goal, cand[:, :, :4])
    model.cfg.score_steps = ()
    with pytest.raises(ValueError, match="time offsets ≤ horizon"):
        model.score(obs, goal, torch.cat([cand, cand], dim=2))


@pytest.mark.parametrize("distance", ["pixel", "encoder"])
def test_nwm_save_load_gives_identical_scores(tmp_path, encoder_file, distance):
    torch.manual_seed(0)
    weights = str(encoder_file) if distance == "encoder" else ""
    model = randomise(NWM(tiny_nwm(distance_encoder=EncoderConfig(**{**vars(ENCODER), "weights": weights}))))
    assert model.distance_kind == distance  # auto: the encoder when its weights are named
    if distance == "encoder":
        assert not any(p.requires_grad for p in model.distance_encoder.parameters())
    obs, goal, cand = images(2), images(2, 1), candidates(2, 3)
    scores = model.score(obs, goal, cand)
    save_run("nwm", model, tmp_path / "run")
    saved = load_yaml(RunDir(tmp_path / "run").model_config_file("wm_baseline"))
    assert saved["kind"] == "nwm" and saved["model"]["distance"] == distance
    assert saved["model"]["distance_encoder"]["weights"] == ""
    loaded = load_wm_baseline(tmp_path / "run")
    assert isinstance(loaded, NWM) and loaded.distance_kind == distance
    assert torch.equal(loaded.score(obs, goal, cand), scores)


def test_train_nwm_learns(data, tmp_path):
    run = NWMTrainRun(data=WMBaselineDataConfig(dataset=str(data)), model=tiny_nwm(), train=train_cfg(tmp_path / "run", 80))
    summary = train_nwm(run)
    out = tmp_path / "run"
    assert summary["steps"] == 80 and summary["trainable_parameters"] == summary["parameters"]
    for f in (MODEL_FILE, "wm_baseline.yaml", "config.yaml", CANDIDATES_FILE, "tokenizer.safetensors"):
        assert (out / f).is_file(), f
    assert CandidateSet.load(out / CANDIDATES_FILE).sequences.shape == (64, H, 3)

    pairs = FutureFrames(NavDataset(data).labeled("train_a"), ImageConfig(size=(SIZE, SIZE)), horizon=H)
    items = [pairs[i] for i in range(0, 40, 5)]
    assert all(1 <= int(it["offset"]) <= H for it in items)
    batch = torch.utils.data.default_collate(items)
    trained = load_wm_baseline(out)
    torch.manual_seed(run.train.seed)
    untrained = NWM(run.model)
    losses = []
    for model in (untrained, trained):
        torch.manual_seed(1)  # the same noise and diffusion steps for both
        with torch.no_grad():
            losses.append(float(nwm_loss(model, batch)[0]))
    assert losses[1] < 0.92 * losses[0], losses
    scores = trained.score(batch["obs"][:2], batch["target"][:2], candidates(2, 3))
    assert scores.shape == (2, 3, H)


def test_nwm_config_and_run_folder_errors(tmp_path, data):
    with pytest.raises(ConfigError, match="`model.image_size` must be a multiple of `model.patch_size`"):
        NWMConfig(image_size=30, patch_size=8)
    with pytest.raises(ConfigError, match=r"`model.score_steps` must be distinct steps in \[1, horizon = 8\]. Got \[9\]"):
        NWMConfig(horizon=8, score_steps=(9,))
    with pytest.raises(ConfigError, match="`model.sampling_steps` must be in"):
        NWMConfig(train_timesteps=10, sampling_steps=20)
    with pytest.raises(ConfigError, match="`model.distance_encoder.weights` must name"):
        NWMTrainRun(data=WMBaselineDataConfig(dataset=str(data)), model=tiny_nwm(distance="encoder"), train=train_cfg(tmp_path, 1))
    with pytest.raises(ConfigError, match="`data.dataset` must name a dataset folder"):
        NWMTrainRun(model=tiny_nwm(), train=train_cfg(tmp_path, 1))
    with pytest.raises(FileNotFoundError, match="not a DINO-WM/NWM run folder"):
        load_wm_baseline(tmp_path)
    RunDir(tmp_path).model_config_file("wm_baseline").write_text("kind: lwm\nmodel: {}\n")
    with pytest.raises(ConfigError, match="`kind` must be one of"):
        load_wm_baseline(tmp_path)
