"""A CroCo-v2-compatible ViT encoder and cross-view decoder (LWM-B, LWM-B-P; design.md §2).

Written for lwmnav (the official code is CC BY-NC-SA and is not used), but with the
parameter names and shapes of the official release, so its checkpoints
(``CroCo_V2_ViTBase_SmallDecoder.pth``, ``CroCo_V2_ViTBase_BaseDecoder.pth``: a dict with
``model``, the state dict, and ``croco_kwargs``, the constructor arguments) load strictly and
completely into :class:`CroCoV2`:

    patch_embed.proj                      Conv2d(3, E, p, stride p)
    enc_blocks.{i}.norm1 / .norm2         LayerNorm(E, eps 1e-6)
    enc_blocks.{i}.attn.qkv / .attn.proj  Linear(E, 3E) / Linear(E, E)
    enc_blocks.{i}.mlp.fc1 / .mlp.fc2     Linear(E, rE) / Linear(rE, E)
    enc_norm
    mask_token                            [1, 1, D]
    decoder_embed                         Linear(E, D)
    dec_blocks.{i}.norm1/.norm2/.norm3/.norm_y, .attn.qkv/.attn.proj,
    dec_blocks.{i}.cross_attn.projq/.projk/.projv/.proj, .mlp.fc1/.mlp.fc2
    dec_norm
    prediction_head                       Linear(D, p·p·3)

Position information is 2D RoPE only (``pos_embed='RoPE100'``: no learned or added position
embedding), applied to queries and keys in the encoder's self-attention and in the decoder's
self- and cross-attention. It is plain PyTorch (no CUDA kernel), and since no parameter depends
on the image size the pretrained weights run at any multiple of the patch size.

The cross-view decoder is the paper's goal prompting: observation tokens self-attend, then
cross-attend to the goal image's tokens, as CroCo's decoder attends from the masked view to
the reference view.
"""

from __future__ import annotations

import argparse
import ast
import math
import pickle
import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from lwmnav.config import ConfigError, field
from lwmnav.errors import EncoderWeightsError

LN_EPS = 1e-6  # CroCo's LayerNorms; the default 1e-5 would shift every pretrained activation


