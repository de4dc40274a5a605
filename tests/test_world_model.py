"""The latent world model: shapes, causality, labels, losses, persistence, encoders."""

import dataclasses
import math

import pytest
import torch

from lwmnav.config import ConfigError
from lwmnav.models.encoders import EncoderConfig, EncoderWeightsError, build_encoder, dinov2_small, load_dinov2_weights
from lwmnav.models.world_model import (
    WMLossConfig,
    WorldModel,
    WorldModelConfig,
    compatibility_loss,
    goal_distances,
    log_distance_label,
)
from lwmnav.models.registry import load_weights, save_weights


def tiny(goal_prompting="none", kind="conv"):
    torch.manual_seed(0)
    enc = EncoderConfig(kind=kind, image_size=32, patch_size=8, width=32, depth=1, heads=2)
    return WorldModel(WorldModelConfig(encoder=enc, goal_prompting=goal_prompting, width=32, horizon=6, predictor_layers=2,
                                       discriminator_layers=1, heads=2, ffn=64, action_hidden=32)).eval()


@pytest.mark.parametrize("prompting", ["none", "cross_view", "early_fusion"])
@pytest.mark.parametrize("kind", ["conv", "vit"])
def test_shapes_and_causal_masking(prompting, kind):
    model = tiny(prompting, kind)
    obs, goal = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    wp = torch.randn(2, 4, 6, 3)
    c = model(obs, goal, wp).scores
    assert c.shape == (2, 4, 6)
    j = 3
    changed = wp.clone()
    changed[:, :, j] += 5.0
    c2 = model(obs, goal, changed).scores
    torch.testing.assert_close(c2[..., :j], c[..., :j])  # steps before j never see step j
    assert not torch.allclose(c2[..., j:], c[..., j:])
    # several goals per observation = the same as one goal at a time
    goals = torch.randn(2, 3, 3, 32, 32)
    cg = model(obs, goals, wp).scores
    assert cg.shape == (2, 3, 4, 6)
    torch.testing.assert_close(cg[:, 1], model(obs, goals[:, 1], wp).scores, atol=1e-5, rtol=1e-5)
    # scoring: one observation against M candidates
    assert model.score(obs[0], goal[0], wp[0]).shape == (4, 6)
    plan = model.plan(obs[0], goal[0], wp[0])
    assert plan.scores[plan.index, plan.step] == plan.scores.max()
    torch.testing.assert_close(plan.goal_pose, wp[0, plan.index, plan.step])
    assert plan.waypoints.shape == (plan.step + 1, 3)


def test_goal_matters_only_where_it_should():
    obs, wp = torch.randn(1, 3, 32, 32), torch.randn(1, 2, 6, 3)
    goal_a, goal_b = torch.randn(1, 3, 32, 32), torch.randn(1, 3, 32, 32)
    model = tiny("none")
    with torch.no_grad():
        assert not torch.allclose(model(obs, goal_a, wp).scores, model(obs, goal_b, wp).scores)
        # without goal prompting the goal reaches the scores through the discriminator only:
        # the observation's tokens and the predicted latents are the same for any goal
        ctx_a, ctx_b = model.encode(obs, goal_a), model.encode(obs, goal_b)
        assert torch.equal(ctx_a.obs, ctx_b.obs) and not torch.allclose(ctx_a.goal, ctx_b.goal)
        assert torch.equal(model.predict(ctx_a.obs, wp), model.predict(ctx_b.obs, wp))
        # with goal prompting the observation's tokens do see the goal
        for prompting in ("cross_view", "early_fusion"):
            prompted = tiny(prompting)
            assert not torch.allclose(prompted.encode(obs, goal_a).obs, prompted.encode(obs, goal_b).obs)


