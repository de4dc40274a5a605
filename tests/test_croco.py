"""CroCo-v2-compatible encoder and cross-view decoder (LWM-B, LWM-B-P).

The checkpoints here are written by the test from its own list of the official key names and
shapes (read from naver/croco models/croco.py and models/blocks.py), not from lwmnav's
modules, so a layout drift in lwmnav fails the strict load instead of passing by construction.
"""

import argparse
import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from lwmnav.config import from_dict, load_yaml, merge
from lwmnav.models.croco import (
    CroCoArchitecture,
    CroCoCrossViewDecoder,
    CroCoEncoder,
    CroCoV2,
    RoPE2D,
    load_croco_weights,
    patch_positions,
)
from lwmnav.models.encoders import EncoderConfig, EncoderWeightsError, build_encoder, dinov2_small, load_dinov2_weights
from lwmnav.models.world_model import WorldModel
from lwmnav.train.wm import WMTrainRun

ROOT = Path(__file__).resolve().parents[1]
VIT_B_SMALL_DEC = dict(enc_embed_dim=768, enc_depth=12, enc_num_heads=12, dec_embed_dim=512, dec_depth=8, dec_num_heads=16,
                       pos_embed="RoPE100", img_size=224)
TINY = dict(enc_embed_dim=64, enc_depth=2, enc_num_heads=4, dec_embed_dim=32, dec_depth=2, dec_num_heads=2, pos_embed="RoPE100",
            img_size=224)


pytestmark = pytest.mark.usefixtures("one_thread")


def official_layout(kw: dict) -> dict[str, tuple[int, ...]]:
    """Key → shape of CroCoNet(**kw).state_dict() with pos_embed='RoPE100' (no position buffers)."""
    e, d, p, r = kw["enc_embed_dim"], kw["dec_embed_dim"], kw.get("patch_size", 16), 4
    shapes = {"patch_embed.proj.weight": (e, 3, p, p), "patch_embed.proj.bias": (e,), "mask_token": (1, 1, d)}

    def linear(name, out, inp):
        shapes[f"{name}.weight"], shapes[f"{name}.bias"] = (out, inp), (out,)

    def norm(name, dim):
        shapes[f"{name}.weight"], shapes[f"{name}.bias"] = (dim,), (dim,)

    for i in range(kw["enc_depth"]):
        b = f"enc_blocks.{i}"
        norm(f"{b}.norm1", e), linear(f"{b}.attn.qkv", 3 * e, e), linear(f"{b}.attn.proj", e, e)
        norm(f"{b}.norm2", e), linear(f"{b}.mlp.fc1", r * e, e), linear(f"{b}.mlp.fc2", e, r * e)
    norm("enc_norm", e)
    linear("decoder_embed", d, e)
    for i in range(kw["dec_depth"]):
        b = f"dec_blocks.{i}"
        norm(f"{b}.norm1", d), linear(f"{b}.attn.qkv", 3 * d, d), linear(f"{b}.attn.proj", d, d)
        for proj in ("projq", "projk", "projv", "proj"):
            linear(f"{b}.cross_attn.{proj}", d, d)
        norm(f"{b}.norm2", d), norm(f"{b}.norm3", d), norm(f"{b}.norm_y", d)
        linear(f"{b}.mlp.fc1", r * d, d), linear(f"{b}.mlp.fc2", d, r * d)
    norm("dec_norm", d)
    linear("prediction_head", p * p * 3, d)
    return shapes


def random_state(kw: dict, seed: int = 0, scale: float = 0.02) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {k: torch.randn(s, generator=g) * scale for k, s in official_layout(kw).items()}


def write_official(path: Path, kw: dict, state: dict | None = None, **extra) -> Path:
    torch.save({"model": state if state is not None else random_state(kw), "croco_kwargs": dict(kw), **extra}, path)
    return path


@pytest.fixture(scope="module")
def vitb(tmp_path_factory):
    """A ViT-B + SmallDecoder checkpoint in the official layout (random weights): (path, state)."""
    state = random_state(VIT_B_SMALL_DEC)
    path = write_official(tmp_path_factory.mktemp("croco") / "CroCo_V2_ViTBase_SmallDecoder.pth", VIT_B_SMALL_DEC, state)
    return path, state


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    return write_official(tmp_path_factory.mktemp("croco_tiny") / "tiny.pth", TINY)