@dataclass
class CroCoArchitecture:
    """The official ``croco_kwargs`` (CroCoNet's constructor arguments that shape parameters).

    The defaults here build lwmnav's own model (Base decoder, RoPE100); a checkpoint's kwargs
    are read with :meth:`from_kwargs`, which fills gaps with CroCoNet's defaults instead.
    """

    img_size: Any = field(224, help="pretraining image size, int or (h, w); no parameter depends on it with RoPE")
    patch_size: int = field(16, help="square patch size in pixels")
    enc_embed_dim: int = field(768, help="encoder width E")
    enc_depth: int = field(12, help="encoder blocks")
    enc_num_heads: int = field(12, help="encoder attention heads")
    dec_embed_dim: int = field(768, help="decoder width D (768: BaseDecoder, 512: SmallDecoder)")
    dec_depth: int = field(12, help="decoder blocks (12: BaseDecoder, 8: SmallDecoder)")
    dec_num_heads: int = field(12, help="decoder attention heads (12: BaseDecoder, 16: SmallDecoder)")
    mlp_ratio: float = field(4.0, help="MLP hidden width / block width")
    norm_im2_in_dec: bool = field(True, help="LayerNorm (norm_y) on the second view's tokens in every decoder block")
    pos_embed: str = field("RoPE100", help="position encoding: RoPE<base>, 2D rotary with that frequency base")
    mask_ratio: float = field(0.9, help="pretraining mask ratio (recorded by the official code; shapes no parameter)")

    def __post_init__(self) -> None:
        if isinstance(self.img_size, (list, tuple)):
            self.img_size = tuple(int(s) for s in self.img_size)
        if self.pos_embed == "cosine":
            raise EncoderWeightsError(
                "pos_embed='cosine' is CroCo v1 (a fixed sin-cos embedding added to the tokens); "
                "LWM-B needs a CroCo v2 model with RoPE (CroCo_V2_ViTBase_*Decoder.pth)"
            )
        if not re.fullmatch(r"RoPE\d+(\.\d*)?", str(self.pos_embed)):
            raise EncoderWeightsError(f"unknown CroCo pos_embed {self.pos_embed!r}; expected 'RoPE<base>' such as 'RoPE100'")
        for width, heads, where in ((self.enc_embed_dim, self.enc_num_heads, "enc"), (self.dec_embed_dim, self.dec_num_heads, "dec")):
            if width % heads or (width // heads) % 4:
                raise EncoderWeightsError(
                    f"{where}_embed_dim / {where}_num_heads must be a whole multiple of 4 (2D RoPE rotates channel pairs "
                    f"for rows and columns). Got {width} / {heads}"
                )

    @property
    def rope_base(self) -> float:
        return float(self.pos_embed[len("RoPE") :])

    @classmethod
    def from_kwargs(cls, kwargs: dict, where: str = "croco_kwargs") -> "CroCoArchitecture":
        """The architecture a checkpoint's ``croco_kwargs`` describe. naver/croco builds the
        network as ``CroCoNet(**croco_kwargs)``, so a key the file leaves out takes
        CroCoNet's default (:data:`CROCONET_DEFAULTS`), not this dataclass's."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise EncoderWeightsError(f"{where}: unknown CroCo arguments {unknown} (known: {sorted(known)})")
        filled = {**CROCONET_DEFAULTS, **kwargs}
        try:
            return cls(**filled)
        except EncoderWeightsError as exc:
            implied = "" if "pos_embed" in kwargs else " (no pos_embed given, so CroCoNet's default 'cosine' applies)"
            raise EncoderWeightsError(f"{where}: {exc}{implied}") from None


#: CroCoNet.__init__'s defaults in naver/croco (models/croco.py): the Small decoder and the
#: v1 cosine embedding. A released v2 file names only what differs, so the gaps read as these.
CROCONET_DEFAULTS: dict[str, Any] = dict(
    img_size=224, patch_size=16, mask_ratio=0.9, enc_embed_dim=768, enc_depth=12, enc_num_heads=12,
    dec_embed_dim=512, dec_depth=8, dec_num_heads=16, mlp_ratio=4.0, norm_im2_in_dec=True, pos_embed="cosine",
)


# CroCo v2 ViT-Base releases. The paper's 217M-parameter "CroCo-v2-base" matches ViT-B with the
# Base decoder (≈ 200M) plus the predictor and discriminator, so that is the default.
VIT_BASE_SMALL_DECODER = dict(enc_embed_dim=768, enc_depth=12, enc_num_heads=12, dec_embed_dim=512, dec_depth=8, dec_num_heads=16)
VIT_BASE_BASE_DECODER = dict(enc_embed_dim=768, enc_depth=12, enc_num_heads=12, dec_embed_dim=768, dec_depth=12, dec_num_heads=12)


# ---------------------------------------------------------------------------------------
# 2D RoPE


def patch_positions(rows: int, cols: int, device=None) -> torch.Tensor:
    """(row, col) of every patch, [rows·cols, 2], in the row-major order a Conv2d patch grid flattens to."""
    r = torch.arange(rows, device=device).repeat_interleave(cols)
    c = torch.arange(cols, device=device).repeat(rows)
    return torch.stack((r, c), dim=-1)


class RoPE2D:
    """2D rotary position embedding for queries or keys ``[B, heads, N, head_dim]``.

    Channel layout of one head, as CroCo v2 was pretrained with (another pairing would
    leave the weights reading scrambled positions): four quarters ``[u_row | v_row | u_col | v_col]``
    of Q = head_dim/4 channels; the pair (u_i, v_i) of the row half is rotated by the angle
    row · base^(−i/Q), the column half likewise by col. Dot products between rotated queries
    and keys then depend on the patches' relative offset only.

    Not an nn.Module on purpose: it holds no state, so it never adds state-dict keys.
    """

    def __init__(self, base: float = 100.0):
        self.base = float(base)

    def __call__(self, x: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        """x [B, h, N, d]; positions [N, 2] or [B, N, 2] (row, col) integers."""
        d = x.shape[-1]
        if d % 4:
            raise ValueError(f"RoPE2D needs a head width divisible by 4. Got {d}")
        q = d // 4
        inv_freq = self.base ** (-torch.arange(q, device=x.device, dtype=torch.float32) / q)
        # Angles in float32 even under autocast: positions × frequencies loses digits in half precision.
        angle = positions.to(device=x.device, dtype=torch.float32)[..., None] * inv_freq  # [(B,) N, 2, Q]
        if angle.dim() == 4:
            angle = angle[:, None]  # broadcast over heads
        cos, sin = angle.cos().to(x.dtype), angle.sin().to(x.dtype)
        u, v = x.unflatten(-1, (2, 2, q)).unbind(-2)  # each [B, h, N, axis, Q]
        return torch.stack((u * cos - v * sin, v * cos + u * sin), dim=-2).flatten(-3)


# ---------------------------------------------------------------------------------------
# Blocks (attribute names are the checkpoint's key names)


def _heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    b, n, c = x.shape
    return x.view(b, n, heads, c // heads).transpose(1, 2)


def _merge(x: torch.Tensor) -> torch.Tensor:
    b, h, n, d = x.shape
    return x.transpose(1, 2).reshape(b, n, h * d)


class SelfAttention(nn.Module):
    def __init__(self, dim: int, heads: int, rope: RoPE2D):
        super().__init__()
        self.heads = heads
        self.rope = rope
        self.qkv = nn.Linear(dim, 3 * dim)  # output channels ordered (q|k|v) × heads × head_dim
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(self.rope(q, pos), self.rope(k, pos), v)
        return self.proj(_merge(out))


class CrossAttention(nn.Module):
    def __init__(self, dim: int, heads: int, rope: RoPE2D):
        super().__init__()
        self.heads = heads
        self.rope = rope
        self.projq = nn.Linear(dim, dim)
        self.projk = nn.Linear(dim, dim)
        self.projv = nn.Linear(dim, dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, memory: torch.Tensor, xpos: torch.Tensor, mpos: torch.Tensor) -> torch.Tensor:
        q = self.rope(_heads(self.projq(x), self.heads), xpos)
        k = self.rope(_heads(self.projk(memory), self.heads), mpos)
        v = _heads(self.projv(memory), self.heads)
        return self.proj(_merge(F.scaled_dot_product_attention(q, k, v)))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class EncoderBlock(nn.Module):
    """Pre-norm ViT block: RoPE self-attention, then MLP."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, rope: RoPE2D):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=LN_EPS)
        self.attn = SelfAttention(dim, heads, rope)
        self.norm2 = nn.LayerNorm(dim, eps=LN_EPS)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x), pos)
        return x + self.mlp(self.norm2(x))