def test_labels_hand_computed():
    wp = torch.tensor([[[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], [[0.0, 1.0, 0.0], [0.0, 2.0, math.pi]]]])  # [1, 2, 2, 3]
    goal = torch.tensor([[2.0, 0.0]])
    d = goal_distances(wp, goal)
    torch.testing.assert_close(d, torch.tensor([[[1.0, 0.0], [math.sqrt(5), math.sqrt(8)]]]))
    torch.testing.assert_close(log_distance_label(d), -torch.log(d + 0.01))
    assert float(log_distance_label(torch.tensor(0.0))) == pytest.approx(-math.log(0.01))
    dy = goal_distances(wp, goal, yaw_weight=0.5, goal_yaw=torch.tensor([0.0]))
    assert float(dy[0, 1, 1]) == pytest.approx(math.sqrt(8) + 0.5 * math.pi)


@pytest.mark.parametrize("kind", ["mse_log", "mse", "infonce", "contrastive_ranking"])
def test_each_loss_decreases_on_a_tiny_batch(kind):
    model = tiny("none").train()
    torch.manual_seed(1)
    obs, goal = torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32)
    wp = torch.randn(4, 5, 6, 3) * 0.5
    mask = torch.ones(4, 5, 6, dtype=torch.bool)
    mask[:, 2, 4:] = False
    steps = torch.tensor([2, 3, 6, 1])
    d = goal_distances(wp, wp[torch.arange(4), 0, steps - 1, :2])
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    g = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(40):
        loss = compatibility_loss(model(obs, goal, wp).scores, d, mask, steps, kind, generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses[::8]


def test_infonce_positive_is_ground_truth_at_goal_step():
    scores = torch.full((1, 2, 3), -10.0)
    scores[0, 0, 1] = 10.0  # candidate 0, step 2
    d = torch.ones(1, 2, 3)
    mask = torch.ones(1, 2, 3, dtype=torch.bool)
    assert float(compatibility_loss(scores, d, mask, torch.tensor([2]), "infonce")) < 1e-6
    assert float(compatibility_loss(scores, d, mask, torch.tensor([3]), "infonce")) > 10


def test_save_load_gives_identical_scores(tmp_path):
    model = tiny("cross_view")
    obs, goal, wp = torch.randn(3, 32, 32), torch.randn(3, 32, 32), torch.randn(8, 6, 3)
    save_weights(model, tmp_path / "m.safetensors")
    other = tiny("cross_view")
    torch.nn.init.normal_(other.head.weight)
    load_weights(other, tmp_path / "m.safetensors")
    torch.testing.assert_close(other.score(obs, goal, wp), model.score(obs, goal, wp), rtol=0, atol=0)
    with pytest.raises(ValueError, match="do not match the model"):
        load_weights(tiny("none"), tmp_path / "m.safetensors")


@pytest.mark.parametrize("prompting", ["none", "cross_view", "early_fusion"])
def test_bfloat16_inference_takes_float32_inputs_and_keeps_the_ranking(prompting):
    import copy

    model = tiny(prompting)
    torch.manual_seed(1)
    obs, goal, wp = torch.rand(4, 3, 32, 32), torch.rand(4, 3, 32, 32), torch.randn(4, 8, 6, 3) * 0.5
    half_model = copy.deepcopy(model).to(torch.bfloat16)
    full = model.score(obs, goal, wp)
    half = half_model.score(obs, goal, wp)
    assert half.dtype == torch.float32 and half.shape == full.shape
    # bfloat16 keeps 8 mantissa bits: scores agree to about 1 % of their spread
    assert (half - full).abs().max() < 0.05 * (full.max() - full.min())
    rank = lambda x: x.flatten(1).argsort(dim=1).argsort(dim=1).float()
    corr = torch.stack([torch.corrcoef(torch.stack([a, b]))[0, 1] for a, b in zip(rank(full), rank(half))])
    assert corr.min() > 0.95
    plan = half_model.plan(obs[0], goal[0], wp[0])
    assert plan.waypoints.dtype == torch.float32  # the candidates themselves, not rounded copies


def test_load_scorer_precision(tmp_path):
    from lwmnav.config import ConfigError
    from lwmnav.eval.wm_metrics import load_scorer

    with pytest.raises(ConfigError, match="precision"):
        load_scorer(tmp_path, "float16")


def test_dinov2_loads_a_meta_format_checkpoint(tmp_path):
    """Meta's release: 518 px position embeddings (37×37 + cls), mask_token, ls*.gamma keys."""
    torch.manual_seed(0)
    meta = dinov2_small(518)
    state = {k: v.clone() for k, v in meta.state_dict().items()}
    state["mask_token"] = torch.zeros(1, 384)
    assert state["pos_embed"].shape == (1, 37 * 37 + 1, 384) and "blocks.0.ls1.gamma" in state
    torch.save(state, tmp_path / "dinov2_vits14_pretrain.pth")
    cfg = EncoderConfig(kind="dinov2_small", image_size=56, weights=str(tmp_path / "dinov2_vits14_pretrain.pth"), frozen=True)
    enc = build_encoder(cfg)
    tokens = enc(torch.randn(1, 3, 56, 56))
    assert tokens.shape == (1, 16, 384)
    torch.testing.assert_close(enc.model.blocks[3].attn.qkv.weight, state["blocks.3.attn.qkv.weight"])
    assert not any(p.requires_grad for p in enc.parameters())
    croco_like = {"enc_blocks.0.attn.qkv.weight": torch.zeros(3)}
    torch.save({"model": croco_like}, tmp_path / "croco.pth")
    with pytest.raises(EncoderWeightsError, match="a CroCo checkpoint.*use a CroCo preset"):
        load_dinov2_weights(dinov2_small(56), tmp_path / "croco.pth")
    with pytest.raises(FileNotFoundError, match="never downloaded"):
        load_dinov2_weights(dinov2_small(56), tmp_path / "missing.pth")


def test_pose_head_learns_the_goal_pose_beside_the_scores():
    torch.manual_seed(0)
    enc = EncoderConfig(kind="conv", image_size=32, patch_size=8, width=32, depth=1, heads=2, stem_blocks=1)
    model = WorldModel(WorldModelConfig(encoder=enc, goal_prompting="early_fusion", width=32, horizon=6, predictor_layers=1,
                                        discriminator_layers=1, heads=2, ffn=64, action_hidden=32, pose_head=True),
                       loss=WMLossConfig(pose_weight=1.0))
    obs, goal = torch.randn(4, 3, 32, 32), torch.randn(4, 1, 3, 32, 32)
    wp = torch.randn(4, 3, 6, 3) * 0.5
    batch = {"obs": obs, "goal": goal, "waypoints": wp, "mask": torch.ones(4, 3, 6, dtype=torch.bool),
             "goal_step": torch.tensor([[2], [3], [6], [1]])}
    scores, pose, events = model(obs, goal, wp, with_pose=True)
    assert scores.shape == (4, 1, 3, 6) and pose.shape == (4, 1, 4) and events is None
    torch.testing.assert_close(scores, model(obs, goal, wp).scores)  # the head changes no score
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    first = None
    for _ in range(40):
        loss, logs = model.loss(batch)
        first = first if first is not None else logs["pose_loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert logs["pose_loss"] < 0.5 * first
    with pytest.raises(ValueError, match="no pose head"):
        tiny("early_fusion").goal_pose(None)


def test_pose_head_needs_goal_prompting_and_the_loss_needs_the_head(tmp_path):
    from lwmnav.config import ConfigError, from_dict
    from lwmnav.train.wm import WMTrainRun

    with pytest.raises(ConfigError, match="pose_head"):
        WorldModelConfig(pose_head=True)
    (tmp_path / "data").mkdir()
    with pytest.raises(ConfigError, match="go together"):
        from_dict(WMTrainRun, {"data": {"dataset": str(tmp_path / "data")}, "loss": {"pose_weight": 1.0},
                               "train": {"out": str(tmp_path / "run")}})
    with pytest.raises(ConfigError, match="go together"):
        from_dict(WMTrainRun, {"data": {"dataset": str(tmp_path / "data")}, "model": {"goal_prompting": "early_fusion", "pose_head": True},
                               "train": {"out": str(tmp_path / "run")}})


def test_stem_blocks_add_residual_depth_and_keep_old_checkpoints_loadable():
    plain = build_encoder(EncoderConfig(kind="conv", image_size=32, patch_size=8, width=32, depth=1, heads=2))
    deep = build_encoder(EncoderConfig(kind="conv", image_size=32, patch_size=8, width=32, depth=1, heads=2, stem_blocks=2))
    assert deep(torch.randn(2, 3, 32, 32)).shape == plain(torch.randn(2, 3, 32, 32)).shape == (2, 16, 32)
    assert sum(p.numel() for p in deep.parameters()) > sum(p.numel() for p in plain.parameters())
    # stem_blocks 0 is the original layout: its state dict keys are unchanged
    assert {k for k in plain.state_dict() if k.startswith("stem.")} == {f"stem.{i}.{p}" for i in (0, 1, 3, 4, 6, 7) for p in ("weight", "bias")}


def test_correlation_encoder_finds_where_each_observation_patch_is_in_the_goal():
    torch.manual_seed(0)
    cfg = dict(image_size=64, patch_size=8, width=32, depth=1, heads=2, in_chans=6)
    corr = build_encoder(EncoderConfig(kind="correlation", **cfg)).eval()
    fused = []
    corr.fuse.register_forward_hook(lambda module, args, out: fused.append(args[0]))
    obs = torch.randn(2, 3, 64, 64)
    goal = torch.roll(obs, shifts=8, dims=3)  # the same view one patch to the right
    with torch.no_grad():
        assert corr(torch.cat([obs, goal], dim=1)).shape == (2, 64, 32)
    grid, width = 8, 32
    volume = fused[0][..., 2 * width: 2 * width + grid * grid]  # each observation patch against every goal patch
    best = volume.argmax(dim=-1).view(2, grid, grid)
    rows, cols = torch.meshgrid(torch.arange(grid), torch.arange(grid), indexing="ij")
    inner = (cols >= 1) & (cols <= grid - 3) & (rows >= 1) & (rows <= grid - 2)  # away from the borders and the roll's seam
    expected = rows * grid + cols + 1
    assert (best[:, inner] == expected[inner]).float().mean() >= 0.9
    # soft matches: the same views give each inner patch a displacement of one patch to the right
    matched = build_encoder(EncoderConfig(kind="correlation", soft_matches=True, **cfg)).eval()
    with torch.no_grad():
        matched.match_log_temperature.fill_(math.log(20.0))  # a sharp soft-argmax, as training can learn it
    fused.clear()
    matched.fuse.register_forward_hook(lambda module, args, out: fused.append(args[0]))
    with torch.no_grad():
        matched(torch.cat([obs, goal], dim=1))
    start = 2 * width + 2 * (grid * grid + (grid // 2) ** 2)
    shift, weight = fused[0][..., start: start + 2].view(2, grid, grid, 2), fused[0][..., start + 2].view(2, grid, grid)
    torch.testing.assert_close(shift[:, inner].median(dim=1).values, torch.tensor([[1.0, 0.0]] * 2), atol=0.05, rtol=0)
    assert weight[:, inner].median() > 0.9
    # the same views, unshifted: no displacement
    fused.clear()
    with torch.no_grad():
        matched(torch.cat([obs, obs], dim=1))
    assert fused[0][..., start: start + 2].abs().median() < 0.05
    with pytest.raises(ConfigError, match="in_chans 6"):
        build_encoder(EncoderConfig(kind="correlation", **{**cfg, "in_chans": 3}))
    with pytest.raises(ConfigError, match="even"):
        EncoderConfig(kind="correlation", image_size=24, patch_size=8, width=32, heads=2, in_chans=6)
    with pytest.raises(ConfigError, match="early_fusion"):
        WorldModelConfig(encoder=EncoderConfig(kind="correlation"), goal_prompting="cross_view")
    # the early-fusion world model builds it with its 6 channels, and its goal reaches the observation's tokens
    wm = tiny("early_fusion", "correlation")
    obs, goal_a, goal_b = torch.randn(1, 3, 32, 32), torch.randn(1, 3, 32, 32), torch.randn(1, 3, 32, 32)
    with torch.no_grad():
        assert wm(obs, goal_a, torch.randn(1, 4, 6, 3)).scores.shape == (1, 4, 6)
        assert not torch.allclose(wm.encode(obs, goal_a).obs, wm.encode(obs, goal_b).obs)


def test_conv_encoder_keeps_its_parameter_names_and_seeded_initialisation():
    # the correlation encoder shares the conv encoder's layers: the conv encoder's checkpoints and
    # seeded runs must not notice (state-dict keys in order, and the first draws go to the stem)
    torch.manual_seed(0)
    enc = build_encoder(EncoderConfig(kind="conv", image_size=32, patch_size=8, width=32, depth=1, heads=2, in_chans=6))
    keys = list(enc.state_dict())
    assert keys[:7] == ["pos", "stem.0.weight", "stem.0.bias", "stem.1.weight", "stem.1.bias", "stem.3.weight", "stem.3.bias"]
    assert keys[-2:] == ["norm.weight", "norm.bias"] and "blocks.layers.0.self_attn.in_proj_weight" in keys
    torch.manual_seed(0)
    first = torch.nn.Conv2d(6, 32, 3, stride=2, padding=1)
    torch.testing.assert_close(enc.stem[0].weight, first.weight, rtol=0, atol=0)


def test_attention_matches_torch_multihead_attention_and_loads_its_weights():
    from lwmnav.models.world_model import Attention

    torch.manual_seed(0)
    reference = torch.nn.MultiheadAttention(16, 2, batch_first=True).eval()
    ours = Attention(16, 2, 0.0).eval()
    ours.load_state_dict(reference.state_dict())  # the same parameter names: old checkpoints load
    x, memory = torch.randn(3, 5, 16), torch.randn(3, 7, 16)
    mask = torch.triu(torch.full((5, 5), float("-inf")), diagonal=1)
    torch.testing.assert_close(ours(x, causal=True), reference(x, x, x, attn_mask=mask, need_weights=False)[0])
    torch.testing.assert_close(ours(x, memory), reference(x, memory, memory, need_weights=False)[0])


@pytest.mark.parametrize("prompting", ["none", "early_fusion"])
def test_scoring_shared_candidates_reuses_their_tokens_until_the_weights_change(prompting):
    model = tiny(prompting)
    obs, goal = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    cand = torch.randn(5, 6, 3)
    with torch.no_grad():
        direct = model(obs, goal, cand.expand(2, *cand.shape)).scores
    first = model.score(obs, goal, cand)
    torch.testing.assert_close(first, direct, atol=1e-5, rtol=1e-5)
    remembered = model._candidate_memo[2]
    torch.testing.assert_close(model.score(obs, goal, cand), first)
    assert model._candidate_memo[2] is remembered  # the same candidates: not recomputed
    other = cand + 0.5
    with torch.no_grad():
        torch.testing.assert_close(model.score(obs[0], goal[0], other), model(obs[:1], goal[:1], other[None]).scores[0], atol=1e-5, rtol=1e-5)
    # an optimiser step changes the action encoder in place: the remembered tokens must go
    model.train()
    opt = torch.optim.SGD(model.parameters(), lr=0.5)
    model(obs, goal, cand.expand(2, *cand.shape)).scores.sum().backward()
    opt.step()
    model.eval()
    with torch.no_grad():
        after = model(obs, goal, cand.expand(2, *cand.shape)).scores
    assert not torch.allclose(after, first)
    torch.testing.assert_close(model.score(obs, goal, cand), after, atol=1e-5, rtol=1e-5)
    # so must a load_state_dict of other weights
    torch.manual_seed(1)
    fresh = WorldModel(model.cfg).eval()
    model.load_state_dict(fresh.state_dict())
    torch.testing.assert_close(model.score(obs, goal, cand), fresh.score(obs, goal, cand))


@pytest.mark.parametrize("prompting", ["none", "early_fusion"])
def test_mirror_average_scores_each_pair_both_ways_and_is_left_right_symmetric(prompting):
    model = tiny(prompting)
    obs, goal = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    cand = torch.randn(5, 6, 3)
    flipped = cand * torch.tensor([1.0, -1.0, -1.0])
    plain = model.score(obs, goal, cand)
    plain_mirrored = model.score(obs.flip(-1), goal.flip(-1), flipped)
    assert not torch.allclose(plain, plain_mirrored)  # an untrained model is not symmetric by itself
    model.cfg.mirror_average = True
    both = model.score(obs, goal, cand)
    torch.testing.assert_close(both, 0.5 * (plain + plain_mirrored), atol=1e-5, rtol=1e-5)
    # the mirrored pair with the mirrored candidates gets the same scores
    torch.testing.assert_close(model.score(obs.flip(-1), goal.flip(-1), flipped), both, atol=1e-6, rtol=0)
    # candidates per pair and one pair alone give what the shared candidates give
    torch.testing.assert_close(model.score(obs, goal, cand.expand(2, *cand.shape).clone()), both, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(model.score(obs[1], goal[1], cand), both[1], atol=1e-5, rtol=1e-5)
    # standing still is its own mirror image: its compatibility is the mean over both views
    still = torch.zeros(1, 6, 3)
    model.cfg.mirror_average = False
    expected = 0.5 * (model.score(obs, goal, still) + model.score(obs.flip(-1), goal.flip(-1), still))[:, 0].mean(-1)
    model.cfg.mirror_average = True
    torch.testing.assert_close(model.still_compatibility(obs, goal), expected, atol=1e-5, rtol=1e-5)
    plan = model.plan(obs[0], goal[0], cand, with_still=True)
    assert plan.scores[plan.index, plan.step] == both[0].max()


@pytest.mark.parametrize("preset", ["tiny.yaml", "tiny-p.yaml", "tiny-p-m4.yaml", "tiny-p-correlation.yaml", "tiny-p-correlation-soft.yaml"])
def test_world_model_presets_load_and_build(preset):
    # the CPU presets of the LWM (lwm-*.yaml need DINOv2/CroCo files; dino-wm and nwm are baselines)
    from lwmnav.config import from_dict, load_yaml, merge
    from lwmnav.train.wm import WMTrainRun

    run = from_dict(WMTrainRun, merge(load_yaml(f"configs/wm/{preset}"), {"data": {"dataset": "d"}, "train": {"out": "o"}}))
    model = WorldModel(run.model).eval()
    size = run.model.encoder.image_size
    with torch.no_grad():
        scores = model(torch.zeros(1, 3 * (1 + run.model.context_frames), size, size), torch.zeros(1, 3, size, size),
                       torch.zeros(1, 2, run.model.horizon, 3)).scores
    assert scores.shape == (1, 2, run.model.horizon)
    if preset.startswith("tiny-p-correlation"):  # tiny-p but for its encoder's family
        assert run.model.encoder.kind == "correlation" and run.model.encoder.soft_matches == preset.endswith("-soft.yaml")
        assert run.model == dataclasses.replace(
            from_dict(WMTrainRun, merge(load_yaml("configs/wm/tiny-p.yaml"), {"data": {"dataset": "d"}, "train": {"out": "o"}})).model,
            encoder=run.model.encoder)