def test_official_vit_base_checkpoint_loads_strictly_and_gives_paper_shapes(vitb):
    path, state = vitb
    model = load_croco_weights(path)
    own = model.state_dict()
    assert set(own) == set(state)  # complete: nothing missing, nothing left over
    for k, v in state.items():
        assert torch.equal(own[k], v), k
    enc, dec = model.encoder(), model.cross_view_decoder()
    assert set(enc.state_dict()) == {k for k in state if k.startswith(("patch_embed.", "enc_blocks.", "enc_norm."))}
    assert set(dec.state_dict()) == {k for k in state if k.startswith(("decoder_embed.", "dec_blocks.", "dec_norm."))}
    with torch.no_grad():
        obs, goal = enc(torch.randn(1, 3, 224, 224)), enc(torch.randn(1, 3, 224, 224))
        out = dec(obs, goal)
    assert obs.shape == (1, 196, 768) and out.shape == (1, 196, 512)
    assert torch.isfinite(out).all()


def reference_rope(x: torch.Tensor, pos: torch.Tensor, base: float) -> torch.Tensor:
    """The rotate-half formulation, written separately: each half of a head (rows, then
    columns) is rotated as 1D RoPE with inv_freq = base^(-2i/half)."""

    def rope1d(t, p):
        half = t.shape[-1]
        inv = 1.0 / base ** (torch.arange(0, half, 2, dtype=torch.float64) / half)
        ang = p.double()[:, None] * inv
        ang = torch.cat([ang, ang], dim=-1)
        t1, t2 = t.double().chunk(2, dim=-1)
        return t.double() * ang.cos() + torch.cat([-t2, t1], dim=-1) * ang.sin()

    rows, cols = x.chunk(2, dim=-1)
    return torch.cat([rope1d(rows, pos[:, 0]), rope1d(cols, pos[:, 1])], dim=-1).to(x.dtype)