class DecoderBlock(nn.Module):
    """Cross-view block: self-attention over the first view, cross-attention to the second
    view's tokens (normalised by ``norm_y``; the second view is not updated), then MLP."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, rope: RoPE2D, norm_memory: bool):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=LN_EPS)
        self.attn = SelfAttention(dim, heads, rope)
        self.cross_attn = CrossAttention(dim, heads, rope)
        self.norm2 = nn.LayerNorm(dim, eps=LN_EPS)
        self.norm3 = nn.LayerNorm(dim, eps=LN_EPS)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        self.norm_y = nn.LayerNorm(dim, eps=LN_EPS) if norm_memory else nn.Identity()

    def forward(self, x: torch.Tensor, y: torch.Tensor, xpos: torch.Tensor, ypos: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x), xpos)
        x = x + self.cross_attn(self.norm2(x), self.norm_y(y), xpos, ypos)
        return x + self.mlp(self.norm3(x))


class PatchEmbed(nn.Module):
    def __init__(self, patch_size: int, dim: int):
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Conv2d(3, dim, patch_size, stride=patch_size)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """images [B, 3, h, w] → tokens [B, N, E], positions [N, 2] (row, col)."""
        h, w = images.shape[-2:]
        p = self.patch_size
        if images.shape[1] != 3 or h % p or w % p:
            raise ValueError(f"CroCo encoder needs [B, 3, h, w] images with h, w multiples of {p}. Got {tuple(images.shape)}")
        x = self.proj(images)
        return x.flatten(2).transpose(1, 2), patch_positions(h // p, w // p, images.device)


def _grid(n: int) -> tuple[int, int]:
    side = math.isqrt(n)
    if side * side != n:
        raise ValueError(f"cannot infer a square patch grid from {n} tokens: pass the grid")
    return side, side


class CroCoEncoder(nn.Module):
    """Image → patch tokens [B, N, E] (no class token). State-dict keys are the checkpoint's
    encoder keys: ``patch_embed.*``, ``enc_blocks.*``, ``enc_norm.*``."""

    def __init__(self, patch_embed: PatchEmbed, enc_blocks: nn.ModuleList, enc_norm: nn.LayerNorm):
        super().__init__()
        self.patch_embed = patch_embed
        self.enc_blocks = enc_blocks
        self.enc_norm = enc_norm

    @property
    def width(self) -> int:
        return self.enc_norm.normalized_shape[0]

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x, pos = self.patch_embed(images)
        for block in self.enc_blocks:
            x = block(x, pos)
        return self.enc_norm(x)


class CroCoCrossViewDecoder(nn.Module):
    """Encoder tokens of a view and of a second view → tokens of the first [B, N, D], having
    attended to the second. State-dict keys: ``decoder_embed.*``, ``dec_blocks.*``, ``dec_norm.*``."""

    def __init__(self, decoder_embed: nn.Linear, dec_blocks: nn.ModuleList, dec_norm: nn.LayerNorm):
        super().__init__()
        self.decoder_embed = decoder_embed
        self.dec_blocks = dec_blocks
        self.dec_norm = dec_norm

    @property
    def width(self) -> int:
        return self.decoder_embed.out_features

    def forward(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        x_grid: tuple[int, int] | None = None,
        y_grid: tuple[int, int] | None = None,
    ) -> torch.Tensor:
        """x [B, N, E] (first view), y [B, N', E] (second view); grids (rows, cols), square by default."""
        xpos = patch_positions(*(x_grid or _grid(x.shape[1])), device=x.device)
        ypos = patch_positions(*(y_grid or _grid(y.shape[1])), device=y.device)
        x, y = self.decoder_embed(x), self.decoder_embed(y)
        for block in self.dec_blocks:
            x = block(x, y, xpos, ypos)
        return self.dec_norm(x)


class CroCoV2(nn.Module):
    """The whole CroCo v2 network in the official state-dict layout.

    ``mask_token`` and ``prediction_head`` serve CroCo's masked-reconstruction pretraining only;
    they are here so an official checkpoint loads strictly (no key silently dropped) and are
    left behind by :meth:`encoder` and :meth:`cross_view_decoder`, which share (not copy) the
    parameters they return.
    """

    def __init__(self, arch: CroCoArchitecture | None = None):
        super().__init__()
        self.arch = arch = arch or CroCoArchitecture()
        rope = RoPE2D(arch.rope_base)
        e, d = arch.enc_embed_dim, arch.dec_embed_dim
        self.patch_embed = PatchEmbed(arch.patch_size, e)
        self.enc_blocks = nn.ModuleList(EncoderBlock(e, arch.enc_num_heads, arch.mlp_ratio, rope) for _ in range(arch.enc_depth))
        self.enc_norm = nn.LayerNorm(e, eps=LN_EPS)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, d))
        self.decoder_embed = nn.Linear(e, d)
        self.dec_blocks = nn.ModuleList(
            DecoderBlock(d, arch.dec_num_heads, arch.mlp_ratio, rope, arch.norm_im2_in_dec) for _ in range(arch.dec_depth)
        )
        self.dec_norm = nn.LayerNorm(d, eps=LN_EPS)
        self.prediction_head = nn.Linear(d, arch.patch_size**2 * 3)
        self._init_weights()

    def _init_weights(self) -> None:
        # MAE/CroCo-style: xavier-uniform linears (the patch conv as the linear it is), zero
        # biases, so a randomly initialised model trains like the pretrained one would start.
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        w = self.patch_embed.proj.weight
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))
        nn.init.normal_(self.mask_token, std=0.02)

    def encoder(self) -> CroCoEncoder:
        return CroCoEncoder(self.patch_embed, self.enc_blocks, self.enc_norm)

    def cross_view_decoder(self) -> CroCoCrossViewDecoder:
        return CroCoCrossViewDecoder(self.decoder_embed, self.dec_blocks, self.dec_norm)

    def forward(self, images: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """Both views unmasked → decoder tokens of the first view [B, N, D]."""
        enc = self.encoder()
        h, w = images.shape[-2:]
        h2, w2 = second.shape[-2:]
        p = self.arch.patch_size
        return self.cross_view_decoder()(enc(images), enc(second), (h // p, w // p), (h2 // p, w2 // p))


# ---------------------------------------------------------------------------------------
# Loading


def _read(path: Path) -> Any:
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    try:
        # Checkpoints written by CroCo's own training script carry its argparse arguments.
        with torch.serialization.safe_globals([argparse.Namespace]):
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise EncoderWeightsError(
            f"{path}: holds Python objects besides tensors, which lwmnav does not unpickle (weights_only=True); "
            f"re-save it as {{'model': state_dict, 'croco_kwargs': {{...}}}}. torch said: {str(exc).splitlines()[0]}"
        ) from exc


def _kwargs_from_args(args: Any) -> dict | None:
    """The official training script records the model as a string, e.g.
    ``"CroCoNet(enc_embed_dim=768, pos_embed='RoPE100')"``; read its literal arguments (never eval)."""
    text = getattr(args, "model", None)
    if not isinstance(text, str):
        return None
    try:
        call = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        return None
    if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id == "CroCoNet" and not call.args):
        return None
    try:
        return {kw.arg: ast.literal_eval(kw.value) for kw in call.keywords}
    except ValueError:
        return None


def _describe(keys: list[str], limit: int = 8) -> str:
    more = f" … (+{len(keys) - limit} more)" if len(keys) > limit else ""
    return f"{keys[:limit]}{more}"


def read_croco_checkpoint(path: str | Path) -> tuple[dict[str, torch.Tensor], CroCoArchitecture]:
    """The state dict and architecture of a CroCo v2 checkpoint, with a specific error for
    files that are something else (DINOv2, CroCo v1, no architecture recorded)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: CroCo weights file not found (weights are never downloaded)")
    ckpt = _read(path)
    if not isinstance(ckpt, dict):
        raise EncoderWeightsError(f"{path}: not a CroCo checkpoint: expected a dict, got {type(ckpt).__name__}")
    kwargs = None
    if isinstance(ckpt.get("model"), dict):
        state = ckpt["model"]
        if isinstance(ckpt.get("croco_kwargs"), dict):
            kwargs = dict(ckpt["croco_kwargs"])
        elif "args" in ckpt:
            kwargs = _kwargs_from_args(ckpt["args"])
    else:
        state = next((ckpt[k] for k in ("state_dict", "teacher") if isinstance(ckpt.get(k), dict)), ckpt)
    keys = list(state)
    if not any(k.startswith("enc_blocks.") for k in keys):
        if any(k.startswith("blocks.") for k in keys) or "cls_token" in state:
            raise EncoderWeightsError(
                f"{path}: this is a DINOv2/timm ViT checkpoint (keys 'blocks.*', 'cls_token'), not CroCo: "
                "use a DINOv2 preset (lwm-s, encoder.kind dinov2_small) for it, or give a CroCo_V2_ViTBase_*Decoder.pth file"
            )
        raise EncoderWeightsError(f"{path}: not a CroCo checkpoint: no 'enc_blocks.*' keys (first keys: {keys[:5]})")
    if "enc_pos_embed" in state:
        raise EncoderWeightsError(
            f"{path}: a CroCo v1 checkpoint (cosine position embedding 'enc_pos_embed'); LWM-B needs CroCo v2 with RoPE "
            "(CroCo_V2_ViTBase_SmallDecoder.pth or CroCo_V2_ViTBase_BaseDecoder.pth)"
        )
    if kwargs is None:
        raise EncoderWeightsError(
            f"{path}: no 'croco_kwargs' beside 'model': the attention heads cannot be read from the weights, "
            "so the architecture is unknown; save it as {'model': state_dict, 'croco_kwargs': {'enc_embed_dim': …, "
            "'enc_depth': …, 'enc_num_heads': …, 'dec_embed_dim': …, 'dec_depth': …, 'dec_num_heads': …, 'pos_embed': 'RoPE100'}}"
        )
    return state, CroCoArchitecture.from_kwargs(kwargs, where=f"{path}: croco_kwargs")


def check_state_matches(model: nn.Module, state: dict[str, torch.Tensor], where: str) -> None:
    """Raise one error naming every missing, unexpected and wrongly shaped key."""
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    shapes = [f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(v.shape)}" for k, v in own.items() if k in state and state[k].shape != v.shape]
    if missing or unexpected or shapes:
        parts = [f"missing {len(missing)} {_describe(missing)}" if missing else "",
                 f"unexpected {len(unexpected)} {_describe(unexpected)}" if unexpected else "",
                 f"wrong shape {_describe(shapes, 4)}" if shapes else ""]
        raise EncoderWeightsError(f"{where}: does not match the CroCo v2 layout: " + "; ".join(p for p in parts if p))


def load_croco_weights(path: str | Path) -> CroCoV2:
    """Build :class:`CroCoV2` from a checkpoint's ``croco_kwargs`` and load its ``model`` strictly."""
    state, arch = read_croco_checkpoint(path)
    model = CroCoV2(arch)
    check_state_matches(model, state, str(path))
    model.load_state_dict(state, strict=True)
    return model


def check_vit_base(arch: CroCoArchitecture, where: str) -> None:
    """``croco_v2_base`` promises the world model a ViT-B/16 (768-wide tokens)."""
    got = (arch.enc_embed_dim, arch.enc_depth, arch.enc_num_heads, arch.patch_size)
    if got != (768, 12, 12, 16):
        raise EncoderWeightsError(
            f"{where}: encoder.kind croco_v2_base needs a ViT-Base/16 encoder (enc_embed_dim 768, enc_depth 12, "
            f"enc_num_heads 12, patch_size 16). Got {got} (ViT-L is 1024, 24, 16)"
        )


def build_croco(weights: str, in_chans: int, frozen: bool, decoder: bool) -> tuple[CroCoEncoder, CroCoCrossViewDecoder | None]:
    """The encoder (and, for cross-view goal prompting, the decoder) of ``encoder.kind croco_v2_base``.

    Weights from the file ``weights`` (an official CroCo v2 ViT-B checkpoint; its ``croco_kwargs``
    choose the decoder size), else ('') random with the Base decoder. ``frozen`` fixes the encoder
    only: the decoder is where goal prompting is learned, so it always trains.
    """
    if in_chans != 3:
        raise ConfigError("`encoder.in_chans` must be 3 for croco_v2_base (goal prompting is cross_view, not early_fusion)")
    if weights:
        model = load_croco_weights(weights)
        check_vit_base(model.arch, weights)
    else:
        model = CroCoV2(CroCoArchitecture(**VIT_BASE_BASE_DECODER))
    enc = model.encoder()
    if frozen:
        for p in enc.parameters():
            p.requires_grad_(False)
    return enc, model.cross_view_decoder() if decoder else None
