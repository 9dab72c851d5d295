"""RVT's multi-view transformer (MVT), as 3D-MVP splits it: the encoder E, views in, tokens out.

Each of the V virtual images (10 channels, see mvpdata.contract.CHANNELS) goes through a 1x1
convolution stem and a patchifying convolution (kernel = stride = patch), so a view becomes a
grid x grid array of tokens (each normalised on its own, see MVTEncoder.__init__); a learned position embedding covers all V * grid^2 tokens, ordered
view-major. The first `within_view_layers` pre-LayerNorm attention blocks attend within each view,
the rest across all views (RVT-1: 4 and 4). Feed-forward layers are GEGLU. Language and
proprioception belong to the action decoder, not here (the encoder is pretrained without robots).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import torch
import torch.nn.functional as F
from torch import nn

from mvpdata import contract


@dataclass(frozen=True)
class MVTConfig:
    """Sizes of the encoder. Defaults: 3D-MVP's encoder (8 layers, 8 heads, hidden 1024, patch 10)."""

    image_size: int = contract.IMAGE_SIZE
    views: int = len(contract.VIEWS)
    in_channels: int = contract.NUM_CHANNELS
    stem_channels: int = 64
    patch: int = 10
    dim: int = 1024
    depth: int = 8
    heads: int = 8
    within_view_layers: int = 4
    ff_mult: int = 4
    dropout: float = 0.1

    def __post_init__(self):
        if self.image_size % self.patch:
            raise ValueError(f"image size {self.image_size} is not a multiple of the patch size {self.patch}")
        if self.dim % self.heads:
            raise ValueError(f"dim {self.dim} is not a multiple of heads {self.heads}")
        if not 0 <= self.within_view_layers <= self.depth:
            raise ValueError(f"within_view_layers {self.within_view_layers} must lie in [0, depth={self.depth}]")

    @property
    def grid(self) -> int:
        """Tokens along a side of one view."""
        return self.image_size // self.patch

    @property
    def tokens_per_view(self) -> int:
        return self.grid * self.grid

    def to_dict(self) -> dict:
        return asdict(self)


#: Named sizes. "paper": 3D-MVP's encoder; "rvt": RVT-1's MVT (patch 11, attention dim 512);
#: "small": a CPU-sized encoder for tests, CI and laptops (same structure, 4 layers of 128).
MODEL_SIZES: dict[str, MVTConfig] = {
    "paper": MVTConfig(),
    "rvt": MVTConfig(patch=11, dim=512),
    "small": MVTConfig(stem_channels=32, dim=128, depth=4, heads=4, within_view_layers=2, dropout=0.0),
}


def model_config(size: str, **overrides) -> MVTConfig:
    """A named size (MODEL_SIZES) with fields replaced, e.g. model_config("small", image_size=40)."""
    if size not in MODEL_SIZES:
        raise ValueError(f"unknown model size {size!r} (choose from {', '.join(MODEL_SIZES)})")
    return replace(MODEL_SIZES[size], **overrides)


class GEGLU(nn.Module):
    """Feed-forward: Linear(dim -> 2 * hidden), a * GELU(gate), Linear(hidden -> dim)."""

    def __init__(self, dim: int, mult: int, dropout: float):
        super().__init__()
        self.proj = nn.Linear(dim, 2 * mult * dim)
        self.out = nn.Linear(mult * dim, dim)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, gate = self.proj(x).chunk(2, dim=-1)
        return self.out(self.drop(a * F.gelu(gate)))


class Block(nn.Module):
    """Pre-LayerNorm transformer block over (B, L, dim) tokens."""

    def __init__(self, dim: int, heads: int, ff_mult: int = 4, dropout: float = 0.0, attn_dropout: float = 0.0):
        super().__init__()
        self.heads = heads
        # dropout on the attention probabilities rules out the fused attention kernels on CPU (a
        # block then runs about 5x slower), so it is separate from the residual and GEGLU dropout
        self.attn_dropout = attn_dropout
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        self.ff = GEGLU(dim, ff_mult, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        a = F.scaled_dot_product_attention(q, k, v, dropout_p=self.attn_dropout if self.training else 0.0)
        x = x + self.drop(self.proj(a.transpose(1, 2).reshape(b, n, d)))
        return x + self.drop(self.ff(self.norm2(x)))


class MVTEncoder(nn.Module):
    """Views (B, V, C, H, W) -> tokens (B, V, grid^2, dim).

    embed() and transform() are exposed apart so that a masked autoencoder can drop tokens in
    between: transform() takes any number n of tokens per view, (B, V, n, dim)."""

    def __init__(self, cfg: MVTConfig = MVTConfig()):
        super().__init__()
        self.cfg = cfg
        c = cfg.stem_channels
        self.stem = nn.Sequential(nn.Conv2d(cfg.in_channels, c, 1), nn.GELU())
        self.patchify = nn.Conv2d(c, c, cfg.patch, stride=cfg.patch)
        # RVT normalises the patch grid with GroupNorm, whose statistics span every patch of a view:
        # the content of masked patches would then reach the visible tokens. A LayerNorm per token
        # keeps each token a function of its own patch alone (as ViT's and MAE's patch embeddings).
        self.patch_norm = nn.LayerNorm(c)
        self.proj = nn.Linear(c, cfg.dim)
        self.pos = nn.Parameter(torch.zeros(1, cfg.views, cfg.tokens_per_view, cfg.dim))
        self.blocks = nn.ModuleList(Block(cfg.dim, cfg.heads, cfg.ff_mult, cfg.dropout) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(cfg.dim)
        nn.init.trunc_normal_(self.pos, std=0.02)
        self.apply(_init_weights)

    def embed(self, views: torch.Tensor) -> torch.Tensor:
        """(B, V, C, H, W) -> (B, V, N, dim) patch tokens plus position embedding."""
        cfg = self.cfg
        b, v, c, h, w = views.shape
        if (v, c, h, w) != (cfg.views, cfg.in_channels, cfg.image_size, cfg.image_size):
            raise ValueError(f"views of shape {tuple(views.shape[1:])}, the encoder takes "
                             f"{(cfg.views, cfg.in_channels, cfg.image_size, cfg.image_size)}")
        x = self.patchify(self.stem(views.reshape(b * v, c, h, w)))  # (B V, stem, grid, grid)
        x = x.flatten(2).transpose(1, 2)  # (B V, N, stem), tokens row-major in each view
        x = self.proj(F.gelu(self.patch_norm(x)))
        return x.view(b, v, cfg.tokens_per_view, cfg.dim) + self.pos

    def transform(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, V, n, dim) -> (B, V, n, dim) through the attention blocks and a final LayerNorm."""
        b, v, n, d = tokens.shape
        x = tokens
        for i, block in enumerate(self.blocks):
            if i < self.cfg.within_view_layers:
                x = block(x.reshape(b * v, n, d))
            else:
                x = block(x.reshape(b, v * n, d))
        return self.norm(x).view(b, v, n, d)

    def forward(self, views: torch.Tensor) -> torch.Tensor:
        return self.transform(self.embed(views))


def _init_weights(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.xavier_uniform_(m.weight)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)