def test_rope_follows_the_official_channel_layout_and_is_relative():
    torch.manual_seed(0)
    pos = patch_positions(3, 5)
    assert pos[:6].tolist() == [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4], [1, 0]]  # (row, col), row-major
    x = torch.randn(2, 4, 15, 32)
    rope = RoPE2D(100.0)
    torch.testing.assert_close(rope(x, pos), reference_rope(x, pos, 100.0), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(rope(x, pos.expand(2, -1, -1)), rope(x, pos))  # per-sample positions broadcast alike
    # q·k after rotation depends on the offset between positions only
    q, k = torch.randn(1, 1, 1, 32, dtype=torch.float64), torch.randn(1, 1, 1, 32, dtype=torch.float64)
    a, b, shift = torch.tensor([[2, 7]]), torch.tensor([[5, 1]]), torch.tensor([[3, 4]])
    dot = (rope(q, a) * rope(k, b)).sum()
    torch.testing.assert_close((rope(q, a + shift) * rope(k, b + shift)).sum(), dot)
    assert not torch.allclose((rope(q, a) * rope(k, b + shift)).sum(), dot)


def _attention(q, k, v):
    return (q @ k.transpose(-2, -1) / math.sqrt(q.shape[-1])).softmax(-1) @ v


def test_blocks_compute_what_the_official_blocks_do(tmp_path):
    """Encoder and decoder blocks against a hand-written forward from the loaded tensors:
    qkv channels ordered (q|k|v) × heads × head_dim, RoPE on q and k, LayerNorm eps 1e-6, GELU.
    Weights at scale 0.3 so attention is far from uniform and a RoPE or head-layout slip shows."""
    model = load_croco_weights(write_official(tmp_path / "sharp.pth", TINY, random_state(TINY, scale=0.3)))
    sd = {k: v.double() for k, v in model.state_dict().items()}
    pos = patch_positions(3, 3)

    def rope(x, p):
        return reference_rope(x, p, 100.0)

    def ln(x, name):
        return F.layer_norm(x, x.shape[-1:], sd[f"{name}.weight"], sd[f"{name}.bias"], eps=1e-6)

    def lin(x, name):
        return F.linear(x, sd[f"{name}.weight"], sd[f"{name}.bias"])

    def heads(x, h):
        return x.unflatten(-1, (h, -1)).transpose(1, 2)

    def merge_heads(x):
        return x.transpose(1, 2).flatten(-2)

    def self_attn(x, name, h):
        q, k, v = lin(x, f"{name}.qkv").unflatten(-1, (3, h, -1)).permute(2, 0, 3, 1, 4)
        return lin(merge_heads(_attention(rope(q, pos), rope(k, pos), v)), f"{name}.proj")

    def mlp(x, name):
        return lin(F.gelu(lin(x, f"{name}.fc1")), f"{name}.fc2")

    torch.manual_seed(1)
    x, y = torch.randn(2, 9, 64, dtype=torch.float64), torch.randn(2, 9, 32, dtype=torch.float64)
    ref = x + self_attn(ln(x, "enc_blocks.0.norm1"), "enc_blocks.0.attn", 4)
    ref = ref + mlp(ln(ref, "enc_blocks.0.norm2"), "enc_blocks.0.mlp")
    torch.testing.assert_close(model.enc_blocks[0].double()(x, pos), ref)

    xd = torch.randn(2, 9, 32, dtype=torch.float64)
    b = "dec_blocks.1"
    ref = xd + self_attn(ln(xd, f"{b}.norm1"), f"{b}.attn", 2)
    qn, yn = ln(ref, f"{b}.norm2"), ln(y, f"{b}.norm_y")
    q = rope(heads(lin(qn, f"{b}.cross_attn.projq"), 2), pos)
    k = rope(heads(lin(yn, f"{b}.cross_attn.projk"), 2), pos)
    v = heads(lin(yn, f"{b}.cross_attn.projv"), 2)
    ref = ref + lin(merge_heads(_attention(q, k, v)), f"{b}.cross_attn.proj")
    ref = ref + mlp(ln(ref, f"{b}.norm3"), f"{b}.mlp")
    torch.testing.assert_close(model.dec_blocks[1].double()(xd, y, pos, pos), ref)


def _shuffle_patches(images: torch.Tensor, perm: torch.Tensor, p: int) -> torch.Tensor:
    b, c, h, w = images.shape
    patches = images.unfold(2, p, p).unfold(3, p, p).reshape(b, c, -1, p, p)[:, :, perm]
    return patches.reshape(b, c, h // p, w // p, p, p).permute(0, 1, 2, 4, 3, 5).reshape(b, c, h, w)


def test_rope_makes_the_output_depend_on_patch_order_without_cuda():
    torch.manual_seed(0)
    model = CroCoV2(CroCoArchitecture(**TINY)).eval()
    enc = model.encoder()
    images = torch.randn(1, 3, 64, 64)
    perm = torch.randperm(16)
    with torch.no_grad():
        out = enc(images)
        permuted = enc(_shuffle_patches(images, perm, 16))
        assert out.device.type == "cpu"
        assert not torch.allclose(permuted, out[:, perm], atol=1e-4)
        # Control: without RoPE the same network is permutation-equivariant, so RoPE is what
        # carries the patch order (no position embedding is added anywhere).
        identity = type("NoRoPE", (), {"__call__": lambda self, x, pos: x})()
        for block in enc.enc_blocks:
            block.attn.rope = identity
        torch.testing.assert_close(enc(_shuffle_patches(images, perm, 16)), enc(images)[:, perm], atol=1e-5, rtol=1e-5)
    if torch.cuda.is_available():
        pytest.skip("CUDA present: could not check that RoPE stays off the GPU")  # pragma: no cover
    assert not torch.cuda.is_initialized()


def test_errors_name_what_is_wrong(tmp_path, tiny_ckpt):
    state = random_state(TINY)
    broken = dict(state)
    del broken["dec_blocks.1.cross_attn.projk.weight"]
    broken["dec_blocks.1.cross_attn.extra"] = torch.zeros(1)
    with pytest.raises(EncoderWeightsError, match=r"missing 1 \['dec_blocks.1.cross_attn.projk.weight'\].*unexpected 1 "
                                                  r"\['dec_blocks.1.cross_attn.extra'\]"):
        load_croco_weights(write_official(tmp_path / "broken.pth", TINY, broken))
    with pytest.raises(EncoderWeightsError, match=r"wrong shape.*decoder_embed.weight: checkpoint \(32, 64\) vs model \(48, 64\)"):
        load_croco_weights(write_official(tmp_path / "shape.pth", {**TINY, "dec_embed_dim": 48, "dec_num_heads": 3}, state))
    with pytest.raises(EncoderWeightsError, match="unknown CroCo arguments \\['enc_width'\\]"):
        load_croco_weights(write_official(tmp_path / "kw.pth", {**TINY, "enc_width": 3}, state))
    torch.save({"model": {**state, "enc_pos_embed": torch.zeros(196, 64)}}, tmp_path / "CroCo.pth")
    with pytest.raises(EncoderWeightsError, match="CroCo v1"):
        load_croco_weights(tmp_path / "CroCo.pth")
    torch.save({"model": state}, tmp_path / "nokw.pth")
    with pytest.raises(EncoderWeightsError, match="no 'croco_kwargs'"):
        load_croco_weights(tmp_path / "nokw.pth")
    with pytest.raises(FileNotFoundError, match="never downloaded"):
        load_croco_weights(tmp_path / "missing.pth")
    # a checkpoint from CroCo's training script records the model as a string in its argparse args
    args = argparse.Namespace(model="CroCoNet(enc_embed_dim=64, enc_depth=2, enc_num_heads=4, dec_embed_dim=32, "
                                    "dec_depth=2, dec_num_heads=2, pos_embed='RoPE100')")
    torch.save({"model": state, "args": args, "epoch": 3}, tmp_path / "trained.pth")
    assert load_croco_weights(tmp_path / "trained.pth").arch.dec_depth == 2
    # croco_v2_base promises a ViT-B: a smaller (or ViT-L) CroCo is refused by name
    with pytest.raises(EncoderWeightsError, match="needs a ViT-Base/16"):
        build_encoder(EncoderConfig(kind="croco_v2_base", image_size=32, patch_size=16, weights=str(tiny_ckpt)))


def test_dinov2_file_for_a_croco_preset_is_named(tmp_path):
    torch.manual_seed(0)
    meta = {k: v.clone() for k, v in dinov2_small(56).state_dict().items()}
    meta["mask_token"] = torch.zeros(1, 384)
    torch.save(meta, tmp_path / "dinov2_vits14_pretrain.pth")
    with pytest.raises(EncoderWeightsError, match="DINOv2.*use a DINOv2 preset"):
        build_encoder(EncoderConfig(kind="croco_v2_base", image_size=32, patch_size=16, weights=str(tmp_path / "dinov2_vits14_pretrain.pth")))


def test_croco_file_for_a_dinov2_preset_is_named(tiny_ckpt):
    with pytest.raises(EncoderWeightsError, match="a CroCo checkpoint.*use a CroCo preset"):
        load_dinov2_weights(dinov2_small(56), tiny_ckpt)


def _preset(name: str, **model) -> WMTrainRun:
    over = {"data": {"dataset": "-", "counterfactuals": 2}, "train": {"out": "-"}, "model": model}
    return from_dict(WMTrainRun, merge(load_yaml(ROOT / "configs" / "wm" / f"{name}.yaml"), over))


def test_presets_are_paper_sized():
    for name, prompting in (("lwm-b", "none"), ("lwm-b-p", "cross_view")):
        run = from_dict(WMTrainRun, merge(load_yaml(ROOT / "configs" / "wm" / f"{name}.yaml"), {"data": {"dataset": "-"}, "train": {"out": "-"}}))
        m = run.model
        assert (m.encoder.kind, m.encoder.image_size, m.encoder.patch_size, m.goal_prompting) == ("croco_v2_base", 224, 16, prompting)
        assert (m.width, m.horizon, m.predictor_layers, m.discriminator_layers, m.heads, m.ffn) == (384, 63, 6, 4, 6, 2048)
        assert (run.train.batch_size, run.train.lr, run.data.counterfactuals + 1) == (8, 5e-5, 16)


def test_lwm_b_p_training_step_on_cpu_with_the_pretrained_decoder(vitb):
    path, state = vitb
    run = _preset("lwm-b-p", encoder={"image_size": 48, "weights": str(path)}, horizon=6)
    torch.manual_seed(0)
    model = WorldModel(run.model, loss=run.loss).train()
    assert isinstance(model.encoder, CroCoEncoder) and isinstance(model.cross_view, CroCoCrossViewDecoder)
    assert model.cross_view.width == 512 and model.project_cross_view.in_features == 512
    sd = model.state_dict()
    # the checkpoint's encoder and decoder, under their own names (prediction head and mask token left behind)
    for k in ("enc_blocks.11.attn.qkv.weight", "patch_embed.proj.weight"):
        assert torch.equal(sd[f"encoder.{k}"], state[k])
    for k in ("dec_blocks.7.cross_attn.projk.weight", "decoder_embed.bias", "dec_blocks.0.norm_y.weight"):
        assert torch.equal(sd[f"cross_view.{k}"], state[k])
    assert not any("prediction_head" in k or "mask_token" in k for k in sd)

    b, m, h = 2, run.data.counterfactuals + 1, run.model.horizon
    torch.manual_seed(1)
    batch = {"obs": torch.randn(b, 3, 48, 48), "goal": torch.randn(b, 1, 3, 48, 48), "waypoints": torch.randn(b, m, h, 3) * 0.5,
             "mask": torch.ones(b, m, h, dtype=torch.bool), "goal_step": torch.tensor([[2], [5]])}
    watched = {n: p.detach().clone() for n, p in model.named_parameters()
               if n in ("encoder.enc_blocks.11.mlp.fc2.weight", "cross_view.dec_blocks.7.cross_attn.projq.weight", "head.weight")}
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    loss, _ = model.loss(batch)
    opt.zero_grad()
    loss.backward()
    opt.step()
    assert torch.isfinite(loss)
    params = dict(model.named_parameters())
    for n, before in watched.items():
        assert not torch.equal(params[n].detach(), before), f"{n} did not train"
    # the goal is in the observation tokens: another goal changes the prediction, not only the discriminator
    with torch.no_grad():
        model.eval()
        a = model.encode(batch["obs"], batch["goal"][:, 0]).obs
        c = model.encode(batch["obs"], torch.randn(b, 3, 48, 48)).obs
    assert a.shape == (b, 9, 384) and not torch.allclose(a, c)


def test_lwm_b_frozen_encoder_goal_only_in_discriminator(vitb):
    path, state = vitb
    run = _preset("lwm-b", encoder={"image_size": 32, "weights": str(path), "frozen": True}, horizon=4)
    model = WorldModel(run.model).eval()
    assert isinstance(model.encoder, CroCoEncoder) and not hasattr(model, "cross_view")
    assert not any(p.requires_grad for p in model.encoder.parameters())
    assert model.project.in_features == 768
    torch.testing.assert_close(model.encoder.enc_blocks[5].attn.proj.bias, state["enc_blocks.5.attn.proj.bias"])
    obs = torch.randn(1, 3, 32, 32)
    with torch.no_grad():
        ctx = model.encode(obs, torch.randn(1, 3, 32, 32))
        assert torch.equal(ctx.obs, model.encode(obs, torch.randn(1, 3, 32, 32)).obs)  # the observation ignores the goal
        assert model(obs, torch.randn(1, 3, 32, 32), torch.randn(1, 3, 4, 3)).scores.shape == (1, 3, 4)


def test_sparse_croco_kwargs_take_crocos_own_defaults(tmp_path):
    # The released CroCo_V2_ViTBase_SmallDecoder.pth lists only what differs from CroCoNet's
    # defaults; naver/croco builds CroCoNet(**croco_kwargs), so the rest is the Small decoder.
    state = random_state(VIT_B_SMALL_DEC)
    path = tmp_path / "CroCo_V2_ViTBase_SmallDecoder.pth"
    torch.save({"model": state, "croco_kwargs": {"pos_embed": "RoPE100"}}, path)
    model = load_croco_weights(path)
    arch = model.arch
    assert (arch.dec_embed_dim, arch.dec_depth, arch.dec_num_heads) == (512, 8, 16)
    assert (arch.enc_embed_dim, arch.enc_depth, arch.enc_num_heads, arch.patch_size) == (768, 12, 12, 16)
    own = model.state_dict()
    assert set(own) == set(state)
    assert all(torch.equal(own[k], v) for k, v in state.items())
    # without pos_embed CroCoNet's default is the v1 cosine embedding: refused, and the message says why
    torch.save({"model": state, "croco_kwargs": {"enc_depth": 12}}, tmp_path / "v1.pth")
    with pytest.raises(EncoderWeightsError, match=r"v1\.pth: croco_kwargs: pos_embed='cosine' is CroCo v1.*no pos_embed given"):
        load_croco_weights(tmp_path / "v1.pth")
